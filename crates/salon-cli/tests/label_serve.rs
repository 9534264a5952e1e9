//! `salon label --serve` end to end over HTTP: SALON drives the simulator, the frames are
//! served, a click on a tree (where the simulator's ground truth shows one) is saved to the
//! labels file with the descriptor the one-click command computes for the same pixel, and the
//! engine takes it: the tree's cost rises to near lethal while the trail's stays. Bad clicks are
//! refused by name and change nothing; paths out of the served folder are refused. A second
//! server on the same labels file starts with the label.

use serde_json::Value;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};

/// The server process, killed when the test ends however it ends.
struct Server {
    child: Child,
    address: String,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `salon label --serve` with `source` (the simulator's settings, or `--bag`), its labels and
/// site in `dir`.
fn start(dir: &Path, source: &[&str]) -> Server {
    start_with(&dir.join("labels.toml"), &dir.join("site"), source)
}

fn start_with(labels: &Path, site: &Path, source: &[&str]) -> Server {
    let mut child = Command::new(env!("CARGO_BIN_EXE_salon"))
        .args(["label", "--serve", "--port", "0", "--every", "3"])
        .args(source)
        .arg("--out")
        .arg(labels)
        .arg("--site")
        .arg(site)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("salon label --serve starts");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let address = line
        .split("http://")
        .nth(1)
        .and_then(|rest| rest.split('/').next())
        .unwrap_or_else(|| panic!("no address in {line:?}"))
        .to_string();
    Server { child, address }
}

/// One HTTP request; the status and the body.
fn request(server: &Server, method: &str, path: &str, body: &str) -> (u16, Vec<u8>) {
    let mut stream = TcpStream::connect(&server.address).unwrap();
    write!(
        stream,
        "{method} {path} HTTP/1.1\r\nHost: {}\r\nConnection: close\r\nContent-Type: application/x-www-form-urlencoded\r\nContent-Length: {}\r\n\r\n{body}",
        server.address,
        body.len()
    )
    .unwrap();
    let mut answer = vec![];
    stream.read_to_end(&mut answer).unwrap();
    let split = answer.windows(4).position(|w| w == b"\r\n\r\n").expect("a response head");
    let head = String::from_utf8_lossy(&answer[..split]).to_string();
    let status = head.split_whitespace().nth(1).unwrap().parse().unwrap();
    (status, answer[split + 4..].to_vec())
}

fn json(server: &Server, method: &str, path: &str, body: &str) -> (u16, Value) {
    let (status, bytes) = request(server, method, path, body);
    (status, serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("{path}: not JSON ({e})")))
}

fn cost(server: &Server, frame: &str, [x, y]: [u64; 2]) -> f64 {
    let (status, v) = json(server, "GET", &format!("/api/cost?frame={frame}&x={x}&y={y}"), "");
    assert_eq!(status, 200, "{v}");
    v["cost"].as_f64().expect("a cost once the engine has learned")
}

/// The first frame whose ground truth shows `class`, and where a person would click it.
fn frame_showing(state: &Value, class: &str) -> (String, [u64; 2]) {
    let f = state["frames"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["truth"].get(class).is_some())
        .unwrap_or_else(|| panic!("no served frame shows {class}"));
    let p = &f["truth"][class];
    (f["name"].as_str().unwrap().to_string(), [p[0].as_u64().unwrap(), p[1].as_u64().unwrap()])
}

/// The trees of the frames other than `clicked`: frame and pixel.
fn trees_elsewhere(state: &Value, clicked: &str) -> Vec<(String, [u64; 2])> {
    state["frames"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["name"] != clicked)
        .filter_map(|f| {
            let p = f["truth"].get("tree")?;
            Some((f["name"].as_str()?.to_string(), [p[0].as_u64()?, p[1].as_u64()?]))
        })
        .collect()
}

fn label_descriptors(path: &Path) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let file: toml::Value = toml::from_str(&text).unwrap();
    file["labels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["descriptor"].as_array().unwrap().iter().map(|v| v.as_float().unwrap()).collect())
        .collect()
}

/// An empty folder of this name and process in the temporary folder.
fn fresh_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn a_click_in_the_served_page_labels_a_tree_for_good() {
    let dir = fresh_dir("salon-label-serve");
    let labels = dir.join("labels.toml");
    let server = start(&dir, &["--seconds", "12"]);

    let (status, state) = json(&server, "GET", "/api/state", "");
    assert_eq!(status, 200);
    assert!(state["frames"].as_array().unwrap().len() >= 3, "{state}");
    assert!(state["experience_rows"].as_u64().unwrap() > 0, "SALON learned while driving");
    assert_eq!(state["labels"].as_array().unwrap().len(), 0);
    let (tree_frame, tree) = frame_showing(&state, "tree");
    let (trail_frame, trail) = frame_showing(&state, "trail");
    let tree_before = cost(&server, &tree_frame, tree);
    let trail_before = cost(&server, &trail_frame, trail);
    let other_before: Vec<f64> =
        trees_elsewhere(&state, &tree_frame).iter().map(|(f, p)| cost(&server, f, *p)).collect();
    let (status, overlay_before) = request(&server, "GET", &format!("/overlays/{tree_frame}.png"), "");
    assert_eq!(status, 200);

    // Bad clicks: refused, by name, and the labels file is not even created.
    for (body, says) in [
        (format!("frame={tree_frame}&x=100000&y=1&name=tree&cost=1"), "outside"),
        (format!("frame={tree_frame}&x=1&y=1&name=tree&cost=NaN"), "cost"),
        (format!("frame={tree_frame}&x=1&y=1&name=tree&cost=2"), "cost"),
        (format!("frame={tree_frame}&x=1&y=1&name=&cost=1"), "name"),
        ("frame=nope&x=1&y=1&name=tree&cost=1".to_string(), "no frame"),
        (format!("frame={tree_frame}&y=1&name=tree&cost=1"), "`x`"),
    ] {
        let (status, v) = json(&server, "POST", "/api/label", &body);
        assert_eq!(status, 400, "{body}: {v}");
        assert!(v["error"].as_str().unwrap().contains(says), "{body}: {v}");
    }
    assert!(!labels.exists(), "a refused click wrote the labels file");

    // The click on the tree.
    let body = format!("frame={tree_frame}&x={}&y={}&name=tree&cost=1.0", tree[0], tree[1]);
    let (status, v) = json(&server, "POST", "/api/label", &body);
    assert_eq!(status, 200, "{v}");
    assert_eq!(v["labels"], 1);
    let saved = label_descriptors(&labels);
    assert_eq!(saved.len(), 1);

    // The same pixel through the one-click command, on the served frame and codebook.
    let site = dir.join("site");
    let cli_labels = dir.join("cli.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_salon"))
        .args(["label", "--pixel", &format!("{},{}", tree[0], tree[1]), "--radius", "2", "--name", "tree"])
        .arg("--image")
        .arg(site.join("frames").join(format!("{tree_frame}.png")))
        .arg("--codebook")
        .arg(site.join("codebook.bin"))
        .arg("--out")
        .arg(&cli_labels)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(label_descriptors(&cli_labels), saved, "the served click and the command disagree");

    // The engine took it: the clicked tree is near lethal now (the label's cost is 1), the trees
    // of the other frames rose more than the trail, which stays far from lethal.
    let tree_after = cost(&server, &tree_frame, tree);
    let trail_after = cost(&server, &trail_frame, trail);
    assert!(tree_after > 0.8 && tree_after > tree_before + 0.3, "tree {tree_before} → {tree_after}");
    assert!(trail_after < 0.3, "trail {trail_before} → {trail_after}");
    let rise =
        |before: &[f64], after: &[f64]| before.iter().zip(after).map(|(b, a)| a - b).sum::<f64>() / before.len() as f64;
    let other_trees = trees_elsewhere(&state, &tree_frame);
    assert!(!other_trees.is_empty(), "no other frame shows a tree");
    let (before, after): (Vec<f64>, Vec<f64>) =
        other_trees.iter().zip(&other_before).map(|((f, p), &b)| (b, cost(&server, f, *p))).unzip();
    assert!(
        rise(&before, &after) > trail_after - trail_before,
        "other trees {before:?} → {after:?}, trail {trail_before} → {trail_after}"
    );
    let (_, overlay_after) = request(&server, "GET", &format!("/overlays/{tree_frame}.png"), "");
    assert_ne!(overlay_before, overlay_after, "the overlay was not redrawn");

    // Only the served folder is served.
    for path in ["/../labels.toml", "/%2e%2e/labels.toml", "/frames/../../labels.toml"] {
        assert_eq!(request(&server, "GET", path, "").0, 403, "{path}");
    }
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(&labels, site.join("link.toml")).unwrap();
        assert_eq!(request(&server, "GET", "/link.toml", "").0, 403, "a link out of the folder");
    }
    assert_eq!(request(&server, "GET", "/codebook.bin", "").0, 200);
    assert_eq!(request(&server, "GET", "/no-such-file", "").0, 404);
    assert_eq!(request(&server, "DELETE", "/api/state", "").0, 405);
    drop(server);

    // For good: a new session on the same labels file starts with the label, and adds to it.
    let again = start(&dir, &["--seconds", "6"]);
    let (_, state) = json(&again, "GET", "/api/state", "");
    assert_eq!(state["labels"].as_array().unwrap().len(), 1, "{state}");
    let (status, v) = json(&again, "POST", "/api/label", "frame=0000&x=1&y=1&name=sky&cost=0.25");
    assert_eq!(status, 200, "{v}");
    assert_eq!(label_descriptors(&labels).len(), 2, "the first label kept, the second added");
    drop(again);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_frames_of_a_recording_are_served_with_the_engine_it_left() {
    let dir = fresh_dir("salon-label-serve-bag");
    let recording = dir.join("rec");
    let sim = Command::new(env!("CARGO_BIN_EXE_salon"))
        .args(["sim", "--duration", "15", "--out"])
        .arg(&recording)
        .output()
        .unwrap();
    assert!(sim.status.success(), "{}", String::from_utf8_lossy(&sim.stderr));
    let bag = recording.join("recording.mcap");
    let profile = concat!(env!("CARGO_MANIFEST_DIR"), "/../../profiles/atv.toml");
    let server = start(&dir, &["--bag", bag.to_str().unwrap(), "--profile", profile]);
    let (_, state) = json(&server, "GET", "/api/state", "");
    let frames = state["frames"].as_array().unwrap();
    // 15 s of recording, a frame every 3 s from the first map update.
    assert!((4..=5).contains(&frames.len()), "{state}");
    assert!(state["experience_rows"].as_u64().unwrap() > 0, "the replay learned nothing: {state}");
    assert!(dir.join("site/replay/maps.mcap").exists(), "the replay's own output");
    let name = frames[1]["name"].as_str().unwrap();
    let before = cost(&server, name, [160, 200]);
    let (status, v) = json(&server, "POST", "/api/label", &format!("frame={name}&x=160&y=200&name=rut&cost=1"));
    assert_eq!(status, 200, "{v}");
    let after = cost(&server, name, [160, 200]);
    assert!(after > 0.8 && after > before + 0.3, "{before} → {after}");
    assert_eq!(label_descriptors(&dir.join("labels.toml")).len(), 1);
    drop(server);

    // A labels file that cannot be written: the click is refused, and the session is as it was.
    let blocked = dir.join("blocked");
    std::fs::create_dir_all(&blocked).unwrap();
    std::fs::write(blocked.join("labels.toml"), "").unwrap();
    let server = start_with(
        &blocked.join("labels.toml").join("labels.toml"),
        &blocked.join("site"),
        &["--bag", bag.to_str().unwrap(), "--profile", profile],
    );
    let before = cost(&server, name, [160, 200]);
    let (status, v) = json(&server, "POST", "/api/label", &format!("frame={name}&x=160&y=200&name=rut&cost=1"));
    assert_eq!(status, 400, "{v}");
    assert!(v["error"].as_str().unwrap().contains("cannot write"), "{v}");
    let (_, state) = json(&server, "GET", "/api/state", "");
    assert_eq!((state["labels"].as_array().unwrap().len(), state["version"].as_u64()), (0, Some(0)), "{state}");
    assert_eq!(cost(&server, name, [160, 200]), before, "a refused label changed the engine");
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}
