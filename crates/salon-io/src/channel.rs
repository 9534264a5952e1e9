//! One topic of a recording and its raw messages, and the reader every format
//! (`bag`, `mcap`) implements: the types both formats and [`crate::recording`] share.

use crate::error::{IoError, Result};
use crate::msgdef::Registry;
use crate::value::Value;
use crate::wire::{decode, Wire};
use std::sync::Arc;

/// One topic of a recording.
#[derive(Debug)]
pub struct Channel {
    pub topic: String,
    /// Normalised `package/Type`.
    pub type_name: String,
    /// The schema text as the file carries it.
    pub schema: String,
    registry: std::result::Result<(Registry, Wire), String>,
}

impl Channel {
    /// A channel whose messages are `wire`-encoded `type_name` defined by `schema`
    /// (or, where `wire` is an error, that cannot be decoded, and why).
    pub fn new(topic: &str, type_name: &str, schema: &str, wire: std::result::Result<Wire, String>) -> Channel {
        let type_name = crate::msgdef::normalise(type_name);
        let registry =
            wire.and_then(|w| Registry::parse(&type_name, schema).map(|r| (r, w)).map_err(|e| e.to_string()));
        Channel { topic: topic.to_string(), type_name, schema: schema.to_string(), registry }
    }

    /// Why this channel's messages cannot be decoded, if they cannot.
    pub fn undecodable(&self) -> Option<&str> {
        self.registry.as_ref().err().map(|s| s.as_str())
    }

    /// How its messages are encoded, when they can be decoded.
    pub fn wire(&self) -> Option<Wire> {
        self.registry.as_ref().ok().map(|(_, w)| *w)
    }

    pub fn decode(&self, data: &[u8]) -> Result<Value> {
        match &self.registry {
            Ok((registry, wire)) => decode(data, &self.type_name, registry, *wire),
            Err(reason) => Err(IoError::Decode { type_name: self.type_name.clone(), reason: reason.clone() }),
        }
    }
}

#[derive(Debug, Clone)]
pub struct RawMessage {
    pub channel: Arc<Channel>,
    /// When it was recorded (ns since the epoch, or the robot's clock).
    pub log_time_ns: i64,
    pub data: Vec<u8>,
}

/// Messages decoded from records but not yet handed out, and whether the file is done.
#[derive(Default)]
pub(crate) struct Queue {
    pub pending: std::collections::VecDeque<Result<RawMessage>>,
    pub done: bool,
}

/// A format reader: it reads one top-level record at a time into its queue.
pub(crate) trait Source {
    /// Reads the next record; false at the end of the data.
    fn read_record(&mut self) -> Result<bool>;
    fn queue(&mut self) -> &mut Queue;

    /// The next message; after an error, nothing more.
    fn next_message(&mut self) -> Option<Result<RawMessage>> {
        loop {
            if let Some(m) = self.queue().pending.pop_front() {
                return Some(m);
            }
            if self.queue().done {
                return None;
            }
            match self.read_record() {
                Ok(true) => {}
                Ok(false) => self.queue().done = true,
                Err(e) => {
                    let q = self.queue();
                    q.done = true;
                    q.pending.push_back(Err(e));
                }
            }
        }
    }
}
