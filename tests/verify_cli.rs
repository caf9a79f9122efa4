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
        out.contains(
            "VERIFIED for all time: every rollout from S0 stays safe and returns into S0 within K = "
        ),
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
        out.contains("refuted: field `parts[0].boxes[5]`: the recorded box of step 5 is not the recomputed one"),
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
    assert!(!out.contains("VERIFIED"), "{out}");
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
        assert!(!out.contains("VERIFIED"), "{out}");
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

/// A linear policy that `marvel train cartpole` verified (inductively, K = 191).
const CARTPOLE_VERIFIED: &str = r#"{ "kind": "linear", "obs_dim": 4, "act_dim": 1,
  "gain": [[1.3106033402103572, 2.087245136677635, 30.20033151277139, 7.582295307328145]],
  "bias": [0.0020587074410266318] }"#;
const PENDULUM: &str = r#"{ "kind": "linear", "obs_dim": 2, "act_dim": 1,
  "gain": [[-2.0, -1.0]], "bias": [0.0] }"#;
const PENDULUM_GAUSSIAN: &str = r#"{ "kind": "linear", "obs_dim": 2, "act_dim": 1,
  "gain": [[-2.0, -1.0]], "bias": [0.0], "log_std": [-1.0] }"#;

/// `marvel verify BENCH --policy P --out CERT`; then `check-certificate CERT`: both outputs.
fn verify_and_check(
    dir: &Path,
    bench: &str,
    policy: &str,
    name: &str,
) -> (String, String, PathBuf) {
    let p = write(dir, &format!("{name}.json"), policy);
    let cert = dir.join(format!("{name}-cert.json"));
    let o = marvel(&[
        "verify",
        bench,
        "--policy",
        p.to_str().unwrap(),
        "--out",
        cert.to_str().unwrap(),
    ]);
    let (verify_out, err) = text(&o);
    assert!(o.status.success(), "{verify_out}{err}");
    let o = marvel(&["check-certificate", cert.to_str().unwrap()]);
    let (check_out, err) = text(&o);
    assert!(o.status.success(), "{check_out}{err}");
    (verify_out, check_out, cert)
}

fn verified_line(out: &str) -> &str {
    out.lines()
        .find(|l| l.starts_with("VERIFIED "))
        .unwrap_or_else(|| panic!("no VERIFIED line in {out}"))
}

#[test]
fn the_verified_line_states_for_all_time_on_cartpole_and_t_steps_on_pendulum() {
    let dir = tempfile::tempdir().unwrap();
    let (v, c, cert) = verify_and_check(dir.path(), "cartpole", CARTPOLE_VERIFIED, "cp");
    let expected = "VERIFIED for all time: every rollout from S0 stays safe and returns into S0 \
                    within K = 191 steps (an inductive invariant)";
    assert_eq!(verified_line(&v), expected, "{v}");
    assert_eq!(verified_line(&c), expected, "{c}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cert).unwrap()).unwrap();
    assert_eq!(
        json["scope"],
        serde_json::json!({"time": {"kind": "inductive", "k": 191}, "model": {"kind": "known"},
                           "actions": "deterministic"})
    );
    let (v, c, cert) = verify_and_check(dir.path(), "pendulum", PENDULUM, "pend");
    let expected = "VERIFIED for T = 100 steps only: every rollout from S0 is safe at steps \
                    1..100; nothing is claimed after step 100";
    assert_eq!(verified_line(&v), expected, "{v}");
    assert_eq!(verified_line(&c), expected, "{c}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cert).unwrap()).unwrap();
    assert_eq!(
        json["scope"]["time"],
        serde_json::json!({"kind": "steps", "steps": 100})
    );
}

#[test]
fn a_gaussian_policy_is_verified_for_its_mean_action_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let (v, c, cert) = verify_and_check(dir.path(), "pendulum", PENDULUM_GAUSSIAN, "g");
    for out in [&v, &c] {
        assert!(
            verified_line(out).ends_with(
                "; for the policy's mean action only (the Gaussian noise of its log_std is not covered)"
            ),
            "{out}"
        );
    }
    let json = std::fs::read_to_string(&cert).unwrap();
    let mut value: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(value["scope"]["actions"], "mean");
    // A certificate that hides it is refuted.
    value["scope"]["actions"] = serde_json::json!("deterministic");
    let bad = write(dir.path(), "hidden.json", &value.to_string());
    let o = marvel(&["check-certificate", bad.to_str().unwrap()]);
    let (out, _) = text(&o);
    assert!(!o.status.success(), "{out}");
    assert!(out.contains("refuted: field `scope`"), "{out}");
}

/// A change to a certificate's JSON.
type Tamper = Box<dyn Fn(&mut serde_json::Value)>;

#[test]
fn every_stated_field_of_a_certificate_is_compared_with_the_recomputation() {
    let dir = tempfile::tempdir().unwrap();
    let (_, _, cert) = verify_and_check(dir.path(), "cartpole-linear", LQR, "lqr");
    let good: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cert).unwrap()).unwrap();
    let k = good["max_k"].as_u64().unwrap();
    let x = good["parts"][0]["boxes"][5]["lower"][1].as_f64().unwrap();
    let tampered: Vec<(&str, Tamper)> = vec![
        ("inductive", Box::new(|v| v["inductive"] = false.into())),
        ("s0_safe", Box::new(|v| v["s0_safe"] = false.into())),
        ("loss", Box::new(|v| v["loss"] = 0.25.into())),
        ("loss", Box::new(|v| v["loss"] = serde_json::Value::Null)),
        ("max_k", Box::new(move |v| v["max_k"] = (k + 1).into())),
        ("max_k", Box::new(|v| v["max_k"] = serde_json::Value::Null)),
        (
            "scope",
            Box::new(move |v| v["scope"]["time"]["k"] = (k - 1).into()),
        ),
        (
            "scope",
            Box::new(|v| v["scope"]["time"] = serde_json::json!({"kind": "steps", "steps": 200})),
        ),
        ("scope", Box::new(|v| v["scope"]["actions"] = "mean".into())),
        (
            "parts[0].loss",
            Box::new(|v| v["parts"][0]["loss"] = 1e-300.into()),
        ),
        (
            "parts[0].k",
            Box::new(move |v| v["parts"][0]["k"] = (k + 3).into()),
        ),
        (
            "parts[0].reached",
            Box::new(|v| v["parts"][0]["reached"] = false.into()),
        ),
        (
            "parts[0].failure",
            Box::new(|v| v["parts"][0]["failure"] = "none".into()),
        ),
        (
            "parts[0].boxes[5]",
            // One bit lower: a box that still contains the recomputed one is not what it gives.
            Box::new(move |v| {
                v["parts"][0]["boxes"][5]["lower"][1] =
                    f64::from_bits(x.to_bits() + if x < 0.0 { 1 } else { u64::MAX }).into()
            }),
        ),
        (
            "parts[0].boxes",
            Box::new(|v| {
                v["parts"][0]["boxes"].as_array_mut().unwrap().pop();
            }),
        ),
        ("max_parts", Box::new(|v| v["max_parts"] = 0.into())),
    ];
    for (field, tamper) in &tampered {
        let mut v = good.clone();
        tamper(&mut v);
        let bad = write(dir.path(), "tampered.json", &v.to_string());
        let o = marvel(&["check-certificate", bad.to_str().unwrap()]);
        let (out, err) = text(&o);
        assert!(!o.status.success(), "{field}: {out}");
        assert!(
            out.contains(&format!("refuted: field `{field}`")),
            "{field}: {out}"
        );
        assert!(!out.contains("VERIFIED"), "{field}: {out}");
        assert!(err.contains("refuted"), "{field}: {err}");
    }
    // `verified: false` is not a claim to confirm.
    let mut v = good.clone();
    v["verified"] = false.into();
    let bad = write(dir.path(), "tampered.json", &v.to_string());
    let o = marvel(&["check-certificate", bad.to_str().unwrap()]);
    let (out, _) = text(&o);
    assert!(
        !o.status.success()
            && out.contains("refuted: the certificate does not claim the policy verified"),
        "{out}"
    );
    // A certificate of the previous format, which stated no scope, is refused with a hint.
    let mut v = good.clone();
    v["format"] = "marvel-certificate/1".into();
    v.as_object_mut().unwrap().remove("scope");
    let old = write(dir.path(), "old.json", &v.to_string());
    let o = marvel(&["check-certificate", old.to_str().unwrap()]);
    let (_, err) = text(&o);
    assert!(
        !o.status.success() && err.contains("states no scope"),
        "{err}"
    );
}

#[test]
fn a_look_alike_of_a_built_in_benchmark_is_not_reported_as_the_built_in() {
    let dir = tempfile::tempdir().unwrap();
    let policy = write(dir.path(), "zero.json", ZERO_GAIN);
    let fake = write(dir.path(), "cartpole-linear", FAKE_CARTPOLE);
    let cert = dir.path().join("cert.json");
    // A file at the path `cartpole-linear` is read as the file (it exists), and the report
    // says it is not the built-in though its name is.
    let o = Command::new(env!("CARGO_BIN_EXE_marvel"))
        .current_dir(dir.path())
        .args([
            "verify",
            "cartpole-linear",
            "--policy",
            "zero.json",
            "--out",
            "cert.json",
        ])
        .output()
        .unwrap();
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert!(
        out.starts_with("benchmark `cartpole-linear` (sha256 ")
            && out.contains("NOT the built-in `cartpole-linear`: its text differs"),
        "{out}"
    );
    assert!(!out.contains("built-in `cartpole-linear`,"), "{out}");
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
    assert!(
        out.starts_with("confirmed: benchmark `cartpole-linear` (sha256 ")
            && out.contains("NOT the built-in"),
        "{out}"
    );
    // A byte-for-byte copy of the built-in under another file name is the built-in.
    let copy = write(
        dir.path(),
        "my-copy.toml",
        include_str!("../benchmarks/cartpole-linear.toml"),
    );
    let lqr = write(dir.path(), "lqr.json", LQR);
    let o = marvel(&[
        "verify",
        copy.to_str().unwrap(),
        "--policy",
        lqr.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert!(
        out.starts_with("benchmark built-in `cartpole-linear`,"),
        "{out}"
    );
}

/// The one JSON object `marvel ARGS --json` prints on stdout, and its exit code.
fn json_of(args: &[&str]) -> (serde_json::Value, Option<i32>) {
    let mut args = args.to_vec();
    args.push("--json");
    let o = marvel(&args);
    let (out, err) = text(&o);
    assert_eq!(
        out.lines().count(),
        1,
        "one line of JSON expected: {out}{err}"
    );
    let v = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}"));
    (v, o.status.code())
}

#[test]
fn verify_and_check_certificate_json_state_the_verdict_its_scope_and_the_hashes() {
    let dir = tempfile::tempdir().unwrap();
    let policy = write(dir.path(), "lqr.json", LQR);
    let cert = dir.path().join("cert.json");
    let (v, code) = json_of(&[
        "verify",
        "cartpole-linear",
        "--policy",
        policy.to_str().unwrap(),
        "--out",
        cert.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(0), "{v}");
    assert_eq!(v["verified"], true);
    assert_eq!(v["benchmark"], "built-in `cartpole-linear`");
    assert_eq!(v["policy"], policy.to_str().unwrap());
    assert_eq!(v["parameters"], 5);
    assert_eq!(v["domain"], "deeppoly");
    assert_eq!(v["horizon"], 200);
    assert_eq!(
        (v["parts"].as_u64(), v["verified_parts"].as_u64()),
        (Some(1), Some(1))
    );
    assert_eq!(v["loss"], 0.0);
    assert_eq!(v["scope"]["time"]["kind"], "inductive");
    assert!(
        v["scope"]["time"]["k"].as_u64().is_some_and(|k| k > 0),
        "{v}"
    );
    assert_eq!(v["scope"]["model"]["kind"], "known");
    assert_eq!(v["scope"]["actions"], "deterministic");
    assert!(
        v["verdict"]
            .as_str()
            .unwrap()
            .starts_with("VERIFIED for all time"),
        "{v}"
    );
    assert!(v["reason"].is_null());
    assert_eq!(v["certificate"], cert.to_str().unwrap());

    let (c, code) = json_of(&["check-certificate", cert.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{c}");
    assert_eq!(c["confirmed"], true);
    assert_eq!(c["certificate"], cert.to_str().unwrap());
    assert_eq!(c["benchmark"], "built-in `cartpole-linear`");
    assert_eq!(c["parts"], 1);
    assert_eq!(c["scope"], v["scope"]);
    assert_eq!(c["verdict"], v["verdict"]);
    assert_eq!(c["problems"], serde_json::json!([]));
    let stated: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cert).unwrap()).unwrap();
    assert_eq!(c["benchmark_sha256"], stated["benchmark"]["sha256"]);
    assert_eq!(c["policy_sha256"], stated["policy_sha256"]);
    assert_eq!(c["written_by"], c["checked_by"]);

    // Not verified: exit 2, the reason, no certificate; a tampered certificate: refuted, exit 2,
    // with its problems.
    let zero = write(dir.path(), "zero.json", ZERO_GAIN);
    let (v, code) = json_of(&[
        "verify",
        "cartpole-linear",
        "--policy",
        zero.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(2), "{v}");
    assert_eq!(v["verified"], false);
    assert!(v["scope"].is_null() && v["certificate"].is_null(), "{v}");
    let reason = v["reason"].as_str().unwrap();
    assert_eq!(v["verdict"], format!("not verified: {reason}"));
    let mut tampered = stated.clone();
    let x = stated["parts"][0]["boxes"][5]["upper"][0].as_f64().unwrap();
    tampered["parts"][0]["boxes"][5]["upper"][0] = (x * 0.5).into();
    let bad = write(dir.path(), "bad.json", &tampered.to_string());
    let (c, code) = json_of(&["check-certificate", bad.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{c}");
    assert_eq!(c["confirmed"], false);
    assert!(
        c["scope"].is_null() && c["parts"].is_null() && c["verdict"].is_null(),
        "{c}"
    );
    assert!(
        c["problems"][0]
            .as_str()
            .is_some_and(|p| p.starts_with("field `parts[0].boxes[5]`")),
        "{c}"
    );
}
