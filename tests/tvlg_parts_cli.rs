//! End-to-end: input-space partitioning of the Marvel loop on unknown dynamics (`[tvlg]
//! max_parts`, `learn::unknown_parts`) through `marvel train`: a partitioned run reaches zero
//! loss with every part verified by its own policy under its own model, its parts cover S0
//! exactly, fresh rollouts of each part stay in that part's boxes, it resumes exactly, and the
//! setting is off by default.

mod common;
use common::{marvel, marvel_ran};

use marvel::absint::IntervalBox;
use marvel::dynamics::tvlg::Tvlg;
use marvel::learn::unknown::UnknownBenchmark;
use marvel::policy::Policy;
use marvel::verify::tvlg::{rollout_loss_gradient, LinearGaussianPolicy};
use std::path::Path;

/// An unstable linear system the learner only samples (eigenvalues 1.1).
const UNSTABLE: &str = r#"
name = "unstable-parts"
variables = ["x", "v"]
actions = ["u"]
action_low = [-5.0]
action_high = [5.0]
horizon = 20
s0 = "-0.1 <= x <= 0.1 && -0.1 <= v <= 0.1"
safe = "-0.6 <= x <= 0.6 && -0.6 <= v <= 0.6"
[dynamics]
A = [[1.1, 0.1], [0.0, 1.1]]
B = [[0.0], [0.1]]
[training]
policy = "linear"
alive = 1.0
[tvlg]
rollouts = 10
initial_std = [0.3]
kl_step = 0.05
npg_step = 0.05
"#;

/// The benchmark file with `extra` appended to its `[tvlg]` table, written into `dir`.
fn bench_file(dir: &Path, extra: &str) -> String {
    let path = dir.join("unstable-parts.toml");
    std::fs::write(&path, format!("{UNSTABLE}{extra}")).unwrap();
    path.to_str().unwrap().to_string()
}

/// `marvel train`, verified or not.
fn train(bench: &str, seed: &str, iters: &str, out: &Path) -> String {
    let (ok, stdout, stderr) = marvel_ran(&[
        "train",
        bench,
        "--seed",
        seed,
        "--iters",
        iters,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}{stderr}");
    stdout
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn boxed(v: &serde_json::Value) -> IntervalBox {
    let f = |k: &str| -> Vec<f64> {
        v[k].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    IntervalBox {
        lower: marvel::linalg::Vector::from_vec(f("lower")),
        upper: marvel::linalg::Vector::from_vec(f("upper")),
    }
}

#[test]
fn a_partitioned_run_verifies_every_part_by_its_own_model_and_the_parts_cover_s0_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let bench = bench_file(tmp.path(), "max_parts = 4\nsplit_patience = 0\n");
    let run = tmp.path().join("run");
    let stdout = train(&bench, "2", "40", &run);
    assert!(
        stdout.contains("zero abstract loss at iteration")
            && stdout.contains(
                "VERIFIED with respect to the learned TVLG models of 4 parts of S0 at coverage n = 5"
            ),
        "{stdout}"
    );
    let safe = std::fs::read_dir(run.join("safe"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .starts_with("iter-")
        })
        .unwrap();
    let partition = json(&safe.join("partition.json"));
    let parts = partition["parts"].as_array().unwrap();
    assert_eq!(parts.len(), 4);
    let b = UnknownBenchmark::resolve(&bench).unwrap().unwrap();
    // Cover: every part inside S0, their volumes sum to S0's, and no two overlap in more than a
    // face, so their union is S0.
    let volume = |x: &IntervalBox| -> f64 {
        (0..x.lower.len())
            .map(|i| x.upper[i] - x.lower[i])
            .product()
    };
    let boxes: Vec<IntervalBox> = parts.iter().map(boxed).collect();
    for x in &boxes {
        for i in 0..2 {
            assert!(
                b.s0.lower[i] <= x.lower[i] && x.upper[i] <= b.s0.upper[i],
                "{x:?}"
            );
        }
    }
    let total: f64 = boxes.iter().map(volume).sum();
    assert!(
        (total - volume(&b.s0)).abs() <= 1e-12 * volume(&b.s0),
        "{total}"
    );
    for (k, x) in boxes.iter().enumerate() {
        for y in &boxes[k + 1..] {
            let overlap: f64 = (0..2)
                .map(|i| (x.upper[i].min(y.upper[i]) - x.lower[i].max(y.lower[i])).max(0.0))
                .product();
            assert_eq!(overlap, 0.0, "{x:?} {y:?}");
        }
    }
    // Every part is verified by its own policy and model: recomputed from the files alone,
    // from the part's box.
    for (p, x) in parts.iter().zip(&boxes) {
        let dir = safe.join(format!("part-{:03}", p["id"].as_u64().unwrap()));
        let policy = Policy::load(&dir.join("policy.json")).unwrap();
        let model = Tvlg::load(&dir.join("model.json")).unwrap();
        let lg = LinearGaussianPolicy::from_policy(&policy).unwrap();
        let (_, loss, _) = rollout_loss_gradient(&model, &lg, x, 5.0, b.horizon, &b.safe, None);
        assert_eq!(loss.total, 0.0, "part {}", p["id"]);
        // ... but not, in general, from all of S0 (the claim is per part).
        let report = std::fs::read_to_string(dir.join("report.txt")).unwrap();
        assert!(
            report.starts_with(&format!("part {} of S0: ", p["id"])),
            "{report}"
        );
        // Fresh rollouts of the part's policy from the part stay inside its boxes.
        let [outside, states] = [0, 1].map(|i| p["accuracy"][i].as_u64().unwrap());
        assert!(states >= 100 * 20, "{p}");
        assert!(outside as f64 <= 1e-3 * states as f64, "{p}");
    }
    let report = std::fs::read_to_string(safe.join("report.txt")).unwrap();
    assert!(report.contains("S0 is split into 4 parts"), "{report}");
    let summary = json(&run.join("summary.json"));
    assert_eq!(summary["parts"], 4);
    assert_eq!(summary["verified"], true);
}

#[test]
fn an_interrupted_partitioned_run_resumes_like_an_uninterrupted_one() {
    let tmp = tempfile::tempdir().unwrap();
    let bench = bench_file(tmp.path(), "max_parts = 4\nsplit_patience = 0\n");
    let (short, long) = (tmp.path().join("short"), tmp.path().join("long"));
    train(&bench, "0", "3", &short);
    assert!(
        json(&short.join("state.json"))["learner"]["unknown"]["parts"]
            .as_array()
            .is_some_and(|p| p.len() > 1)
    );
    let (ok, stdout, stderr) =
        marvel_ran(&["train", "--resume", short.to_str().unwrap(), "--iters", "8"]);
    assert!(ok, "{stdout}{stderr}");
    train(&bench, "0", "8", &long);
    let (a, b) = (
        json(&short.join("state.json")),
        json(&long.join("state.json")),
    );
    assert_eq!(a["iteration"], 8);
    assert_eq!(
        a["learner"]["unknown"]["parts"], b["learner"]["unknown"]["parts"],
        "the continued run's parts differ from an uninterrupted run's"
    );
    let losses = |s: &serde_json::Value| -> Vec<serde_json::Value> {
        s["history"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["abstract_loss"].clone())
            .collect()
    };
    assert_eq!(losses(&a), losses(&b));
    assert_eq!(
        std::fs::read_to_string(short.join("partition.json")).unwrap(),
        std::fs::read_to_string(long.join("partition.json")).unwrap()
    );
}

#[test]
fn partitioning_is_off_by_default_and_a_bad_max_parts_is_a_field_error() {
    let tmp = tempfile::tempdir().unwrap();
    let bench = bench_file(tmp.path(), "");
    let run = tmp.path().join("one");
    train(&bench, "0", "2", &run);
    let config = std::fs::read_to_string(run.join("config.json")).unwrap();
    assert!(
        !config.contains("max_parts") && !config.contains("split_patience"),
        "{config}"
    );
    assert!(!run.join("partition.json").exists() && !run.join("parts").exists());
    let state = json(&run.join("state.json"));
    assert!(
        state["learner"]["unknown"].is_object()
            && state["learner"]["unknown"].get("parts").is_none(),
        "{state}"
    );
    let bad = bench_file(tmp.path(), "max_parts = 0\n");
    let (ok, stdout, stderr) = marvel(&[
        "train",
        &bad,
        "--out",
        tmp.path().join("bad").to_str().unwrap(),
    ]);
    assert!(!ok, "{stdout}");
    assert!(
        stderr
            .contains("unstable-parts.toml: field `tvlg.max_parts`: expected at least 1, found 0"),
        "{stderr}"
    );
    assert!(!tmp.path().join("bad").exists());
    // Each part steps without an acceptance test: the trust region is refused with a partition.
    let both = bench_file(tmp.path(), "max_parts = 4\nrollback = true\n");
    let (ok, stdout, stderr) = marvel(&[
        "train",
        &both,
        "--out",
        tmp.path().join("both").to_str().unwrap(),
    ]);
    assert!(!ok, "{stdout}");
    assert!(
        stderr.contains(
            "field `tvlg.max_parts`: a partition of S0 cannot be combined with the trust region"
        ),
        "{stderr}"
    );
    assert!(!tmp.path().join("both").exists());
}
