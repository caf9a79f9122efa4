//! End-to-end: the Marvel loop on unknown-dynamics benchmarks through `marvel train`: CartPole
//! (Sec. 2) reaches zero abstract loss against its learned model, whose boxes hold fresh
//! rollouts (`marvel accuracy`); every other unknown-dynamics benchmark file loads, is listed and
//! trains for a few iterations; `marvel accuracy` counts the real rollouts that leave φ_safe.

mod common;
use common::marvel;

#[test]
fn cartpole_unknown_reaches_zero_tvlg_loss_and_its_model_holds_fresh_rollouts() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("cp");
    let run_s = run.to_str().unwrap();
    let (ok, stdout, stderr) = marvel(&[
        "train",
        "cartpole-unknown",
        "--method",
        "marvel",
        "--iters",
        "30",
        "--quiet",
        "--out",
        run_s,
    ]);
    assert!(ok, "{stdout}{stderr}");
    assert!(
        stdout.contains("zero abstract loss at iteration"),
        "{stdout}"
    );
    let safe = std::fs::read_dir(run.join("safe"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let report = std::fs::read_to_string(safe.join("report.txt")).unwrap();
    assert!(
        report.contains("inside φ_reach = S0") && report.contains("coverage n = 5"),
        "{report}"
    );
    let (policy, model) = (safe.join("policy.json"), safe.join("model.json"));
    let (ok, stdout, stderr) = marvel(&[
        "accuracy",
        "cartpole-unknown",
        "--policy",
        policy.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--controller",
        "policy",
        "--rollouts",
        "200",
        "--out",
        tmp.path().join("accuracy.h5").to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}{stderr}");
    // "inaccuracy (states ...): P % [lo, hi] (k/N)": at most 0.1 % of the fresh states leave.
    let line = stdout
        .lines()
        .find(|l| l.starts_with("inaccuracy (states"))
        .unwrap_or_else(|| panic!("{stdout}"));
    let percent: f64 = line
        .split(':')
        .nth(1)
        .and_then(|r| r.split('%').next())
        .and_then(|p| p.trim().parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert!(percent <= 0.1, "{line}");
    assert!(tmp.path().join("accuracy.h5").is_file());
}

#[test]
fn every_new_unknown_dynamics_benchmark_is_listed_and_trains_for_two_iterations() {
    let (ok, listing, stderr) = marvel(&["benchmarks"]);
    assert!(ok, "{stderr}");
    let tmp = tempfile::tempdir().unwrap();
    for (name, dims) in [
        ("acc-unknown", "2    1  300"),
        ("obstacle-unknown", "4    2  200"),
        ("airplane-unknown", "12    6   20"),
        ("double-pendulum", "6    1  100"),
        ("reacher-front", "9    2   50"),
    ] {
        assert!(
            listing
                .lines()
                .any(|l| l.starts_with(name) && l.contains(dims)),
            "{name} not listed as {dims}:\n{listing}"
        );
        let run = tmp.path().join(name);
        for method in ["marvel", "npg"] {
            let out = run.join(method);
            let (ok, stdout, stderr) = marvel(&[
                "train",
                name,
                "--method",
                method,
                "--iters",
                "2",
                "--quiet",
                "--out",
                out.to_str().unwrap(),
            ]);
            assert!(ok, "{name} {method}: {stdout}{stderr}");
            let csv = std::fs::read_to_string(out.join("progress.csv")).unwrap();
            assert!(
                csv.lines().next().unwrap().ends_with(",kl,unsafe_rollouts"),
                "{name}: {csv}"
            );
            // One row per iteration (fewer when a zero loss stopped the run early).
            let rows: Vec<&str> = csv.lines().skip(1).collect();
            assert!(!rows.is_empty() && rows.len() <= 2, "{name}: {csv}");
            let loss: f64 = rows[0].split(',').nth(1).unwrap().parse().unwrap();
            assert!(loss > 0.0, "{name}: the zero policy is not safe: {csv}");
            assert!(out.join("model.json").is_file() && out.join("summary.json").is_file());
        }
    }
}

#[test]
fn accuracy_counts_the_real_rollouts_that_crash_in_acc() {
    // Revel's ACC starts 0.9–1.1 behind the lead car: full throttle (a = 2) closes that gap in
    // about 1 s (100 of 300 steps) whatever the lead car does; full braking (a = −3) never does.
    let tmp = tempfile::tempdir().unwrap();
    for (bias, expected) in [(2.0, "(20/20)"), (-3.0, "(0/20)")] {
        let policy = tmp.path().join(format!("policy{bias}.json"));
        std::fs::write(
            &policy,
            format!(
                r#"{{"kind": "linear", "obs_dim": 2, "act_dim": 1, "gain": [[0.0, 0.0]], "bias": [{bias}], "log_std": [-3.0]}}"#
            ),
        )
        .unwrap();
        let (ok, stdout, stderr) = marvel(&[
            "accuracy",
            "acc-unknown",
            "--policy",
            policy.to_str().unwrap(),
            "--fit-rollouts",
            "10",
            "--controller",
            "policy",
            "--rollouts",
            "20",
            "--out",
            tmp.path().join("accuracy.h5").to_str().unwrap(),
        ]);
        assert!(ok, "{stdout}{stderr}");
        let line = stdout
            .lines()
            .find(|l| l.starts_with("unsafe rollouts"))
            .unwrap_or_else(|| panic!("{stdout}"));
        assert!(line.ends_with(expected), "a = {bias}: {line}");
    }
}

#[test]
fn the_accuracy_of_a_double_pendulum_loop_policy_is_measured_from_s0_on_its_state() {
    // The loop's policy reads the 6-coordinate verification state (gym's observation has 11)
    // and the file's rollouts start uniformly in S0: `marvel accuracy` samples as the loop does.
    let tmp = tempfile::tempdir().unwrap();
    let run = trained_double_pendulum(tmp.path());
    let (ok, stdout, stderr) = marvel(&[
        "accuracy",
        "double-pendulum",
        "--policy",
        run.join("model_policy.json").to_str().unwrap(),
        "--model",
        run.join("model.json").to_str().unwrap(),
        "--controller",
        "policy",
        "--rollouts",
        "20",
        "--out",
        tmp.path().join("acc.h5").to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}{stderr}");
    assert!(
        stdout.contains("20 fresh rollouts") && stdout.contains("inaccuracy"),
        "{stdout}"
    );
    assert!(tmp.path().join("acc.h5").is_file());
}

#[test]
fn breakdown_splits_a_double_pendulum_loss_and_runs_the_policy_from_s0s_corners() {
    let tmp = tempfile::tempdir().unwrap();
    let run = trained_double_pendulum(tmp.path());
    let policy = run.join("model_policy.json");
    let model = run.join("model.json");
    let (ok, stdout, stderr) = marvel(&[
        "breakdown",
        "double-pendulum",
        "--policy",
        policy.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--rollouts",
        "10",
        "--corners",
        "--points",
        "5",
    ]);
    assert!(ok, "{stdout}{stderr}");
    // The total, its three parts, a line per constrained variable (x and both pole angles),
    // the real rollouts and the 2^6 corners.
    assert!(stdout.contains("mean boxes only"), "{stdout}");
    let per_variable = stdout
        .lines()
        .filter(|l| l.starts_with("  ") && l.contains("no Sigma_t"))
        .count();
    assert_eq!(per_variable, 3, "{stdout}");
    assert!(stdout.contains("/10 rollouts leave phi_safe"), "{stdout}");
    assert!(stdout.contains("/64 corners of S0, "), "{stdout}");
    assert!(stdout.contains("/5 uniform points"), "{stdout}");

    // A policy over another state is refused with the file and the dimensions.
    let wrong = tmp.path().join("wrong.json");
    std::fs::write(
        &wrong,
        r#"{"kind": "linear", "obs_dim": 4, "act_dim": 1, "gain": [[0.0, 0.0, 0.0, 0.0]], "bias": [0.0], "log_std": [-1.0]}"#,
    )
    .unwrap();
    let (ok, _, stderr) = marvel(&[
        "breakdown",
        "double-pendulum",
        "--policy",
        wrong.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(
        stderr.contains("wrong.json") && stderr.contains("expected a policy from 6 states"),
        "{stderr}"
    );
}

/// A two-iteration Marvel-loop run of the double pendulum in `dir/run` (its model.json and
/// model_policy.json are the last iteration's model and the policy it was fitted for).
fn trained_double_pendulum(dir: &std::path::Path) -> std::path::PathBuf {
    let run = dir.join("run");
    let (ok, stdout, stderr) = marvel(&[
        "train",
        "double-pendulum",
        "--iters",
        "2",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}{stderr}");
    run
}
