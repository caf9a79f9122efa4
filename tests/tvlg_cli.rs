//! End-to-end tests of `marvel accuracy`: a small run prints the inaccuracy with its interval and
//! the model-relative semantics and writes a complete HDF5 log; bad inputs get a one-line error
//! and leave no file behind.

use std::process::{Command, Output};

fn marvel(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_marvel"))
        .args(args)
        .output()
        .expect("the marvel binary runs")
}

fn assert_one_line_error(o: &Output, needles: &[&str]) {
    assert!(!o.status.success(), "expected failure");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "one line expected, got: {err}"
    );
    for n in needles {
        assert!(err.contains(n), "error should mention {n:?}: {err}");
    }
}

#[test]
fn accuracy_on_reacher_reports_rates_semantics_and_writes_the_log() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("acc.h5");
    let model = dir.path().join("model.json");
    let o = marvel(&[
        "accuracy",
        "reacher",
        "--rollouts",
        "20",
        "--fit-rollouts",
        "6",
        "--horizon",
        "10",
        "--threads",
        "1",
        "--out",
        out.to_str().unwrap(),
        "--save-model",
        model.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("inaccuracy (states"), "{stdout}");
    assert!(
        stdout.contains("with respect to the learned TVLG model at coverage n = 5"),
        "{stdout}"
    );
    let f = hdf5::File::open(&out).unwrap();
    let states = f.dataset("states").unwrap();
    assert_eq!(states.shape(), vec![20, 11, 9]);
    assert_eq!(f.dataset("upper").unwrap().shape(), vec![11, 9]);
    let lower: Vec<f64> = f.dataset("lower").unwrap().read_raw().unwrap();
    let upper: Vec<f64> = f.dataset("upper").unwrap().read_raw().unwrap();
    assert!(lower.iter().zip(&upper).all(|(l, u)| l <= u));
    // The saved model is loadable and measures again without refitting.
    let again = marvel(&[
        "accuracy",
        "reacher",
        "--model",
        model.to_str().unwrap(),
        "--rollouts",
        "5",
        "--horizon",
        "10",
        "--out",
        dir.path().join("again.h5").to_str().unwrap(),
    ]);
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    // The model's fitted controller stands for the exploration policy it was fitted to; fresh
    // rollouts of another policy would compare two different closed loops.
    let other = dir.path().join("other.json");
    std::fs::write(
        &other,
        r#"{ "kind": "zero", "obs_dim": 11, "act_dim": 2, "log_std": [-1, -1] }"#,
    )
    .unwrap();
    let o = marvel(&[
        "accuracy",
        "reacher",
        "--model",
        model.to_str().unwrap(),
        "--policy",
        other.to_str().unwrap(),
        "--rollouts",
        "5",
        "--horizon",
        "10",
        "--out",
        dir.path().join("other.h5").to_str().unwrap(),
    ]);
    assert_one_line_error(&o, &["fitted to another policy", "other.json"]);
    assert!(!dir.path().join("other.h5").exists());
}

#[test]
fn accuracy_bad_inputs_get_one_line_errors_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.h5");
    let o = marvel(&["accuracy", "no-such-bench", "--out", out.to_str().unwrap()]);
    assert_one_line_error(&o, &["no-such-bench", "hopper"]);
    let o = marvel(&[
        "accuracy",
        "hopper",
        "--coverage=-1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_one_line_error(&o, &["--coverage"]);
    let bad_model = dir.path().join("m.json");
    std::fs::write(&bad_model, "{ \"state_dim\": 3 ").unwrap();
    let o = marvel(&[
        "accuracy",
        "hopper",
        "--model",
        bad_model.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_one_line_error(&o, &["m.json", "line 1"]);
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "only the bad model file remains"
    );
}

#[test]
fn accuracy_fit_actions_applied_regresses_on_the_clipped_actions() {
    // Action noise σ = e ≈ 2.7 on Reacher's ±1 control range: most sampled actions are clipped.
    // The fitted controller's action variance is the sampled one (≈ 7.4) by default and at
    // most about 1 (a variable inside [−1, 1]) when the fit sees the applied actions.
    let dir = tempfile::tempdir().unwrap();
    let policy = dir.path().join("wide.json");
    std::fs::write(
        &policy,
        r#"{ "kind": "zero", "obs_dim": 11, "act_dim": 2, "log_std": [1, 1] }"#,
    )
    .unwrap();
    let mean_action_variance = |which: &str| {
        let model = dir.path().join(format!("{which}.json"));
        let o = marvel(&[
            "accuracy",
            "reacher",
            "--policy",
            policy.to_str().unwrap(),
            "--rollouts",
            "2",
            "--fit-rollouts",
            "30",
            "--horizon",
            "10",
            "--threads",
            "1",
            "--fit-actions",
            which,
            "--out",
            dir.path().join(format!("{which}.h5")).to_str().unwrap(),
            "--save-model",
            model.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
        let covs = json["controller"]["covariances"].as_array().unwrap();
        let mut sum = 0.0;
        for c in covs {
            // nalgebra's layout: [column-major entries, rows, columns].
            let v = c[0].as_array().unwrap();
            sum += (v[0].as_f64().unwrap() + v[3].as_f64().unwrap()) / 2.0;
        }
        sum / covs.len() as f64
    };
    let (sampled, applied) = (
        mean_action_variance("sampled"),
        mean_action_variance("applied"),
    );
    assert!(sampled > 4.0, "sampled: {sampled}");
    assert!(applied < 1.6, "applied: {applied}");
}

#[test]
fn accuracy_controller_policy_without_a_policy_closes_the_loop_with_the_exploration_policy() {
    // The exploration policy ignores the state, so it is a linear-Gaussian policy over the
    // verification state as well: the symbolic rollout runs it exactly, with no fitted stand-in.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("acc.h5");
    let run = |controller: &str, out: &std::path::Path| {
        marvel(&[
            "accuracy",
            "reacher",
            "--controller",
            controller,
            "--rollouts",
            "40",
            "--fit-rollouts",
            "8",
            "--horizon",
            "10",
            "--threads",
            "1",
            "--json",
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let o = run("policy", &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["states"], 400, "{j}");
    // The tightness summary is there, over the 10 steps × 9 coordinates less the ones whose
    // real states do not spread.
    let pairs = j["tightness"]["pairs"].as_u64().unwrap();
    assert!(pairs > 0 && pairs <= 90, "{j}");
    assert!(j["tightness"]["median"].as_f64().unwrap() > 0.0, "{j}");
    assert_eq!(j["tightness_per_coordinate"].as_array().unwrap().len(), 9);
    assert!(out.is_file());
    // The fitted controller's result differs from the exact policy's (another closed loop).
    let fitted = dir.path().join("fitted.h5");
    let f = run("fitted", &fitted);
    assert!(f.status.success(), "{}", String::from_utf8_lossy(&f.stderr));
    let jf: serde_json::Value = serde_json::from_slice(&f.stdout).unwrap();
    assert_ne!(jf["tightness"], j["tightness"]);
}

#[test]
fn accuracy_reports_tightness_in_its_text_and_its_log() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("acc.h5");
    let o = marvel(&[
        "accuracy",
        "reacher",
        "--rollouts",
        "30",
        "--fit-rollouts",
        "8",
        "--horizon",
        "5",
        "--threads",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        stdout.contains("tightness (box width / real [0.1 %, 99.9 %] range"),
        "{stdout}"
    );
    assert!(stdout.contains("tightness per dimension"), "{stdout}");
    let f = hdf5::File::open(&out).unwrap();
    let ratio: Vec<f64> = f.dataset("tightness").unwrap().read_raw().unwrap();
    assert_eq!(ratio.len(), 6 * 9);
    // Step 0 has no ratio; later steps have some.
    assert!(ratio[..9].iter().all(|r| r.is_nan()));
    assert!(ratio[9..].iter().any(|r| r.is_finite() && *r > 0.0));
    let median: f64 = f.attr("tightness_median").unwrap().read_scalar().unwrap();
    assert!(median.is_finite());
}

/// `marvel accuracy reacher --json` with a short fit and the extra flags, as parsed JSON.
fn accuracy_json(dir: &std::path::Path, name: &str, extra: &[&str]) -> serde_json::Value {
    let out = dir.join(format!("{name}.h5"));
    let mut args = vec![
        "accuracy",
        "reacher",
        "--rollouts",
        "20",
        "--fit-rollouts",
        "30",
        "--horizon",
        "8",
        "--threads",
        "1",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = marvel(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn accuracy_fit_flags_reach_the_fit_and_the_summary_records_them() {
    let dir = tempfile::tempdir().unwrap();
    let base = accuracy_json(dir.path(), "base", &[]);
    assert_eq!(base["fit"]["prior"]["strength"], 1.0);
    assert_eq!(base["fit"]["prior"]["max_clusters"], 20);
    assert_eq!(base["fit"]["regularization"], 1e-6);
    assert_eq!(base["fit"]["held_out_noise"], true);
    assert_eq!(base["fit"]["residual_dof_correction"], true);
    let changed = accuracy_json(
        dir.path(),
        "changed",
        &[
            "--prior-strength",
            "0",
            "--fit-regularization",
            "1e-3",
            "--no-held-out-noise",
            "--no-dof-correction",
        ],
    );
    assert!(changed["fit"]["prior"].is_null(), "{}", changed["fit"]);
    assert_eq!(changed["fit"]["regularization"], 1e-3);
    assert_eq!(changed["fit"]["held_out_noise"], false);
    assert_eq!(changed["fit"]["residual_dof_correction"], false);
    // A regulariser of 1e-3 floors every Σ_t at about 1e-3: boxes far wider than the default's.
    let tight = |j: &serde_json::Value| j["tightness"]["median"].as_f64().unwrap();
    assert!(tight(&changed) > tight(&base), "{changed} vs {base}");
    let strong = accuracy_json(
        dir.path(),
        "strong",
        &["--prior-strength", "10", "--prior-clusters", "4"],
    );
    assert_eq!(strong["fit"]["prior"]["strength"], 10.0);
    assert_eq!(strong["fit"]["prior"]["max_clusters"], 4);
}

#[test]
fn accuracy_bad_fit_choices_get_one_line_errors_naming_the_flag_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("acc.h5");
    let out = out.to_str().unwrap();
    for (flag, value, needle) in [
        ("--prior-strength", "-1", "--prior-strength"),
        ("--prior-strength", "inf", "--prior-strength"),
        ("--prior-clusters", "1", "--prior-clusters"),
        ("--fit-regularization", "0", "--fit-regularization"),
        ("--fit-regularization", "nan", "--fit-regularization"),
    ] {
        let arg = format!("{flag}={value}");
        let o = marvel(&["accuracy", "reacher", &arg, "--out", out]);
        assert_one_line_error(&o, &[needle]);
        assert!(!std::path::Path::new(out).exists());
    }
    // The fit's choices do not apply to a loaded model.
    let o = marvel(&[
        "accuracy",
        "reacher",
        "--model",
        "m.json",
        "--prior-strength",
        "2",
        "--out",
        out,
    ]);
    assert_one_line_error(&o, &["--prior-strength", "--model"]);
}
