//! Helpers shared by the CLI tests: run the built `salon` from the repository root, and fresh temporary folders.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

pub fn salon(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_salon")).args(args).current_dir(repo()).output().expect("salon runs")
}

/// An empty folder under the system's temporary directory, unique to this test process.
pub fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("salon-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
