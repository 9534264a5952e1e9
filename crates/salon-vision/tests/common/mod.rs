//! Helpers shared by salon-vision's tests.

use std::path::{Path, PathBuf};

/// A file of the real data sets (`../shared/data/real`), or none, with a notice, when this
/// checkout lacks it. A user's checkout may lack the data; CI (`CI=true`) must have it.
pub fn real(path: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real").join(path);
    if p.exists() {
        Some(p)
    } else {
        assert!(std::env::var("CI").as_deref() != Ok("true"), "CI: {} is missing", p.display());
        eprintln!("NOTICE: {} is absent; skipping", p.display());
        None
    }
}
