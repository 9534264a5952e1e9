//! The web side of `salon label --serve`: a small HTTP/1.1 server on the standard library.
//!
//! It serves one folder (the page, the frames and their overlays) and a few JSON calls:
//!
//! * `GET /api/state`: the frames, the labels, the viewing speed, the session's version;
//! * `POST /api/label` (form fields `frame`, `x`, `y`, `name`, `cost`): one click;
//! * `GET /api/cost?frame=F&x=X&y=Y`: what the engine makes of one pixel now;
//! * `GET /overlays/F.png`: frame F with the costs drawn on it, redrawn after each label;
//! * anything else: a file of the served folder. A path that would leave the folder (`..`, a
//!   link pointing out) is refused with 403.
//!
//! One thread per connection (a browser keeps idle connections open); the session is behind
//! one lock, so clicks are taken one at a time, in order.

use anyhow::{Context, Result};
use salon_pipeline::labeler::LabelSession;
use serde_json::json;
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Component, Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The largest request head and body taken (bytes): a click is a few dozen.
const MAX_HEAD_BYTES: usize = 16 * 1024;
const MAX_BODY_BYTES: usize = 64 * 1024;
/// How long a connection may stay silent before it is closed.
const READ_TIMEOUT: Duration = Duration::from_secs(10);

struct Shared {
    session: LabelSession,
    /// The session version each frame's overlay file was drawn at.
    drawn: BTreeMap<String, u64>,
    root: PathBuf,
}

/// Serves `session` from `root` on `listener` until the process ends.
pub fn serve(listener: TcpListener, session: LabelSession, root: &Path) -> Result<()> {
    let root = root.canonicalize().with_context(|| format!("cannot open the served folder {}", root.display()))?;
    let shared = Arc::new(Mutex::new(Shared { session, drawn: BTreeMap::new(), root }));
    for stream in listener.incoming() {
        let Ok(stream) = stream else { continue };
        let shared = Arc::clone(&shared);
        std::thread::spawn(move || {
            let _ = handle(stream, &shared);
        });
    }
    Ok(())
}

struct Request {
    method: String,
    path: String,
    query: BTreeMap<String, String>,
    body: Vec<u8>,
}

struct Response {
    status: u16,
    content_type: &'static str,
    body: Vec<u8>,
}

impl Response {
    fn json(status: u16, value: serde_json::Value) -> Response {
        Response { status, content_type: "application/json", body: value.to_string().into_bytes() }
    }
    fn error(status: u16, message: impl std::fmt::Display) -> Response {
        Response::json(status, json!({ "error": message.to_string() }))
    }
}

fn handle(stream: TcpStream, shared: &Mutex<Shared>) -> Result<()> {
    stream.set_read_timeout(Some(READ_TIMEOUT))?;
    let mut reader = BufReader::new(stream.try_clone()?);
    let response = match read_request(&mut reader) {
        Ok(Some(request)) => route(&request, shared),
        Ok(None) => return Ok(()),
        Err(e) => Response::error(400, e),
    };
    write_response(stream, &response)
}

/// One request, or `None` when the client closed without sending one.
fn read_request(reader: &mut impl BufRead) -> Result<Option<Request>> {
    let mut head = vec![];
    let mut line = String::new();
    loop {
        line.clear();
        let n = reader.read_line(&mut line)?;
        if n == 0 {
            if head.is_empty() {
                return Ok(None);
            }
            anyhow::bail!("the request ends inside its head");
        }
        if line == "\r\n" || line == "\n" {
            break;
        }
        head.push(line.trim_end().to_string());
        if head.iter().map(String::len).sum::<usize>() > MAX_HEAD_BYTES {
            anyhow::bail!("request head over {MAX_HEAD_BYTES} bytes");
        }
    }
    let mut parts = head.first().context("empty request")?.split_whitespace();
    let (Some(method), Some(target)) = (parts.next(), parts.next()) else {
        anyhow::bail!("bad request line {:?}", head[0]);
    };
    let mut length = 0usize;
    for h in &head[1..] {
        if let Some((name, value)) = h.split_once(':') {
            if name.trim().eq_ignore_ascii_case("content-length") {
                length = value.trim().parse().with_context(|| format!("bad Content-Length {value:?}"))?;
            }
        }
    }
    if length > MAX_BODY_BYTES {
        anyhow::bail!("request body of {length} bytes (at most {MAX_BODY_BYTES})");
    }
    let mut body = vec![0u8; length];
    reader.read_exact(&mut body)?;
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    Ok(Some(Request { method: method.to_string(), path: percent_decode(path)?, query: form_fields(query)?, body }))
}

fn write_response(mut stream: TcpStream, response: &Response) -> Result<()> {
    let reason = match response.status {
        200 => "OK",
        400 => "Bad Request",
        403 => "Forbidden",
        404 => "Not Found",
        405 => "Method Not Allowed",
        _ => "Internal Server Error",
    };
    write!(
        stream,
        "HTTP/1.1 {} {reason}\r\nContent-Type: {}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nConnection: close\r\n\r\n",
        response.status,
        response.content_type,
        response.body.len()
    )?;
    stream.write_all(&response.body)?;
    Ok(stream.flush()?)
}

fn route(request: &Request, shared: &Mutex<Shared>) -> Response {
    let mut shared = match shared.lock() {
        Ok(s) => s,
        Err(poisoned) => poisoned.into_inner(),
    };
    let result = match (request.method.as_str(), request.path.as_str()) {
        ("GET", "/api/state") => Ok(Response::json(200, state(&shared.session))),
        ("GET", "/api/cost") => cost(&shared.session, &request.query),
        ("POST", "/api/label") => match std::str::from_utf8(&request.body).map_err(anyhow::Error::from) {
            Ok(body) => form_fields(body).and_then(|fields| label(&mut shared.session, &fields)),
            Err(e) => Err(e),
        },
        ("GET", path) => file(&mut shared, path),
        (method, _) => Ok(Response::error(405, format!("{method} is not served here"))),
    };
    result.unwrap_or_else(|e| Response::error(400, format!("{e:#}")))
}

fn state(session: &LabelSession) -> serde_json::Value {
    let frames: Vec<_> = session
        .frames()
        .iter()
        .map(|f| {
            json!({
                "name": f.name,
                "time_s": f.time_s,
                "width": f.image.width,
                "height": f.image.height,
                "truth": f.truth,
            })
        })
        .collect();
    let labels: Vec<_> =
        session.labels().iter().map(|l| json!({ "name": l.name, "cost": l.cost, "source": l.source })).collect();
    json!({
        "frames": frames,
        "labels": labels,
        "labels_file": session.labels_path().display().to_string(),
        "view_speed_mps": session.settings().view_speed_mps,
        "experience_rows": session.experience_rows(),
        "version": session.version(),
    })
}

fn field<'a>(fields: &'a BTreeMap<String, String>, name: &str) -> Result<&'a str> {
    fields.get(name).map(String::as_str).with_context(|| format!("missing field `{name}`"))
}

fn pixel(fields: &BTreeMap<String, String>) -> Result<[usize; 2]> {
    let number = |name: &str| -> Result<usize> {
        let text = field(fields, name)?;
        text.trim().parse().with_context(|| format!("`{name}` must be a pixel index, not {text:?}"))
    };
    Ok([number("x")?, number("y")?])
}

fn cost(session: &LabelSession, query: &BTreeMap<String, String>) -> Result<Response> {
    let frame = field(query, "frame")?;
    let (cost, ood) = session.cost_at(frame, pixel(query)?)?;
    Ok(Response::json(200, json!({ "cost": cost, "ood": ood, "version": session.version() })))
}

fn label(session: &mut LabelSession, fields: &BTreeMap<String, String>) -> Result<Response> {
    let cost_text = field(fields, "cost")?;
    let cost: f64 = cost_text.trim().parse().with_context(|| format!("`cost` must be a number, not {cost_text:?}"))?;
    let entry = session.click(field(fields, "frame")?, pixel(fields)?, field(fields, "name")?, cost)?;
    Ok(Response::json(
        200,
        json!({
            "label": { "name": entry.name, "cost": entry.cost, "source": entry.source, "descriptor": entry.descriptor },
            "labels": session.labels().len(),
            "version": session.version(),
        }),
    ))
}

/// A file of the served folder; overlays are redrawn first when a label came since.
fn file(shared: &mut Shared, path: &str) -> Result<Response> {
    let path = if path == "/" { "/index.html" } else { path };
    let Some(relative) = inside(path) else {
        return Ok(Response::error(403, format!("{path} is outside the served folder")));
    };
    if let Some(name) = path.strip_prefix("/overlays/").and_then(|p| p.strip_suffix(".png")) {
        let version = shared.session.version();
        if shared.session.frames().iter().any(|f| f.name == name) && shared.drawn.get(name) != Some(&version) {
            let image = shared.session.overlay(name)?;
            let target = shared.root.join("overlays").join(format!("{name}.png"));
            salon_pipeline::picture::write_rgb_png(&target, image.width, image.height, &image.rgb)?;
            shared.drawn.insert(name.to_string(), version);
        }
    }
    let full = shared.root.join(relative);
    let Ok(real) = full.canonicalize() else {
        return Ok(Response::error(404, format!("{path}: no such file")));
    };
    // A link inside the folder that points out of it is refused like `..`.
    if !real.starts_with(&shared.root) {
        return Ok(Response::error(403, format!("{path} is outside the served folder")));
    }
    if !real.is_file() {
        return Ok(Response::error(404, format!("{path}: not a file")));
    }
    let body = std::fs::read(&real).with_context(|| format!("cannot read {path}"))?;
    let content_type = match real.extension().and_then(|e| e.to_str()) {
        Some("html") => "text/html; charset=utf-8",
        Some("png") => "image/png",
        Some("json") => "application/json",
        Some("toml" | "txt" | "md") => "text/plain; charset=utf-8",
        _ => "application/octet-stream",
    };
    Ok(Response { status: 200, content_type, body })
}

/// The folder-relative path of a request path, or `None` when it would climb out (`..`), is
/// absolute after the leading slash, or names a drive.
fn inside(path: &str) -> Option<PathBuf> {
    let relative = Path::new(path.strip_prefix('/')?);
    if path.contains('\\') || path.contains('\0') {
        return None;
    }
    let mut out = PathBuf::new();
    for c in relative.components() {
        match c {
            Component::Normal(part) => out.push(part),
            Component::CurDir => {}
            Component::ParentDir | Component::RootDir | Component::Prefix(_) => return None,
        }
    }
    Some(out)
}

/// `%XX` escapes (and `+` for a space in form fields) decoded; bad escapes or non-UTF-8 refused.
fn percent_decode(text: &str) -> Result<String> {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'%' => {
                let hex = text.get(i + 1..i + 3).with_context(|| format!("bad escape in {text:?}"))?;
                out.push(u8::from_str_radix(hex, 16).with_context(|| format!("bad escape %{hex} in {text:?}"))?);
                i += 3;
            }
            b => {
                out.push(b);
                i += 1;
            }
        }
    }
    String::from_utf8(out).with_context(|| format!("{text:?} is not UTF-8"))
}

/// `a=1&b=two` (URL query or form body) as fields.
fn form_fields(text: &str) -> Result<BTreeMap<String, String>> {
    let mut fields = BTreeMap::new();
    for pair in text.split('&').filter(|p| !p.is_empty()) {
        let (name, value) = pair.split_once('=').unwrap_or((pair, ""));
        fields.insert(percent_decode(&name.replace('+', " "))?, percent_decode(&value.replace('+', " "))?);
    }
    Ok(fields)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_that_climb_out_are_refused() {
        assert_eq!(inside("/frames/0001.png"), Some(PathBuf::from("frames/0001.png")));
        assert_eq!(inside("/./index.html"), Some(PathBuf::from("index.html")));
        assert_eq!(inside("/../secret"), None);
        assert_eq!(inside("/frames/../../secret"), None);
        assert_eq!(inside("//etc/passwd"), None);
        assert_eq!(inside("/a\\..\\b"), None);
        assert_eq!(inside("no-slash"), None);
    }

    #[test]
    fn form_fields_are_decoded() {
        let f = form_fields("name=tall+grass&cost=0.5&frame=0003&x=%31%32").unwrap();
        assert_eq!(f["name"], "tall grass");
        assert_eq!(f["cost"], "0.5");
        assert_eq!(f["x"], "12");
        assert!(form_fields("x=%zz").is_err());
        assert!(form_fields("x=%ff").is_err());
    }
}
