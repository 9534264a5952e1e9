//! salon-io's MCAP reader beside Foxglove's `mcap` crate on the same files: the messages each
//! reads per topic (they must agree on a whole file), the time each takes to read every message
//! (median of the repeats, interleaved so that both see the same machine), and what each gets
//! back from copies cut at 50 % and 90 % of the file and from a copy with one byte flipped in
//! the middle of its data.
//!
//! `cargo run --release --manifest-path tools/mcap_compare/Cargo.toml -- [--repeats N] FILE...`

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// Messages per topic, the bytes of their payloads, and the error that stopped reading, if any.
#[derive(Debug, Default, PartialEq)]
struct Read {
    per_topic: BTreeMap<String, usize>,
    payload_bytes: usize,
    stopped: Option<String>,
}

impl Read {
    fn messages(&self) -> usize {
        self.per_topic.values().sum()
    }
}

/// Counts messages (topic, payload length) until the first error, which it keeps.
fn tally<E: std::fmt::Display>(messages: impl Iterator<Item = Result<(String, usize), E>>) -> Read {
    let mut out = Read::default();
    for message in messages {
        match message {
            Ok((topic, len)) => {
                *out.per_topic.entry(topic).or_default() += 1;
                out.payload_bytes += len;
            }
            Err(e) => {
                out.stopped = Some(e.to_string());
                break;
            }
        }
    }
    out
}

/// salon-io's reader takes the file's bytes by value: the copy is made by the caller, outside
/// the timing, as the `mcap` crate reads from a borrowed slice.
fn with_salon(bytes: Vec<u8>, what: &str) -> Read {
    match salon_io::recording::Recording::from_bytes(bytes, what) {
        Ok(recording) => tally(recording.map(|m| m.map(|m| (m.channel.topic.clone(), m.data.len())))),
        Err(e) => Read { stopped: Some(e.to_string()), ..Read::default() },
    }
}

fn with_mcap_crate(bytes: &[u8]) -> Read {
    match mcap::MessageStream::new(bytes) {
        Ok(stream) => tally(stream.map(|m| m.map(|m| (m.channel.topic.clone(), m.data.len())))),
        Err(e) => Read { stopped: Some(e.to_string()), ..Read::default() },
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn short(text: &Option<String>) -> String {
    match text {
        None => "—".to_string(),
        Some(t) => {
            let t = t.replace('|', "/");
            if t.chars().count() > 90 {
                format!("{}…", t.chars().take(90).collect::<String>())
            } else {
                t
            }
        }
    }
}

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut repeats = 7;
    if let Some(i) = args.iter().position(|a| a == "--repeats") {
        repeats = args.get(i + 1).and_then(|n| n.parse().ok()).expect("--repeats N");
        args.drain(i..i + 2);
    }
    assert!(!args.is_empty(), "usage: mcap-compare [--repeats N] FILE.mcap...");
    println!("| file | reader | messages | payload MB | read (ms, median of {repeats}) | MB/s |");
    println!("|---|---|---:|---:|---:|---:|");
    let mut faults = String::new();
    for path in &args {
        let name = Path::new(path).file_name().map_or(path.clone(), |n| n.to_string_lossy().into_owned());
        let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("cannot read {path}: {e}"));
        let (ours, theirs) = (with_salon(bytes.clone(), path), with_mcap_crate(&bytes));
        assert_eq!(ours.per_topic, theirs.per_topic, "{path}: the two readers disagree on the messages per topic");
        let (mut t_ours, mut t_theirs) = (vec![], vec![]);
        for _ in 0..repeats {
            let copy = bytes.clone();
            let t = Instant::now();
            std::hint::black_box(with_salon(copy, path));
            t_ours.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            std::hint::black_box(with_mcap_crate(&bytes));
            t_theirs.push(t.elapsed().as_secs_f64() * 1e3);
        }
        let mb = ours.payload_bytes as f64 / 1e6;
        for (reader, read, times) in [("salon-io", &ours, t_ours), ("mcap 0.26", &theirs, t_theirs)] {
            let ms = median(times);
            println!("| {name} | {reader} | {} | {mb:.1} | {ms:.1} | {:.0} |", read.messages(), mb / (ms / 1e3));
        }
        let mut flipped = bytes.clone();
        let middle = bytes.len() / 2;
        flipped[middle] ^= 0x5A;
        let copies = [
            ("cut at 50 %", bytes[..bytes.len() / 2].to_vec()),
            ("cut at 90 %", bytes[..bytes.len() * 9 / 10].to_vec()),
            ("one byte flipped at 50 %", flipped),
        ];
        for (what, copy) in copies {
            let (o, t) = (with_salon(copy.clone(), path), with_mcap_crate(&copy));
            faults += &format!(
                "| {name} | {what} | {} ({}) | {} ({}) |\n",
                o.messages(),
                short(&o.stopped),
                t.messages(),
                short(&t.stopped)
            );
        }
    }
    println!("\n| file | copy | salon-io: messages (why it stopped) | mcap 0.26: messages (why it stopped) |");
    println!("|---|---|---|---|");
    print!("{faults}");
}
