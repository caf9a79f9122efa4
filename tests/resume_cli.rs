//! End-to-end: `train --resume DIR --iters N` with N above the budget a finished run used
//! continues it up to N, for every kind of run (known dynamics with Marvel or NPG, the
//! unknown-dynamics Marvel loop), and the continued run is the run a budget of N from the start
//! would have been.

mod common;
use common::{marvel, marvel_ran};

use std::path::Path;

fn state(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("state.json")).unwrap()).unwrap()
}

fn config_iters(run: &Path) -> u64 {
    let c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap();
    c["iters"].as_u64().unwrap()
}

fn progress_rows(run: &Path) -> usize {
    std::fs::read_to_string(run.join("progress.csv"))
        .unwrap()
        .lines()
        .count()
        - 1
}

/// Trains `bench` for `first` iterations, resumes it with `--iters total`, and compares it with
/// a run of `total` iterations from the start.
fn resume_continues(bench: &str, extra: &[&str], first: usize, total: usize) {
    let tmp = tempfile::tempdir().unwrap();
    let (short, long) = (tmp.path().join("short"), tmp.path().join("long"));
    let train = |out: &Path, iters: usize| {
        let iters = iters.to_string();
        let mut args = vec!["train", bench, "--iters", &iters, "--quiet"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", out.to_str().unwrap()]);
        let (ok, stdout, stderr) = marvel_ran(&args);
        assert!(ok, "{bench}: {stdout}{stderr}");
    };
    train(&short, first);
    assert_eq!(state(&short)["done"], true, "{bench}");
    assert_eq!(state(&short)["iteration"], first, "{bench}");
    let total_s = total.to_string();
    let (ok, stdout, stderr) = marvel_ran(&[
        "train",
        "--resume",
        short.to_str().unwrap(),
        "--iters",
        &total_s,
        "--quiet",
    ]);
    assert!(ok, "{bench}: {stdout}{stderr}");
    let s = state(&short);
    assert_eq!(s["iteration"], total, "{bench}: {s}");
    assert_eq!(s["done"], true, "{bench}");
    assert_eq!(progress_rows(&short), total, "{bench}");
    assert_eq!(config_iters(&short), total as u64, "{bench}");
    assert!(
        stdout.contains(&format!("{total} iterations")),
        "{bench}: {stdout}"
    );
    train(&long, total);
    assert_eq!(
        s["theta"],
        state(&long)["theta"],
        "{bench}: the continued run differs from an uninterrupted one"
    );
}

#[test]
fn resume_with_a_larger_budget_continues_a_finished_known_dynamics_marvel_run() {
    resume_continues("satellite", &[], 2, 4);
}

#[test]
fn resume_with_a_larger_budget_continues_a_finished_npg_run() {
    resume_continues("satellite", &["--method", "npg"], 2, 4);
}

#[test]
fn resume_with_a_larger_budget_continues_a_finished_unknown_dynamics_loop() {
    resume_continues("acc-unknown", &["--keep-going"], 1, 2);
}

#[test]
fn resume_of_a_verified_run_continues_nothing_and_keeps_its_config() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("sat");
    let run_s = run.to_str().unwrap();
    let (ok, stdout, stderr) = marvel(&[
        "train",
        "satellite",
        "--iters",
        "400",
        "--quiet",
        "--out",
        run_s,
    ]);
    assert!(ok && stdout.contains("VERIFIED"), "{stdout}{stderr}");
    let config = std::fs::read(run.join("config.json")).unwrap();
    let iteration = state(&run)["iteration"].clone();
    let (ok, stdout, _) = marvel(&["train", "--resume", run_s, "--iters", "900", "--quiet"]);
    assert!(ok && stdout.contains("VERIFIED"), "{stdout}");
    assert_eq!(std::fs::read(run.join("config.json")).unwrap(), config);
    assert_eq!(state(&run)["iteration"], iteration);
}
