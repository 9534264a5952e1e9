//! A writer killed (SIGKILL) in the middle of a save leaves the previous file intact, and a
//! file cut off or corrupted on disk is refused with a named error.
//!
//! The writer is this test binary itself, started again with `SALON_SAVE_CHILD` set: it saves
//! two 16 MB codebooks in turn. In the middle of each save after the first (half the bytes
//! written) it leaves a marker file and pauses; the parent waits for the marker and kills it
//! there, so every kill lands mid-save, then loads what is on disk.

use salon_core::codebook::Codebook;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const CHILD: &str = "SALON_SAVE_CHILD";
const NAIVE: &str = "SALON_SAVE_NAIVE";

fn codebook(generation: u64) -> Codebook {
    let (k, dim) = (64, 65_536);
    let centres: Vec<f32> = (0..k * dim).map(|i| ((i as u64 * 2654435761 + generation) % 1000) as f32).collect();
    let mut c = Codebook::from_centres(centres, dim, false).unwrap();
    c.metadata = format!("generation {generation}");
    c
}

fn marker(path: &Path) -> PathBuf {
    path.with_extension("halfway")
}

/// The writer: with `SALON_SAVE_CHILD` set, saves until killed; else nothing.
#[test]
fn save_forever_when_asked() {
    let Some(path) = std::env::var_os(CHILD) else { return };
    let path = PathBuf::from(path);
    let naive = std::env::var_os(NAIVE).is_some();
    let generations = [codebook(1).to_bytes(), codebook(2).to_bytes()];
    for (i, bytes) in generations.iter().cycle().enumerate() {
        let (head, tail) = bytes.split_at(bytes.len() / 2);
        let halfway = |out: &mut dyn Write| {
            out.write_all(head).unwrap();
            out.flush().unwrap();
            if i > 0 {
                std::fs::write(marker(&path), b"").unwrap();
                std::thread::sleep(Duration::from_millis(500));
            }
            out.write_all(tail).unwrap();
        };
        if naive {
            halfway(&mut std::fs::File::create(&path).unwrap());
        } else {
            let mut file = salon_io::atomic::AtomicFile::create(&path).unwrap();
            halfway(&mut file);
            file.commit().unwrap();
        }
    }
}

fn folder(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("salon-save-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Starts the writer, kills it halfway through its second save; what is on disk then.
fn kill_mid_save(path: &Path, naive: bool) -> Vec<u8> {
    let _ = std::fs::remove_file(path);
    let _ = std::fs::remove_file(marker(path));
    let mut command = Command::new(std::env::current_exe().unwrap());
    command.args(["--exact", "save_forever_when_asked", "--nocapture", "--test-threads", "1"]);
    command.env(CHILD, path).stdout(Stdio::null()).stderr(Stdio::null());
    if naive {
        command.env(NAIVE, "1");
    }
    let mut child = command.spawn().unwrap();
    let started = Instant::now();
    while !marker(path).exists() {
        assert!(started.elapsed() < Duration::from_secs(120), "the writer never reached its second save");
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap(); // SIGKILL on Unix: no destructor, no flush
    child.wait().unwrap();
    std::fs::read(path).unwrap()
}

#[test]
fn a_writer_killed_mid_save_leaves_the_previous_file() {
    let dir = folder("atomic");
    let path = dir.join("codebook.bin");
    let first = codebook(1).to_bytes();
    for trial in 0..3 {
        let bytes = kill_mid_save(&path, false);
        let loaded = Codebook::from_bytes(&bytes).unwrap_or_else(|e| panic!("trial {trial}: {e}"));
        assert_eq!(loaded.metadata, "generation 1", "trial {trial}");
        assert!(bytes == first, "trial {trial}: the first save is not intact");
        // The killed save's temporary file is left behind, beside the intact destination.
        let partial = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().ends_with(".partial"))
            .map(|e| e.path())
            .collect::<Vec<_>>();
        assert_eq!(partial.len(), 1, "trial {trial}: {partial:?}");
        std::fs::remove_file(&partial[0]).unwrap();
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_plain_write_killed_mid_save_is_refused_by_name() {
    // The same kill with a plain `File::create`: the file on disk is cut in half, and the loader
    // says so instead of loading half a codebook.
    let dir = folder("naive");
    let path = dir.join("codebook.bin");
    let bytes = kill_mid_save(&path, true);
    assert_eq!(bytes.len(), codebook(2).to_bytes().len() / 2);
    let e = Codebook::from_bytes(&bytes).unwrap_err().to_string();
    assert!(e.contains("codebook") && (e.contains("checksum") || e.contains("truncated")), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn saved_state_refuses_every_cut_and_flipped_byte() {
    // Codebook and experience buffer, saved as salon saves them: every prefix and a flipped bit in
    // every byte are refused with the file's name.
    let codebook = Codebook::from_centres((0..24).map(|i| i as f32 * 0.5).collect(), 6, false).unwrap();
    let mut buffer = salon_core::buffer::ExperienceBuffer::new(Default::default(), 4).unwrap();
    for i in 0..5 {
        buffer.insert(&[0.1 * i as f32, 0.2, 0.3, 0.4], 1.0 + i as f64, 0.05).unwrap();
    }
    type Load = fn(&[u8]) -> Result<(), String>;
    let cases: [(&str, Vec<u8>, Load); 2] = [
        ("codebook", codebook.to_bytes(), |b| Codebook::from_bytes(b).map(|_| ()).map_err(|e| e.to_string())),
        ("experience buffer", buffer.to_bytes(), |b| {
            salon_core::buffer::ExperienceBuffer::from_bytes(b, Default::default())
                .map(|_| ())
                .map_err(|e| e.to_string())
        }),
    ];
    for (name, bytes, load) in cases {
        load(&bytes).unwrap();
        for cut in 0..bytes.len() {
            let e = load(&bytes[..cut]).expect_err(&format!("{name} cut at {cut} loaded"));
            assert!(e.contains(name), "{e}");
        }
        for at in 0..bytes.len() {
            let mut bad = bytes.clone();
            bad[at] ^= 0x10;
            let e = load(&bad).expect_err(&format!("{name} with byte {at} flipped loaded"));
            assert!(e.contains(name), "{e}");
        }
    }
}

#[test]
fn a_label_file_cut_between_labels_or_edited_is_refused() {
    use salon_vision::labels::{LabelEntry, LabelFile};
    let entry = |name: &str, d: f32| LabelEntry {
        name: name.into(),
        cost: 1.0,
        descriptor: vec![d, 0.25, 0.5],
        backbone: "builtin".into(),
        source: "test".into(),
    };
    let file = LabelFile { checksum: None, labels: vec![entry("tree", 0.125), entry("car", 0.75)] };
    let text = file.to_toml().unwrap();
    let back = LabelFile::from_toml(&text, "labels.toml").unwrap();
    assert_eq!(back.labels, file.labels);
    // Cut just before the second label: valid TOML, one label short.
    let cut = text.rfind("[[labels]]").unwrap();
    let e = LabelFile::from_toml(&text[..cut], "labels.toml").unwrap_err().to_string();
    assert!(e.contains("labels.toml") && e.contains("checksum"), "{e}");
    let edited = text.replace("0.75", "0.5");
    assert!(LabelFile::from_toml(&edited, "labels.toml").is_err());
    // A hand-made file without a checksum still loads.
    let hand = text.lines().skip(1).collect::<Vec<_>>().join("\n");
    assert_eq!(LabelFile::from_toml(&hand, "labels.toml").unwrap().labels, file.labels);
}
