//! End-to-end tests of `marvel verify`, `marvel check-certificate` and their error messages.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn marvel(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_marvel"))
        .args(args)
        .output()
        .expect("run marvel")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn write(dir: &Path, name: &str, content: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, content).unwrap();
    p
}

const LQR: &str = r#"{ "kind": "linear", "obs_dim": 4, "act_dim": 1,
  "gain": [[9.403, 9.534, -57.299, -14.788]], "bias": [0.0] }"#;
const ZERO_GAIN: &str = r#"{ "kind": "linear", "obs_dim": 4, "act_dim": 1,
  "gain": [[0, 0, 0, 0]], "bias": [0.0] }"#;

#[test]
fn verify_writes_a_certificate_that_check_certificate_confirms() {
    let dir = tempfile::tempdir().unwrap();
    let policy = write(dir.path(), "lqr.json", LQR);
    let cert = dir.path().join("cert.json");
    let o = marvel(&[
        "verify",
        "cartpole-linear",
        "--policy",
        policy.to_str().unwrap(),
        "--out",
        cert.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert!(
        out.contains("verified: every rollout from S0 stays safe and returns into S0 within K = "),
        "{out}"
    );
    assert!(out.contains("mean loss 0"), "{out}");
    let o = marvel(&["check-certificate", cert.to_str().unwrap()]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert!(out.starts_with("confirmed"), "{out}");

    // Tampering with a recorded box is refuted with a non-zero exit status.
    let json = std::fs::read_to_string(&cert).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let x = v["parts"][0]["boxes"][5]["upper"][0].as_f64().unwrap();
    v["parts"][0]["boxes"][5]["upper"][0] = serde_json::json!(x * 0.5);
    let bad = write(dir.path(), "bad.json", &v.to_string());
    let o = marvel(&["check-certificate", bad.to_str().unwrap()]);
    let (out, err) = text(&o);
    assert!(!o.status.success());
    assert!(
        out.contains("refuted: part 0: the recomputed box of step 5"),
        "{out}"
    );
    assert!(err.contains("refuted"), "{err}");
}

#[test]
fn an_unsafe_policy_is_not_verified_and_exits_non_zero() {
    let dir = tempfile::tempdir().unwrap();
    let policy = write(dir.path(), "zero.json", ZERO_GAIN);
    let o = marvel(&[
        "verify",
        "cartpole-linear",
        "--policy",
        policy.to_str().unwrap(),
        "--max-parts",
        "4",
    ]);
    let (out, err) = text(&o);
    assert!(!o.status.success());
    assert!(
        out.contains("not verified: mean abstract safety loss"),
        "{out}"
    );
    assert!(!out.contains("\nverified"), "{out}");
    assert_eq!(o.status.code(), Some(2), "ran, not verified");
    assert!(err.starts_with("marvel: not verified"), "{err}");
}

#[test]
fn bad_inputs_get_one_line_errors_with_positions() {
    let dir = tempfile::tempdir().unwrap();
    let policy = write(dir.path(), "lqr.json", LQR);
    let p = policy.to_str().unwrap();
    let base = r#"name = "t"
variables = ["x", "v"]
actions = ["u"]
horizon = 20
s0 = "-0.1 <= x <= 0.1 && -0.1 <= v <= 0.1"
safe = "-1 <= x <= 1"
[dynamics]
equations = "x' = x + 0.1*v; v' = v + 0.1*u"
"#;
    let policy2 = write(
        dir.path(),
        "p2.json",
        r#"{ "kind": "linear", "obs_dim": 2, "act_dim": 1, "gain": [[-1, -1]], "bias": [0] }"#,
    );
    let p2 = policy2.to_str().unwrap();
    let cases = [
        (base.replace("-1 <= x", "-1 <= w"), "field `safe`: column 7: unknown variable `w`"),
        (base.replace("0.1*u\"", "0.1*u +\""), "field `dynamics.equations`: line 1, column 33: expected a number, a name or `(`, found end of input"),
        (base.replace("v + 0.1*u", "v + 0.1/(x - x)"), "division"),
        (base.replace("horizon = 20", "horizon = -3"), "line 4"),
    ];
    for (content, expected) in cases {
        let f = write(dir.path(), "b.toml", &content);
        let o = marvel(&["verify", f.to_str().unwrap(), "--policy", p2]);
        let (out, err) = text(&o);
        assert!(!o.status.success(), "{content}");
        assert!(!out.contains("\nverified"), "{out}");
        assert!(
            err.contains(expected) || out.contains(expected),
            "expected `{expected}` in {out}{err}"
        );
        assert!(!err.contains("panicked"), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
    }
    // A policy of the wrong shape and an unknown benchmark name.
    let o = marvel(&["verify", "pendulum", "--policy", p]);
    let (_, err) = text(&o);
    assert!(err.contains("does not fit benchmark pendulum"), "{err}");
    let o = marvel(&["verify", "no-such-bench", "--policy", p]);
    let (_, err) = text(&o);
    assert!(
        err.contains("nor an embedded benchmark (embedded: cartpole-linear, cartpole,"),
        "{err}"
    );
}

/// A contracting system that anyone could verify, written under the name of a built-in benchmark.
const FAKE_CARTPOLE: &str = r#"name = "cartpole-linear"
variables = ["x", "x_dot", "theta", "theta_dot"]
actions = ["u"]
action_low = [-15.0]
action_high = [15.0]
horizon = 20
s0 = "-0.05 <= x <= 0.05 && -0.1 <= x_dot <= 0.1 && -0.05 <= theta <= 0.05 && -0.05 <= theta_dot <= 0.05"
safe = "-0.3 <= x <= 0.3 && -0.5 <= x_dot <= 0.5 && -0.3 <= theta <= 0.3 && -0.5 <= theta_dot <= 0.5"
reach = "S0"

[dynamics]
A = [[0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 0.5, 0], [0, 0, 0, 0.5]]
B = [[0], [0], [0], [0]]
"#;

#[test]
fn a_certificate_of_an_easy_system_under_a_built_in_name_is_refuted_unless_its_file_is_given() {
    let dir = tempfile::tempdir().unwrap();
    let policy = write(dir.path(), "zero.json", ZERO_GAIN);
    let fake = write(dir.path(), "fake.toml", FAKE_CARTPOLE);
    let cert = dir.path().join("cert.json");
    let o = marvel(&[
        "verify",
        fake.to_str().unwrap(),
        "--policy",
        policy.to_str().unwrap(),
        "--out",
        cert.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{:?}", text(&o));
    // On its own, the certificate is refuted: it is not about marvel's cartpole-linear.
    let o = marvel(&["check-certificate", cert.to_str().unwrap()]);
    let (out, _) = text(&o);
    assert!(!o.status.success(), "{out}");
    assert!(
        out.contains("names the built-in benchmark `cartpole-linear` but embeds a different text"),
        "{out}"
    );
    // Checked against the file it was verified on, it is confirmed, with both full hashes.
    let o = marvel(&[
        "check-certificate",
        cert.to_str().unwrap(),
        "--bench",
        fake.to_str().unwrap(),
        "--policy",
        policy.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    let hash_line = out
        .lines()
        .find(|l| l.starts_with("benchmark sha256 "))
        .unwrap();
    assert_eq!(hash_line.len(), "benchmark sha256 ".len() + 64, "{out}");
    // Against the built-in benchmark, or another policy, it is refuted.
    let c = cert.to_str().unwrap();
    let lqr = write(dir.path(), "lqr.json", LQR);
    for args in [
        vec!["check-certificate", c, "--bench", "cartpole-linear"],
        vec![
            "check-certificate",
            c,
            "--bench",
            fake.to_str().unwrap(),
            "--policy",
            lqr.to_str().unwrap(),
        ],
    ] {
        let o = marvel(&args);
        let (out, _) = text(&o);
        assert!(!o.status.success(), "{args:?}: {out}");
        assert!(
            out.contains("refuted: the certificate's"),
            "{args:?}: {out}"
        );
    }
    // A certificate claiming a learned model's coverage is not re-checkable as a proof.
    let json = std::fs::read_to_string(&cert).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    v["coverage"] = serde_json::json!(3.0);
    let cov = write(dir.path(), "cov.json", &v.to_string());
    let o = marvel(&[
        "check-certificate",
        cov.to_str().unwrap(),
        "--bench",
        fake.to_str().unwrap(),
    ]);
    let (out, _) = text(&o);
    assert!(!o.status.success(), "{out}");
    assert!(
        out.contains("refuted: the certificate is about a learned model at coverage 3"),
        "{out}"
    );
}

#[test]
fn a_failed_verification_does_not_replace_a_good_certificate() {
    let dir = tempfile::tempdir().unwrap();
    let lqr = write(dir.path(), "lqr.json", LQR);
    let zero = write(dir.path(), "zero.json", ZERO_GAIN);
    let cert = dir.path().join("cert.json");
    let run = |policy: &Path| {
        marvel(&[
            "verify",
            "cartpole-linear",
            "--policy",
            policy.to_str().unwrap(),
            "--max-parts",
            "4",
            "--out",
            cert.to_str().unwrap(),
        ])
    };
    assert!(run(&lqr).status.success());
    let good = std::fs::read_to_string(&cert).unwrap();
    let o = run(&zero);
    let (out, _) = text(&o);
    assert!(!o.status.success());
    assert!(out.contains("no certificate written to"), "{out}");
    assert_eq!(std::fs::read_to_string(&cert).unwrap(), good);
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}
