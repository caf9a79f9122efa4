//! `marvel export onnx` and ONNX policies through the CLI: the exported model passes ONNX's own
//! checker and a numpy evaluation of it gives marvel's actions; a policy and its ONNX twin get
//! the same verdict; the importer's refusals reach the user with the node named.
//!
//! The Python checks need `/usr/bin/python3` with Debian's python3-onnx and python3-numpy
//! (`.ci/install-deps`); without them the tests fail, saying what to install.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{marvel, marvel_ran};
use marvel::policy::Policy;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/onnx")
        .join(name)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Loads `model` with the onnx package, runs `onnx.checker.check_model` (with shape inference)
/// and evaluates the graph in float64 numpy at `obs`; returns the actions.
fn python_check_and_evaluate(model: &Path, obs: &[Vec<f64>]) -> Vec<Vec<f64>> {
    const SCRIPT: &str = r#"
import json, sys
import numpy as np
import onnx
from onnx import numpy_helper, helper
m = onnx.load(sys.argv[1])
onnx.checker.check_model(m, full_check=True)
assert m.ir_version == 7 and m.opset_import[0].version == 13, (m.ir_version, m.opset_import)
g = m.graph
env = {t.name: numpy_helper.to_array(t).astype(np.float64) for t in g.initializer}
env[g.input[0].name] = np.array(json.loads(sys.argv[2]), dtype=np.float64)
for n in g.node:
    x = [env[i] for i in n.input]
    a = {t.name: helper.get_attribute_value(t) for t in n.attribute}
    if n.op_type == "Gemm":
        w = x[1].T if a.get("transB", 0) else x[1]
        y = x[0] @ w + x[2]
    elif n.op_type == "Tanh": y = np.tanh(x[0])
    elif n.op_type == "Relu": y = np.maximum(x[0], 0.0)
    elif n.op_type == "Max": y = np.maximum(x[0], x[1])
    elif n.op_type == "Min": y = np.minimum(x[0], x[1])
    else: raise SystemExit("unexpected op " + n.op_type)
    env[n.output[0]] = y
print(json.dumps(env[g.output[0].name].tolist()))
"#;
    let out = Command::new("/usr/bin/python3")
        .args(["-c", SCRIPT, s(model), &serde_json::to_string(obs).unwrap()])
        .output()
        .expect("/usr/bin/python3 runs (install python3: .ci/install-deps)");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !err.contains("ModuleNotFoundError"),
        "the ONNX checks need python3-onnx and python3-numpy for /usr/bin/python3 \
         (.ci/install-deps): {err}"
    );
    assert!(out.status.success(), "the onnx checks failed: {err}");
    serde_json::from_slice(&out.stdout).unwrap()
}

fn observations(dim: usize) -> Vec<Vec<f64>> {
    (0..7)
        .map(|k| {
            (0..dim)
                .map(|j| ((k * 7 + j * 3) as f64 * 0.61).sin() * 1.5)
                .collect()
        })
        .collect()
}

fn actions(policy: &Policy, obs: &[Vec<f64>]) -> Vec<Vec<f64>> {
    obs.iter()
        .map(|o| {
            let mut a = vec![0.0; policy.act_dim];
            policy.mean_action(o, &mut a);
            a
        })
        .collect()
}

/// A policy with every feature the exporter writes: tanh and relu layers and an action clip.
const CLIPPED_MLP: &str = r#"{ "kind": "mlp", "obs_dim": 3, "act_dim": 2,
  "layers": [
    {"weight": [[0.5, -1.0, 0.25], [1.5, 0.1, -0.3], [0.2, 0.2, 0.9], [-0.7, 0.4, 0.0]],
     "bias": [0.1, 0.0, -0.2, 0.3], "activation": "tanh"},
    {"weight": [[1.0, -1.0, 0.5, 0.3], [0.2, 0.6, -0.9, 1.1], [0.3, 0.3, 0.3, -0.3]],
     "bias": [0.05, -0.05, 0.0], "activation": "relu"},
    {"weight": [[2.0, -1.0, 0.7], [0.4, 1.2, -2.2]], "bias": [0.0, 0.1], "activation": "linear"}],
  "action_low": [-0.5, -1.0], "action_high": [0.5, 0.25] }"#;

#[test]
fn exported_models_pass_the_onnx_checker_and_numpy_gives_marvels_actions() {
    let tmp = tempfile::tempdir().unwrap();
    let json = tmp.path().join("clipped.json");
    std::fs::write(&json, CLIPPED_MLP).unwrap();
    let policies = [json, fixture("lin_pendulum_policy.json")];
    for policy_file in &policies {
        let policy = Policy::load(policy_file).unwrap();
        let obs = observations(policy.obs_dim);
        for (flag, name) in [(None, "f64.onnx"), (Some("--float32"), "f32.onnx")] {
            let out = tmp.path().join(name);
            let mut args = vec!["export", "onnx", s(policy_file), s(&out)];
            args.extend(flag);
            let (ok, stdout, stderr) = marvel(&args);
            assert!(ok, "{stdout}{stderr}");
            assert!(
                stdout.contains("ONNX model (IR version 7, opset 13)"),
                "{stdout}"
            );
            let numpy = python_check_and_evaluate(&out, &obs);
            // marvel reads back what numpy evaluated (for float32: the rounded weights).
            let read_back = Policy::load(&out).unwrap();
            if flag.is_none() {
                assert_eq!(read_back, policy, "float64 export is exact");
            }
            for (m, n) in actions(&read_back, &obs).iter().zip(&numpy) {
                for (a, b) in m.iter().zip(n) {
                    assert!(
                        (a - b).abs() <= 1e-12,
                        "{}: marvel {m:?}, numpy {n:?}",
                        name
                    );
                }
            }
        }
    }
}

/// The verdict JSON without the `policy` field (the file name).
fn verdict(bench: &str, policy: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["verify", bench, "--policy", s(policy), "--json"];
    args.extend(extra);
    let (ran, out, err) = marvel_ran(&args);
    assert!(ran, "{out}{err}");
    let mut v: serde_json::Value = serde_json::from_str(&out).unwrap();
    v.as_object_mut().unwrap().remove("policy");
    v
}

#[test]
fn a_policy_and_its_onnx_twin_get_the_same_verdict_on_a_table1_benchmark() {
    let tmp = tempfile::tempdir().unwrap();
    let json = fixture("lin_pendulum_policy.json");
    let twin = tmp.path().join("twin.onnx");
    assert!(marvel(&["export", "onnx", s(&json), s(&twin)]).0);
    let a = verdict("lin-pendulum", &json, &[]);
    let b = verdict("lin-pendulum", &twin, &[]);
    assert_eq!(a["verified"], true, "{a}");
    assert_eq!(a, b);
    // And with the zonotope domain, whose verdict differs in its loss.
    assert_eq!(
        verdict("lin-pendulum", &json, &["--domain", "deepz"]),
        verdict("lin-pendulum", &twin, &["--domain", "deepz"])
    );
    // A certificate written for the JSON policy is confirmed against the ONNX twin.
    let cert = tmp.path().join("cert.json");
    assert!(
        marvel_ran(&[
            "verify",
            "lin-pendulum",
            "--policy",
            s(&json),
            "--out",
            s(&cert)
        ])
        .0
    );
    let (ok, out, err) = marvel(&["check-certificate", s(&cert), "--policy", s(&twin)]);
    assert!(ok, "{out}{err}");
    assert!(out.starts_with("confirmed"), "{out}");
}

#[test]
fn rollout_reads_an_onnx_policy_and_checks_its_dimensions_against_the_task() {
    let tmp = tempfile::tempdir().unwrap();
    let json = tmp.path().join("reacher.json");
    std::fs::write(&json, Policy::zero(11, 2).to_json_string()).unwrap();
    let onnx = tmp.path().join("reacher.onnx");
    assert!(marvel(&["export", "onnx", s(&json), s(&onnx)]).0);
    let h5 = tmp.path().join("r.h5");
    let (ok, out, err) = marvel(&[
        "rollout",
        "reacher",
        "--policy",
        s(&onnx),
        "--n",
        "2",
        "--horizon",
        "5",
        "--threads",
        "1",
        "--out",
        s(&h5),
    ]);
    assert!(ok, "{out}{err}");
    // The SB3-shaped actor (4 observations, 2 actions) does not fit reacher (11, 2).
    let (ok, _, err) = marvel(&[
        "rollout",
        "reacher",
        "--policy",
        s(&fixture("sb3_actor.onnx")),
        "--n",
        "1",
        "--out",
        s(&h5),
    ]);
    assert!(!ok);
    assert!(
        err.contains("sb3_actor.onnx does not fit task reacher"),
        "{err}"
    );
}

#[test]
fn unsupported_graphs_are_refused_with_the_file_node_and_op_named() {
    let (ok, _, err) = marvel(&[
        "verify",
        "lin-pendulum",
        "--policy",
        s(&fixture("unsupported_op.onnx")),
    ]);
    assert!(!ok);
    assert!(
        err.contains("unsupported_op.onnx: node 1 `softplus` (Softplus): operator `Softplus` is not supported"),
        "{err}"
    );
    let (ok, _, err) = marvel(&[
        "verify",
        "lin-pendulum",
        "--policy",
        s(&fixture("two_heads.onnx")),
    ]);
    assert!(!ok);
    assert!(err.contains("the graph is not a chain"), "{err}");
}

#[test]
fn export_of_a_uniform_policy_fails_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let json = tmp.path().join("u.json");
    std::fs::write(
        &json,
        r#"{"kind": "uniform", "obs_dim": 2, "act_dim": 1, "action_low": [-1], "action_high": [1]}"#,
    )
    .unwrap();
    let out = tmp.path().join("u.onnx");
    let (ok, _, err) = marvel(&["export", "onnx", s(&json), s(&out)]);
    assert!(!ok);
    assert!(
        err.contains("a uniform random policy has no network to export"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_dir(tmp.path()).unwrap().count(),
        1,
        "only u.json"
    );
}
