//! End-to-end: the Marvel loop on unknown-dynamics benchmarks through `marvel train`: CartPole
//! (Sec. 2) reaches zero abstract loss against its learned model, whose boxes hold fresh
//! rollouts (`marvel accuracy`); every other unknown-dynamics benchmark file loads, is listed and
//! trains for a few iterations; `marvel accuracy` counts the real rollouts that leave φ_safe.

mod common;
use common::{marvel, marvel_ran};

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
    // The verdict names its scope: the learned model at its coverage, for all time (φ_reach = S0).
    assert!(
        stdout.contains(
            "VERIFIED with respect to the learned TVLG model at coverage n = 5 (states within 5 \
             standard deviations of their mean in every coordinate; not a proof about the real \
             environment), for all time: every rollout from S0 stays safe and returns into S0 \
             within K = "
        ),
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
        report.contains("inside φ_reach = S0")
            && report.contains("VERIFIED with respect to the learned TVLG model at coverage n = 5"),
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
            let (ok, stdout, stderr) = marvel_ran(&[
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
                r#"{{"kind": "linear", "obs_dim": 2, "act_dim": 1, "gain": [[0.0, 0.0]], "bias": [{bias}], "log_std": [-3.0], "state_layout": "variables/x,v"}}"#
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

    // --save-model writes the model fitted here, with its layout.
    let saved = tmp.path().join("saved.json");
    let (ok, stdout, stderr) = marvel(&[
        "accuracy",
        "double-pendulum",
        "--policy",
        run.join("model_policy.json").to_str().unwrap(),
        "--fit-rollouts",
        "5",
        "--controller",
        "policy",
        "--rollouts",
        "5",
        "--save-model",
        saved.to_str().unwrap(),
        "--out",
        tmp.path().join("acc.h5").to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}{stderr}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&saved).unwrap()).unwrap();
    assert_eq!(v["state_layout"], "double-pendulum/1");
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
        r#"{"kind": "linear", "obs_dim": 4, "act_dim": 1, "gain": [[0.0, 0.0, 0.0, 0.0]], "bias": [0.0], "log_std": [-1.0], "state_layout": "double-pendulum/1"}"#,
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

    // A policy or a model recording another layout is refused, naming the file.
    let (other_policy, other_model) = (tmp.path().join("p.json"), tmp.path().join("m.json"));
    with_field(&policy, "state_layout", "pusher/1", &other_policy);
    with_field(&model, "state_layout", "thrower/2", &other_model);
    for (p, m, bad) in [
        (&other_policy, &model, &other_policy),
        (&policy, &other_model, &other_model),
    ] {
        let (ok, _, stderr) = marvel(&[
            "breakdown",
            "double-pendulum",
            "--policy",
            p.to_str().unwrap(),
            "--model",
            m.to_str().unwrap(),
            "--rollouts",
            "1",
        ]);
        assert!(!ok);
        assert!(
            stderr.contains(&format!("{}: field `state_layout` is \"", bad.display()))
                && stderr.contains("expected \"double-pendulum/1\""),
            "{stderr}"
        );
    }
}

#[test]
fn plot_refuses_a_runs_policy_or_model_without_the_state_layout_or_of_another_layout() {
    let tmp = tempfile::tempdir().unwrap();
    let run = trained_double_pendulum(tmp.path());
    let plot = |out: &str| {
        marvel(&[
            "plot",
            "--run",
            run.to_str().unwrap(),
            "--rollouts",
            "2",
            "--out",
            tmp.path().join(out).to_str().unwrap(),
        ])
    };
    let (ok, stdout, stderr) = plot("a.png");
    assert!(ok, "{stdout}{stderr}");
    let (policy, model) = (run.join("model_policy.json"), run.join("model.json"));
    for (f, out) in [(&policy, "b.png"), (&model, "c.png")] {
        let original = std::fs::read(f).unwrap();
        without_field(f, &["state_layout"], f);
        let (ok, _, stderr) = plot(out);
        assert!(!ok);
        assert!(
            stderr.contains(&format!(
                "{}: field `state_layout` is missing: expected \"double-pendulum/1\"",
                f.display()
            )),
            "{stderr}"
        );
        assert!(!tmp.path().join(out).exists());
        std::fs::write(f, original).unwrap();
    }
    with_field(&policy, "state_layout", "pusher/1", &policy);
    let (ok, _, stderr) = plot("d.png");
    assert!(!ok);
    assert!(
        stderr.contains("model_policy.json: field `state_layout` is \"pusher/1\", expected \"double-pendulum/1\""),
        "{stderr}"
    );
    assert!(!tmp.path().join("d.png").exists());
}

#[test]
fn hopper_files_without_the_state_layout_or_of_another_layout_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let path = |name: &str| tmp.path().join(name).to_str().unwrap().to_string();
    let (model, out) = (path("model.json"), path("a.h5"));
    let accuracy = |extra: &[&str]| {
        let mut args = vec![
            "accuracy",
            "hopper",
            "--fit-rollouts",
            "5",
            "--rollouts",
            "3",
            "--horizon",
            "5",
            "--out",
            &out,
        ];
        args.extend_from_slice(extra);
        marvel(&args)
    };
    let (ok, stdout, stderr) = accuracy(&["--save-model", &model]);
    assert!(ok, "{stdout}{stderr}");
    let (ok, stdout, stderr) = accuracy(&["--model", &model]);
    assert!(ok, "{stdout}{stderr}");
    // A Hopper model without the field: refused, naming the file and the field.
    let old = path("old.json");
    without_field(model.as_ref(), &["state_layout"], old.as_ref());
    let (ok, _, stderr) = accuracy(&["--model", &old]);
    assert!(!ok);
    assert!(
        stderr.contains(&format!(
            "{old}: field `state_layout` is missing: expected \"hopper/1\""
        )),
        "{stderr}"
    );
    // --save-model saves what is fitted here: not with --model.
    let (ok, _, stderr) = accuracy(&["--model", &model, "--save-model", &model]);
    assert!(!ok && stderr.contains("cannot be used with"), "{stderr}");

    // --controller policy: a linear policy over the verification state needs the field; one
    // recording another task's layout is refused before anything is sampled.
    let policy = path("policy.json");
    let zeros = format!("[{}]", ["0.0"; 11].join(", "));
    let text = format!(
        r#"{{"kind": "linear", "obs_dim": 11, "act_dim": 3, "gain": [{}], "bias": [0, 0, 0], "log_std": [-1, -1, -1]}}"#,
        [zeros.as_str(); 3].join(", ")
    );
    std::fs::write(&policy, &text).unwrap();
    let with_policy = ["--controller", "policy", "--policy", &policy];
    let (ok, _, stderr) = accuracy(&with_policy);
    assert!(!ok);
    assert!(
        stderr.contains(&format!("{policy}: field `state_layout` is missing")),
        "{stderr}"
    );
    with_field(policy.as_ref(), "state_layout", "hopper/1", policy.as_ref());
    let (ok, stdout, stderr) = accuracy(&[
        "--model",
        &model,
        "--controller",
        "policy",
        "--policy",
        &policy,
    ]);
    assert!(ok, "{stdout}{stderr}");
    with_field(policy.as_ref(), "state_layout", "pusher/1", policy.as_ref());
    let (ok, _, stderr) = accuracy(&["--controller", "policy", "--policy", &policy]);
    assert!(!ok);
    assert!(
        stderr.contains(&format!(
            "{policy}: field `state_layout` is \"pusher/1\", expected \"hopper/1\""
        )),
        "{stderr}"
    );
}

#[test]
fn accuracy_reports_a_native_files_own_error_not_the_mujoco_parsers() {
    let tmp = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/benchmarks/cartpole-unknown.toml"
    ))
    .unwrap();
    let bad = text.replace("\nrollouts = 50\n", "\nrollouts = -3\n");
    assert_ne!(bad, text);
    let file = tmp.path().join("neg.toml");
    std::fs::write(&file, bad).unwrap();
    let policy = tmp.path().join("zero.json");
    std::fs::write(&policy, r#"{"kind": "zero", "obs_dim": 4, "act_dim": 1}"#).unwrap();
    let (ok, _, stderr) = marvel(&[
        "accuracy",
        file.to_str().unwrap(),
        "--policy",
        policy.to_str().unwrap(),
        "--out",
        tmp.path().join("n.h5").to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(
        stderr.contains("neg.toml: field `tvlg.")
            && stderr.contains("integer `-3`, expected usize"),
        "{stderr}"
    );
    assert!(!stderr.contains("action_high"), "{stderr}");
}

/// A two-iteration Marvel-loop run of the double pendulum in `dir/run` (its model.json and
/// model_policy.json are the last iteration's model and the policy it was fitted for).
fn trained_double_pendulum(dir: &std::path::Path) -> std::path::PathBuf {
    let run = dir.join("run");
    let (ok, stdout, stderr) = marvel_ran(&[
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

/// `path`'s JSON edited by `edit`, written to `out`.
fn edit_json(
    path: &std::path::Path,
    out: &std::path::Path,
    edit: impl FnOnce(&mut serde_json::Value),
) {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(out, serde_json::to_string(&v).unwrap()).unwrap();
}

/// `path`'s JSON with the top-level `key` set to the string `value`, written to `out`.
fn with_field(path: &std::path::Path, key: &str, value: &str, out: &std::path::Path) {
    edit_json(path, out, |v| v[key] = value.into());
}

/// `path`'s JSON with the key path `keys` removed (e.g. `["controller", "held_out_noise"]`),
/// written to `out`: a file as marvel wrote it before the field existed.
fn without_field(path: &std::path::Path, keys: &[&str], out: &std::path::Path) {
    edit_json(path, out, |v| {
        let (last, parents) = keys.split_last().unwrap();
        let mut obj = v;
        for k in parents {
            obj = obj.get_mut(*k).unwrap();
        }
        assert!(
            obj.as_object_mut().unwrap().remove(*last).is_some(),
            "{keys:?}"
        );
    });
}

#[test]
fn thrower_files_without_the_state_layout_or_the_controllers_noise_rule_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let path = |name: &str| tmp.path().join(name).to_str().unwrap().to_string();
    let model = path("model.json");
    let accuracy = |extra: &[&str]| {
        let mut args = vec![
            "accuracy",
            "thrower",
            "--fit-rollouts",
            "5",
            "--rollouts",
            "5",
            "--horizon",
            "5",
        ];
        args.extend_from_slice(extra);
        marvel(&args)
    };
    let out = path("a.h5");
    let (ok, stdout, stderr) = accuracy(&["--save-model", &model, "--out", &out]);
    assert!(ok, "{stdout}{stderr}");
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(saved["state_layout"], "thrower/2");
    assert_eq!(saved["controller"]["held_out_noise"], true);
    // The current file loads.
    let (ok, stdout, stderr) = accuracy(&["--model", &model, "--out", &out]);
    assert!(ok, "{stdout}{stderr}");

    // A model without the field: refused, naming the file, the field and the layout expected.
    let old = path("old.json");
    without_field(model.as_ref(), &["state_layout"], old.as_ref());
    let (ok, _, stderr) = accuracy(&["--model", &old, "--out", &out]);
    assert!(!ok);
    assert!(
        stderr.contains(&format!(
            "{old}: field `state_layout` is missing: expected \"thrower/2\""
        )),
        "{stderr}"
    );
    // A fitted controller that does not say how its S_t was estimated: refused when read.
    let in_sample = path("in-sample.json");
    without_field(
        model.as_ref(),
        &["controller", "held_out_noise"],
        in_sample.as_ref(),
    );
    let (ok, _, stderr) = accuracy(&["--model", &in_sample, "--out", &out]);
    assert!(!ok);
    assert!(
        stderr.contains(&format!("{in_sample}: line 1, column"))
            && stderr.contains("missing field `held_out_noise`"),
        "{stderr}"
    );

    // A loop policy over Thrower's 19 coordinates without the field: refused before sampling.
    let policy = path("policy.json");
    let zeros = format!("[{}]", ["0.0"; 19].join(", "));
    std::fs::write(
        &policy,
        format!(
            r#"{{"kind": "linear", "obs_dim": 19, "act_dim": 7, "gain": [{}], "bias": [0, 0, 0, 0, 0, 0, 0], "log_std": [-1, -1, -1, -1, -1, -1, -1]}}"#,
            [zeros.as_str(); 7].join(", ")
        ),
    )
    .unwrap();
    let (ok, _, stderr) = accuracy(&["--policy", &policy, "--out", &out]);
    assert!(!ok);
    assert!(
        stderr.contains(&format!("{policy}: field `state_layout` is missing")),
        "{stderr}"
    );
}

#[test]
fn an_s0_no_start_can_meet_is_refused_with_the_file_field_and_variable_before_any_output() {
    let tmp = tempfile::tempdir().unwrap();
    // reacher-front with a fingertip offset dx no arm pose and target of S0 gives.
    let file = tmp.path().join("far.toml");
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/benchmarks/reacher-front.toml"
    ))
    .unwrap();
    let far = text.replace("0.036 <= dx <= 0.141", "0.5 <= dx <= 0.6");
    assert_ne!(far, text);
    std::fs::write(&file, far).unwrap();
    let file_s = file.to_str().unwrap();
    let run = tmp.path().join("run");
    let (ok, _, stderr) = marvel(&[
        "train",
        file_s,
        "--iters",
        "1",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(!ok);
    for part in [
        format!("{file_s}: field `s0`: no start inside S0 in 10000 uniform draws"),
        "variable `dx` (reacher's coordinate 6, fingertip - target x)".to_string(),
        "against S0's [0.5, 0.6]".to_string(),
    ] {
        assert!(stderr.contains(&part), "{part}: {stderr}");
    }
    assert!(!run.exists(), "no run directory is left behind");
    let h5 = tmp.path().join("acc.h5");
    let (ok, _, stderr) = marvel(&["accuracy", file_s, "--out", h5.to_str().unwrap()]);
    assert!(!ok && stderr.contains("field `s0`"), "{stderr}");
    // A guard (the log is written atomically and only at the end, so it was never left before
    // either); the run directory's assert above is the one this check is for.
    assert!(!h5.exists());
}

/// The embedded CartPole-unknown starts from mjrl's zero policy (no gain solved from a model
/// or the equations) and reaches zero loss within the paper's 65 iterations on another seed
/// than the first test's, ending at that policy.
#[test]
fn cartpole_unknown_reaches_zero_loss_from_the_zero_policy_on_seed_one() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("cp1");
    let (ok, stdout, stderr) = marvel(&[
        "train",
        "cartpole-unknown",
        "--seed",
        "1",
        "--iters",
        "65",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}{stderr}");
    assert!(
        stdout.contains("zero abstract loss at iteration"),
        "{stdout}"
    );
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["dynamics"]["unknown"]["tvlg"]["init"], "zero");
    // Iteration 0 samples the zero policy: every rollout falls, the model is shorter than T.
    let csv = std::fs::read_to_string(run.join("progress.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert!(rows[0].starts_with("0,inf,"), "{csv}");
    assert!(rows.last().unwrap().split(',').nth(1) == Some("0"), "{csv}");
    assert!(rows.len() <= 65, "{csv}");
}
