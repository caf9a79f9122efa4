//! End-to-end: `marvel train` writes a verified policy whose certificate `marvel
//! check-certificate` confirms; `--resume` of a missing or corrupt directory is a one-line error;
//! `--policy FILE` starts a run from a policy file (JSON or ONNX) of the benchmark's shape.

mod common;
use common::marvel;

#[test]
fn train_writes_a_verified_policy_that_check_certificate_confirms() {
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
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("VERIFIED") && stdout.contains("0 violations in 100000"),
        "{stdout}"
    );
    for f in [
        "config.json",
        "state.json",
        "progress.csv",
        "policy.json",
        "verified_policy.json",
        "certificate.json",
        "summary.json",
        "plots/loss.png",
    ] {
        assert!(run.join(f).is_file(), "{f} missing");
    }
    let cert = run.join("certificate.json");
    let (ok, stdout, stderr) = marvel(&["check-certificate", cert.to_str().unwrap()]);
    assert!(ok && stdout.starts_with("confirmed"), "{stdout}{stderr}");
    // Resuming a finished run changes nothing and says it is verified.
    let (ok, stdout, _) = marvel(&["train", "--resume", run_s]);
    assert!(ok && stdout.contains("VERIFIED"), "{stdout}");
    // A second run into the same directory is refused.
    let (ok, _, stderr) = marvel(&["train", "satellite", "--out", run_s]);
    assert!(!ok && stderr.contains("already holds a run"), "{stderr}");
}

#[test]
fn resuming_a_missing_or_corrupt_run_directory_is_a_one_line_error() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("nothing");
    let (ok, _, stderr) = marvel(&["train", "--resume", missing.to_str().unwrap()]);
    assert!(!ok);
    assert!(
        stderr.contains("not a run directory (no config.json)"),
        "{stderr}"
    );
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    let run = tmp.path().join("r");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_marvel"))
        .args(["train", "satellite", "--iters", "2", "--quiet", "--out"])
        .arg(&run)
        .output()
        .unwrap();
    // Two iterations do not verify: the run ends with status 2 (ran, not verified).
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::write(run.join("config.json"), "not json").unwrap();
    let (ok, _, stderr) = marvel(&["train", "--resume", run.to_str().unwrap()]);
    assert!(
        !ok && stderr.contains("config.json: line 1, column 2: corrupt run file"),
        "{stderr}"
    );
}

#[test]
fn benchmarks_lists_every_table_1_system() {
    let (ok, stdout, _) = marvel(&["benchmarks"]);
    assert!(ok);
    for name in [
        "magnetic-sup",
        "lin-pendulum",
        "satellite",
        "helicopter",
        "magnetic-ptr",
        "inver-pendulum",
        "car-platoon-4",
        "acc",
        "single-pendulum",
        "cartpole",
    ] {
        assert!(stdout.contains(name), "{name} missing from {stdout}");
    }
}

/// Every loss of a randomly initialised CartPole is infinite (recorded as f64::MAX); plotting
/// that history once grew to 24 GB. Run under a 3 GB address-space cap, it finishes.
#[test]
fn train_with_every_loss_infinite_plots_within_a_memory_cap() {
    use std::os::unix::process::CommandExt;
    let tmp = tempfile::tempdir().unwrap();
    let bench = tmp.path().join("cartpole-random.toml");
    let text = marvel::benchmark::EMBEDDED
        .iter()
        .find(|(n, _)| *n == "cartpole")
        .unwrap()
        .1
        .replace("init = \"lqr\"", "init = \"random\"");
    assert!(text.contains("init = \"random\""));
    std::fs::write(&bench, text).unwrap();
    let run = tmp.path().join("run");
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_marvel"));
    cmd.args([
        "train",
        bench.to_str().unwrap(),
        "--iters",
        "3",
        "--quiet",
        "--out",
    ])
    .arg(&run);
    // SAFETY: setrlimit is async-signal-safe and touches only the child.
    unsafe {
        cmd.pre_exec(|| {
            let cap = libc::rlimit {
                rlim_cur: 3 << 30,
                rlim_max: 3 << 30,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &cap) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let out = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(2),
        "ran to its end, not verified: {stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("best abstract loss inf (no finite bound at any iteration)"),
        "{stdout}"
    );
    let png = std::fs::read(run.join("plots/loss.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
}

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// `state.json` without its timings: θ, the history (less `seconds`) and the learner.
fn state_without_timings(run: &std::path::Path) -> serde_json::Value {
    let mut state = json(&run.join("state.json"));
    state.as_object_mut().unwrap().remove("seconds");
    for row in state["history"].as_array_mut().unwrap() {
        row.as_object_mut().unwrap().remove("seconds");
    }
    state
}

fn train(args: &[&str], out: &std::path::Path) -> (bool, String, String) {
    let mut all = vec!["train"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--quiet", "--out", out.to_str().unwrap()]);
    common::marvel_ran(&all)
}

#[test]
fn a_start_from_a_verified_policy_or_its_onnx_twin_is_verified_at_iteration_0() {
    let tmp = tempfile::tempdir().unwrap();
    let first = tmp.path().join("first");
    let (ok, _, stderr) = train(&["satellite", "--iters", "400"], &first);
    assert!(ok, "{stderr}");
    assert_eq!(json(&first.join("summary.json"))["verified"], true);
    let verified = first.join("verified_policy.json");
    let onnx = tmp.path().join("net.onnx");
    let (ok, _, stderr) = marvel(&[
        "export",
        "onnx",
        verified.to_str().unwrap(),
        onnx.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    // Both learners measure a start that verifies on the verifier's own partition of S0, so
    // the verified start (JSON or ONNX) is verified at iteration 0 by either method.
    let starts = [("json", &verified), ("onnx", &onnx)];
    for ((name, file), method) in starts
        .iter()
        .flat_map(|s| ["marvel", "npg"].map(move |m| (*s, m)))
    {
        let name = format!("{name}-{method}");
        let run = tmp.path().join(&name);
        let (ok, stdout, stderr) = train(
            &[
                "satellite",
                "--method",
                method,
                "--iters",
                "400",
                "--policy",
                file.to_str().unwrap(),
            ],
            &run,
        );
        assert!(
            ok && stdout.contains("VERIFIED"),
            "{name}: {stdout}{stderr}"
        );
        let summary = json(&run.join("summary.json"));
        assert_eq!(summary["verified"], true, "{name}");
        assert_eq!(summary["iterations"], 0, "{name}");
        assert_eq!(summary["certificate_confirmed"], true, "{name}");
        // config.json records the file and its hash; the run keeps the policy it started from.
        let start = &json(&run.join("config.json"))["start_policy"];
        let canonical = std::fs::canonicalize(file).unwrap();
        assert_eq!(start["path"], canonical.to_str().unwrap(), "{name}");
        assert_eq!(start["sha256"].as_str().unwrap().len(), 64, "{name}");
        assert!(run.join("start_policy.json").is_file(), "{name}");
    }
}

#[test]
fn a_start_from_a_partially_trained_policy_continues_where_it_stopped() {
    let tmp = tempfile::tempdir().unwrap();
    // Four iterations in one run, and three followed by a new run from the third's policy: the
    // new run's first loss is the four-iteration run's fourth (no part was split by then).
    let whole = tmp.path().join("whole");
    let (ok, _, stderr) = train(&["satellite", "--iters", "4"], &whole);
    assert!(ok, "{stderr}");
    let part = tmp.path().join("part");
    let (ok, _, stderr) = train(&["satellite", "--iters", "3"], &part);
    assert!(ok, "{stderr}");
    let partial = part.join("policy.json");
    let next = tmp.path().join("next");
    let (ok, _, stderr) = train(
        &[
            "satellite",
            "--iters",
            "1",
            "--policy",
            partial.to_str().unwrap(),
        ],
        &next,
    );
    assert!(ok, "{stderr}");
    let whole_rows = &json(&whole.join("state.json"))["history"];
    let next_rows = &json(&next.join("state.json"))["history"];
    assert_eq!(whole_rows[3]["parts"], 1);
    assert_eq!(
        next_rows[0]["abstract_loss"], whole_rows[3]["abstract_loss"],
        "{next_rows} vs {whole_rows}"
    );
    // A fresh start is elsewhere: its first loss is the whole run's first.
    assert_ne!(
        whole_rows[0]["abstract_loss"],
        whole_rows[3]["abstract_loss"]
    );
}

#[test]
fn a_start_policy_of_another_shape_is_refused_naming_the_file_and_the_benchmark() {
    let tmp = tempfile::tempdir().unwrap();
    let wide = tmp.path().join("wide.json");
    std::fs::write(
        &wide,
        r#"{"kind": "linear", "obs_dim": 3, "act_dim": 1, "gain": [[0.0, 0.0, 0.0]], "bias": [0.0]}"#,
    )
    .unwrap();
    let run = tmp.path().join("run");
    let (ok, _, stderr) = marvel(&[
        "train",
        "satellite",
        "--policy",
        wide.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(
        stderr.contains(&format!(
            "{}: 3 inputs, benchmark `satellite` has 2 states",
            wide.display()
        )),
        "{stderr}"
    );
    assert!(!run.exists(), "nothing is created for a refused start");
    // Satellite trains a 2-4-4-1 MLP: an MLP of other widths is refused too.
    let mlp = tmp.path().join("mlp.json");
    std::fs::write(
        &mlp,
        r#"{"kind": "mlp", "obs_dim": 2, "act_dim": 1, "layers": [
            {"weight": [[0.1, 0.2], [0.3, 0.4]], "bias": [0, 0], "activation": "tanh"},
            {"weight": [[1.0, -1.0]], "bias": [0.0], "activation": "linear"}]}"#,
    )
    .unwrap();
    let (ok, _, stderr) = marvel(&[
        "train",
        "satellite",
        "--policy",
        mlp.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(
        stderr
            .contains("an MLP 2-2-1 (tanh, linear), benchmark `satellite` trains an MLP 2-4-4-1 (tanh, tanh, linear)"),
        "{stderr}"
    );
    // --policy and --init both say where the policy starts.
    let (ok, _, stderr) = marvel(&[
        "train",
        "satellite",
        "--policy",
        wide.to_str().unwrap(),
        "--init",
        "zero",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(!ok && stderr.contains("cannot be used with"), "{stderr}");
}

#[test]
fn a_resumed_run_started_from_a_policy_file_equals_an_uninterrupted_one() {
    let tmp = tempfile::tempdir().unwrap();
    let seed_run = tmp.path().join("seed");
    let (ok, _, stderr) = train(&["satellite", "--iters", "2"], &seed_run);
    assert!(ok, "{stderr}");
    let start = tmp.path().join("start.json");
    std::fs::copy(seed_run.join("policy.json"), &start).unwrap();
    let s = start.to_str().unwrap();
    let whole = tmp.path().join("whole");
    let (ok, _, stderr) = train(
        &["satellite", "--iters", "6", "--seed", "4", "--policy", s],
        &whole,
    );
    assert!(ok, "{stderr}");
    let split = tmp.path().join("split");
    let (ok, _, stderr) = train(
        &["satellite", "--iters", "3", "--seed", "4", "--policy", s],
        &split,
    );
    assert!(ok, "{stderr}");
    // A start file changed since the run began is detected on resume.
    let original = std::fs::read(&start).unwrap();
    std::fs::write(
        &start,
        r#"{"kind": "linear", "obs_dim": 2, "act_dim": 1, "gain": [[0.0, 0.0]], "bias": [0.0]}"#,
    )
    .unwrap();
    let split_s = split.to_str().unwrap();
    let (ok, _, stderr) = marvel(&["train", "--resume", split_s, "--iters", "6", "--quiet"]);
    assert!(!ok, "{stderr}");
    assert!(
        stderr.contains("the policy file this run started from has changed"),
        "{stderr}"
    );
    std::fs::write(&start, original).unwrap();
    let (ok, _, stderr) =
        common::marvel_ran(&["train", "--resume", split_s, "--iters", "6", "--quiet"]);
    assert!(ok, "{stderr}");
    assert_eq!(state_without_timings(&whole), state_without_timings(&split));
    assert_eq!(
        std::fs::read(whole.join("policy.json")).unwrap(),
        std::fs::read(split.join("policy.json")).unwrap()
    );
}
