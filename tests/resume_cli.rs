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

/// Copies the fixture run directory `name` (written in a per-route format) to `to`.
fn copy_fixture(name: &str, to: &Path) {
    let from = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/run-dir")
        .join(name);
    for entry in walk(&from) {
        let rel = entry.strip_prefix(&from).unwrap();
        let dest = to.join(rel);
        std::fs::create_dir_all(dest.parent().unwrap()).unwrap();
        std::fs::copy(&entry, dest).unwrap();
    }
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut files = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            files.extend(walk(&p));
        } else {
            files.push(p);
        }
    }
    files
}

/// Resumes the fixture `name` to `total` iterations and compares it with a run of `total`
/// iterations from the start in the one format (`train` arguments `fresh`).
fn a_per_route_run_resumes(name: &str, fresh: &[&str], total: usize) {
    let tmp = tempfile::tempdir().unwrap();
    let (old, new) = (tmp.path().join("old"), tmp.path().join("new"));
    copy_fixture(name, &old);
    let total_s = total.to_string();
    let (ok, stdout, stderr) = marvel_ran(&[
        "train",
        "--resume",
        old.to_str().unwrap(),
        "--iters",
        &total_s,
        "--quiet",
    ]);
    assert!(ok, "{name}: {stdout}{stderr}");
    let mut args = vec!["train"];
    args.extend_from_slice(fresh);
    args.extend_from_slice(&[
        "--iters",
        &total_s,
        "--quiet",
        "--out",
        new.to_str().unwrap(),
    ]);
    let (ok, stdout, stderr) = marvel_ran(&args);
    assert!(ok, "{name}: {stdout}{stderr}");
    let (s, f) = (state(&old), state(&new));
    assert_eq!(s["iteration"], total, "{name}: {s}");
    assert_eq!(s["theta"], f["theta"], "{name}: the resumed run differs");
    assert_eq!(s["learner"], f["learner"], "{name}");
    let losses = |v: &serde_json::Value| {
        v["history"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| (r["abstract_loss"].clone(), r["reward"].clone()))
            .collect::<Vec<_>>()
    };
    assert_eq!(losses(&s), losses(&f), "{name}");
    // The resumed directory is written in the one format.
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(old.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["format"], "marvel-train/1");
    let header = |run: &Path| {
        std::fs::read_to_string(run.join("progress.csv"))
            .unwrap()
            .lines()
            .next()
            .unwrap()
            .to_string()
    };
    assert_eq!(header(&old), header(&new));
}

#[test]
fn a_known_dynamics_run_of_the_per_route_format_resumes_as_a_fresh_run_would_have_gone() {
    a_per_route_run_resumes("marvel-run-1", &["lin-pendulum", "--seed", "1"], 5);
}

#[test]
fn an_unknown_dynamics_run_of_the_per_route_format_resumes_as_a_fresh_run_would_have_gone() {
    let tmp = tempfile::tempdir().unwrap();
    let config: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("tests/fixtures/run-dir/marvel-loop-1/config.json"),
        )
        .unwrap(),
    )
    .unwrap();
    let bench = tmp.path().join("unstable-unknown.toml");
    std::fs::write(&bench, config["benchmark_text"].as_str().unwrap()).unwrap();
    a_per_route_run_resumes(
        "marvel-loop-1",
        &[bench.to_str().unwrap(), "--seed", "2", "--keep-going"],
        12,
    );
}
