//! `salon replay` and `salon bench replay` through the binary: the command's output. The
//! replay itself is tested in-process in salon-pipeline.

mod common;

use common::{repo, salon, temp};

/// The real data sits beside the checkout; without it those tests say so and pass, except in
/// CI (`CI=true`), where its absence is a failure.
fn have_real_data() -> bool {
    let dir = repo().join("../shared/data/real");
    if !dir.exists() {
        assert!(std::env::var("CI").as_deref() != Ok("true"), "CI: {} is missing", dir.display());
        eprintln!("NOTICE: {} is absent; skipping", dir.display());
    }
    dir.exists()
}

#[test]
fn a_bad_profile_is_refused_with_its_name() {
    let dir = temp("replay-cli-bad");
    let o = salon(&[
        "replay",
        "--bag",
        "nowhere.mcap",
        "--profile",
        "no/such/profile.toml",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("no/such/profile.toml"), "{err}");
}

/// `salon bench replay` prints one Markdown table on stdout, a row per recording and stage, with
/// nothing of the simulator it runs in between; the message counts are the recordings' own.
#[test]
fn bench_replay_prints_only_its_table() {
    if !have_real_data() {
        return;
    }
    let out = temp("bench-replay");
    let data = repo().join("../shared/data/real");
    let o = salon(&[
        "bench",
        "replay",
        "--sim-seconds",
        "2",
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    let lines: Vec<&str> = stdout.lines().filter(|l| !l.trim().is_empty()).collect();
    assert!(lines.iter().all(|l| l.starts_with('|')), "not a table:\n{stdout}");
    // A header, its rule, and read + decode and `salon replay` for each of three recordings.
    assert_eq!(lines.len(), 2 + 6, "{stdout}");
    // The Husky recording has 16 806 messages (the data folder's README), in the bag and the MCAP.
    assert_eq!(lines.iter().filter(|l| l.contains("| 16806 |")).count(), 4, "{stdout}");
}
