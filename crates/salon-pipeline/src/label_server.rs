//! The web side of `salon label --serve`, on tiny_http: one folder (the page, the frames and
//! their overlays) and a few JSON calls over a [`LabelSession`]:
//!
//! * `GET /api/state`: the frames, the labels, the viewing speed, the session's version;
//! * `POST /api/label` (form fields `frame`, `x`, `y`, `name`, `cost`): one click;
//! * `GET /api/cost?frame=F&x=X&y=Y`: what the engine makes of one pixel now;
//! * `GET /overlays/F.png`: frame F with the costs drawn on it, redrawn after each label;
//! * anything else: a file of the served folder. A path that would leave the folder (`..`, a
//!   link pointing out) is refused with 403.
//!
//! tiny_http reads each connection on a thread of its own; the requests are answered here one
//! at a time, in order, so clicks are taken in the order they came.

use crate::labeler::LabelSession;
use anyhow::{bail, Context, Result};
use serde_json::json;
use std::collections::BTreeMap;
use std::io::Read;
use std::net::TcpListener;
use std::path::{Component, Path, PathBuf};

/// The page the labeler serves.
pub const PAGE: &str = include_str!("label_page.html");

/// The largest request body taken (bytes): a click is a few dozen.
const MAX_BODY_BYTES: usize = 64 * 1024;

/// The page and the session's frames into the served folder `site` (the overlays are drawn
/// when asked for), with the codebook the labels are descriptors over (`codebook.bin`, which
/// `salon label --image` takes too).
pub fn write_site(site: &Path, session: &LabelSession) -> Result<()> {
    for dir in ["frames", "overlays"] {
        let path = site.join(dir);
        std::fs::create_dir_all(&path).with_context(|| format!("cannot create {}", path.display()))?;
    }
    salon_io::atomic::write(site.join("index.html"), PAGE).context("cannot write the page")?;
    salon_io::atomic::write(site.join("codebook.bin"), session.describer().codebook.to_bytes())
        .context("cannot write codebook.bin")?;
    for f in session.frames() {
        let path = site.join("frames").join(format!("{}.png", f.name));
        crate::picture::write_rgb_png(&path, f.image.width, f.image.height, &f.image.rgb)?;
    }
    Ok(())
}

/// What the server keeps besides the session.
struct Served {
    session: LabelSession,
    /// The session version each frame's overlay file was drawn at.
    drawn: BTreeMap<String, u64>,
    root: PathBuf,
}

/// Serves `session` from `root` on `listener` until the process ends.
pub fn serve(listener: TcpListener, session: LabelSession, root: &Path) -> Result<()> {
    let root = root.canonicalize().with_context(|| format!("cannot open the served folder {}", root.display()))?;
    let server = tiny_http::Server::from_listener(listener, None).map_err(|e| anyhow::anyhow!("cannot serve: {e}"))?;
    let mut served = Served { session, drawn: BTreeMap::new(), root };
    for mut request in server.incoming_requests() {
        let response = match read_body(&mut request) {
            Ok(body) => route(request.method().as_str(), request.url(), &body, &mut served),
            Err(e) => Response::error(400, format!("{e:#}")),
        };
        // A client that left before its answer is no reason to stop serving the others.
        let _ = request.respond(response.into_http());
    }
    Ok(())
}

fn read_body(request: &mut tiny_http::Request) -> Result<Vec<u8>> {
    if request.body_length().is_some_and(|n| n > MAX_BODY_BYTES) {
        bail!("request body over {MAX_BODY_BYTES} bytes");
    }
    let mut body = vec![];
    request.as_reader().take(MAX_BODY_BYTES as u64 + 1).read_to_end(&mut body)?;
    if body.len() > MAX_BODY_BYTES {
        bail!("request body over {MAX_BODY_BYTES} bytes");
    }
    Ok(body)
}

/// One answer: a status, what it holds and its bytes.
#[derive(Debug)]
pub struct Response {
    pub status: u16,
    pub content_type: &'static str,
    pub body: Vec<u8>,
}

impl Response {
    fn json(status: u16, value: serde_json::Value) -> Response {
        Response { status, content_type: "application/json", body: value.to_string().into_bytes() }
    }
    fn error(status: u16, message: impl std::fmt::Display) -> Response {
        Response::json(status, json!({ "error": message.to_string() }))
    }
    fn into_http(self) -> tiny_http::Response<std::io::Cursor<Vec<u8>>> {
        let header = |name: &str, value: &str| tiny_http::Header::from_bytes(name.as_bytes(), value.as_bytes());
        let mut response = tiny_http::Response::from_data(self.body).with_status_code(self.status);
        for h in [header("Content-Type", self.content_type), header("Cache-Control", "no-store")].into_iter().flatten()
        {
            response = response.with_header(h);
        }
        response
    }
}

/// The answer to `method url` with `body`.
fn route(method: &str, url: &str, body: &[u8], served: &mut Served) -> Response {
    let result = (|| {
        let (path, query) = url.split_once('?').unwrap_or((url, ""));
        let (path, query) = (percent_decode(path)?, form_fields(query)?);
        match (method, path.as_str()) {
            ("GET", "/api/state") => Ok(Response::json(200, state(&served.session))),
            ("GET", "/api/cost") => cost(&served.session, &query),
            ("POST", "/api/label") => {
                let fields = form_fields(std::str::from_utf8(body).context("the form is not UTF-8")?)?;
                label(&mut served.session, &fields)
            }
            ("GET", path) => file(served, path),
            (method, _) => Ok(Response::error(405, format!("{method} is not served here"))),
        }
    })();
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
fn file(served: &mut Served, path: &str) -> Result<Response> {
    let path = if path == "/" { "/index.html" } else { path };
    let Some(relative) = inside(path) else {
        return Ok(Response::error(403, format!("{path} is outside the served folder")));
    };
    if let Some(name) = path.strip_prefix("/overlays/").and_then(|p| p.strip_suffix(".png")) {
        let version = served.session.version();
        if served.session.frames().iter().any(|f| f.name == name) && served.drawn.get(name) != Some(&version) {
            let image = served.session.overlay(name)?;
            let target = served.root.join("overlays").join(format!("{name}.png"));
            crate::picture::write_rgb_png(&target, image.width, image.height, &image.rgb)?;
            served.drawn.insert(name.to_string(), version);
        }
    }
    let full = served.root.join(relative);
    let Ok(real) = full.canonicalize() else {
        return Ok(Response::error(404, format!("{path}: no such file")));
    };
    // A link inside the folder that points out of it is refused like `..`.
    if !real.starts_with(&served.root) {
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

/// `%XX` escapes decoded by the percent-encoding crate; an escape that is not two hex digits, or
/// bytes that are not UTF-8, are refused rather than passed on as they are.
fn percent_decode(text: &str) -> Result<String> {
    let bytes = text.as_bytes();
    if let Some(at) = (0..bytes.len())
        .find(|&i| bytes[i] == b'%' && !(bytes.get(i + 1..i + 3).is_some_and(|h| h.iter().all(u8::is_ascii_hexdigit))))
    {
        bail!("bad escape at byte {at} of {text:?}");
    }
    let decoded = percent_encoding::percent_decode_str(text).decode_utf8();
    Ok(decoded.with_context(|| format!("{text:?} is not UTF-8"))?.into_owned())
}

/// `a=1&b=two` (URL query or form body) as fields, `+` read as a space.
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
        assert!(form_fields("x=%4").is_err());
    }
}
