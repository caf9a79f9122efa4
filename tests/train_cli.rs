//! End-to-end: `marvel train` writes a verified policy whose certificate `marvel
//! check-certificate` confirms; `--resume` of a missing or corrupt directory is a one-line error.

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
