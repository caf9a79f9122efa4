//! `marvel export minari` and `marvel export d4rl` as an offline-RL user meets them: a rollout
//! log exported, then loaded by Minari itself (`minari.load_dataset`) and by h5py from the
//! repository's `.venv` (made by `.ci/install-deps`), every episode compared with the log.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Loads the Minari dataset `argv[2]` (root in `MINARI_DATASETS_PATH`) and checks it against
/// the log `argv[1]` read with h5py: episodes, steps, shapes, values, end flags, provenance.
const MINARI_CHECK: &str = r#"
import json, sys
import h5py, numpy as np, minari
log, dataset_id = sys.argv[1], sys.argv[2]
with h5py.File(log, "r") as f:
    so, to, n = f["state_offsets"][:], f["step_offsets"][:], f["lengths"][:]
    term, div = f["terminated"][:].astype(bool), f["diverged"][:].astype(bool)
    ignored = json.loads(f.attrs["flags"]).get("ignore_termination", False)
    obs, act, rew, st = f["observations"][:], f["actions"][:], f["rewards"][:], f["states"][:]
    policy_sha = str(f.attrs["policy_sha256"])
expect = []
for i in range(len(n)):
    s = int(n[i]) - 1 if div[i] else int(n[i])
    if s > 0:
        expect.append((i, s))
ds = minari.load_dataset(dataset_id)
assert ds.total_episodes == len(expect), (ds.total_episodes, len(expect))
assert ds.total_steps == sum(s for _, s in expect), ds.total_steps
assert ds.observation_space.shape == (obs.shape[1],), ds.observation_space
assert ds.action_space.shape == (act.shape[1],), ds.action_space
assert ds.spec.dataset_id == dataset_id
terminated = 0
for ep, (i, s) in zip(ds.iterate_episodes(), expect):
    assert ep.observations.shape == (s + 1, obs.shape[1]), ep.observations.shape
    assert ep.actions.shape == (s, act.shape[1]), ep.actions.shape
    assert ep.rewards.shape == (s,)
    assert (ep.observations == obs[so[i]:so[i] + s + 1]).all()
    assert (ep.actions == act[to[i]:to[i] + s]).all()
    assert (ep.rewards == rew[to[i]:to[i] + s]).all()
    assert (ep.infos["state"] == st[so[i]:so[i] + s + 1]).all()
    t = bool(term[i] and not div[i] and not ignored)
    terminated += t
    assert ep.terminations.dtype == np.bool_ and ep.truncations.dtype == np.bool_
    assert bool(ep.terminations[-1]) == t and bool(ep.truncations[-1]) == (not t), i
    assert not ep.terminations[:-1].any() and not ep.truncations[:-1].any(), i
meta = ds.storage.metadata
assert meta["marvel"]["policy_sha256"] == policy_sha
assert meta["minari_version"] in minari.supported_dataset_versions
print(json.dumps({"episodes": ds.total_episodes, "steps": int(ds.total_steps), "terminated": terminated}))
"#;

/// Checks the D4RL file `argv[2]` against the log `argv[1]`.
const D4RL_CHECK: &str = r#"
import json, sys
import h5py, numpy as np
log, out = sys.argv[1], sys.argv[2]
with h5py.File(log, "r") as f:
    so, to, n = f["state_offsets"][:], f["step_offsets"][:], f["lengths"][:]
    term, div = f["terminated"][:].astype(bool), f["diverged"][:].astype(bool)
    obs, act, rew = f["observations"][:], f["actions"][:], f["rewards"][:]
    policy_sha = str(f.attrs["policy_sha256"])
want = {k: [] for k in ("observations", "next_observations", "actions", "rewards", "terminals", "timeouts")}
for i in range(len(n)):
    s = int(n[i]) - 1 if div[i] else int(n[i])
    if s == 0:
        continue
    want["observations"].append(obs[so[i]:so[i] + s])
    want["next_observations"].append(obs[so[i] + 1:so[i] + s + 1])
    want["actions"].append(act[to[i]:to[i] + s])
    want["rewards"].append(rew[to[i]:to[i] + s])
    t = bool(term[i] and not div[i])
    ends = np.zeros(s, dtype=bool); ends[-1] = True
    want["terminals"].append(ends & t)
    want["timeouts"].append(ends & (not t))
with h5py.File(out, "r") as d:
    for k, parts in want.items():
        got = d[k][:]
        w = np.concatenate(parts)
        assert got.shape == w.shape, (k, got.shape, w.shape)
        assert got.dtype == w.dtype or k in ("terminals", "timeouts"), (k, got.dtype)
        assert (got == w).all(), k
    assert d["terminals"].dtype == np.bool_ and d["timeouts"].dtype == np.bool_
    # Every episode ends in exactly one of the two.
    assert not (d["terminals"][:] & d["timeouts"][:]).any()
    assert str(d.attrs["policy_sha256"]) == policy_sha
    print(json.dumps({"transitions": int(d["rewards"].shape[0]), "terminals": int(d["terminals"][:].sum()), "timeouts": int(d["timeouts"][:].sum())}))
"#;

/// The repository's Python environment; its absence fails the test naming the installer.
fn python() -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    assert!(
        p.exists(),
        "{} is missing: run .ci/install-deps (it creates .venv with minari, gymnasium, h5py, numpy)",
        p.display()
    );
    p
}

fn marvel(args: &[&str], minari_root: Option<&Path>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_marvel"));
    c.args(args);
    if let Some(r) = minari_root {
        c.env("MINARI_DATASETS_PATH", r);
    }
    c.output().unwrap()
}

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "stdout: {}\nstderr: {}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn err(o: &Output) -> String {
    assert!(
        !o.status.success(),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn run_python(script: &str, args: &[&Path], minari_root: Option<&Path>) -> serde_json::Value {
    let mut c = Command::new(python());
    c.arg("-W").arg("ignore").arg("-c").arg(script).args(args);
    if let Some(r) = minari_root {
        c.env("MINARI_DATASETS_PATH", r);
    }
    let o = c.output().unwrap();
    assert!(
        o.status.success(),
        "python check failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

fn rollout(dir: &Path, task: &str, n: &str, horizon: &str) -> PathBuf {
    let log = dir.join(format!("{task}.h5"));
    ok(&marvel(
        &[
            "rollout",
            task,
            "--n",
            n,
            "--horizon",
            horizon,
            "--seed",
            "5",
            "--threads",
            "2",
            "--out",
            log.to_str().unwrap(),
        ],
        None,
    ));
    log
}

/// Exports `task`'s log both ways and checks each with its reader; returns (minari, d4rl).
fn export_and_check(task: &str, n: &str, horizon: &str) -> (serde_json::Value, serde_json::Value) {
    python();
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("minari");
    let log = rollout(dir.path(), task, n, horizon);
    let id = format!("marvel-test/{task}-random-v0");
    let out = ok(&marvel(
        &[
            "export",
            "minari",
            log.to_str().unwrap(),
            "--dataset-id",
            &id,
        ],
        Some(&root),
    ));
    assert!(out.contains(&id), "{out}");
    let m = run_python(MINARI_CHECK, &[&log, Path::new(&id)], Some(&root));
    let d4rl = dir.path().join("d4rl.h5");
    ok(&marvel(
        &[
            "export",
            "d4rl",
            log.to_str().unwrap(),
            d4rl.to_str().unwrap(),
        ],
        None,
    ));
    let d = run_python(D4RL_CHECK, &[&log, &d4rl], None);
    assert_eq!(m["steps"], d["transitions"]);
    assert_eq!(m["terminated"], d["terminals"]);
    (m, d)
}

#[test]
fn a_hopper_log_exported_to_minari_and_d4rl_loads_with_the_logs_values() {
    let (m, d) = export_and_check("hopper", "12", "80");
    assert_eq!(m["episodes"], 12);
    // Uniform random actions topple the hopper within 80 steps in some rollouts, not all.
    let t = m["terminated"].as_u64().unwrap();
    assert!(t > 0, "{m}");
    assert_eq!(
        d["terminals"].as_u64().unwrap() + d["timeouts"].as_u64().unwrap(),
        12
    );
}

#[test]
fn a_reacher_log_exported_to_minari_and_d4rl_has_only_truncated_episodes() {
    let (m, d) = export_and_check("reacher", "6", "50");
    assert_eq!(
        (m["episodes"].as_u64(), m["steps"].as_u64()),
        (Some(6), Some(300))
    );
    assert_eq!(
        (d["terminals"].as_u64(), d["timeouts"].as_u64()),
        (Some(0), Some(6))
    );
}

#[test]
fn the_default_minari_root_is_minari_datasets_path_and_root_overrides_it() {
    let dir = tempfile::tempdir().unwrap();
    let log = rollout(dir.path(), "reacher", "2", "5");
    let env_root = dir.path().join("env-root");
    let flag_root = dir.path().join("flag-root");
    ok(&marvel(
        &[
            "export",
            "minari",
            log.to_str().unwrap(),
            "--dataset-id",
            "ns/b-v1",
        ],
        Some(&env_root),
    ));
    assert!(env_root.join("ns/b-v1/data/metadata.json").is_file());
    ok(&marvel(
        &[
            "export",
            "minari",
            log.to_str().unwrap(),
            "--dataset-id",
            "ns/b-v1",
            "--root",
            flag_root.to_str().unwrap(),
        ],
        Some(&env_root),
    ));
    assert!(flag_root.join("ns/b-v1/data/main_data.hdf5").is_file());
}

#[test]
fn bad_inputs_get_errors_naming_the_file_or_field() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("root");
    let r = root.to_str().unwrap();
    let missing = dir.path().join("missing.h5");
    let e = err(&marvel(
        &[
            "export",
            "minari",
            missing.to_str().unwrap(),
            "--dataset-id",
            "ns/b-v0",
            "--root",
            r,
        ],
        None,
    ));
    assert!(
        e.contains("missing.h5") && e.contains("no such rollout log"),
        "{e}"
    );
    let e = err(&marvel(
        &[
            "export",
            "d4rl",
            missing.to_str().unwrap(),
            dir.path().join("o.h5").to_str().unwrap(),
        ],
        None,
    ));
    assert!(e.contains("missing.h5"), "{e}");

    let text = dir.path().join("notes.h5");
    std::fs::write(&text, "not HDF5").unwrap();
    let e = err(&marvel(
        &[
            "export",
            "minari",
            text.to_str().unwrap(),
            "--dataset-id",
            "ns/b-v0",
            "--root",
            r,
        ],
        None,
    ));
    assert!(e.contains("notes.h5") && e.contains("rollout log"), "{e}");

    // An HDF5 file that is not a rollout log names the missing dataset.
    let other = dir.path().join("other.h5");
    hdf5::File::create(&other)
        .unwrap()
        .new_dataset::<f64>()
        .shape([2])
        .create("x")
        .unwrap();
    let out = dir.path().join("o.h5");
    let e = err(&marvel(
        &[
            "export",
            "d4rl",
            other.to_str().unwrap(),
            out.to_str().unwrap(),
        ],
        None,
    ));
    assert!(e.contains("other.h5") && e.contains("lengths"), "{e}");
    assert!(!out.exists(), "no output from a bad log");

    let log = rollout(dir.path(), "reacher", "2", "5");
    let l = log.to_str().unwrap();
    for bad in ["b-v0", "ns/b", "ns/b-vx", "ns/b c-v0", "n/b-v0"] {
        let e = err(&marvel(
            &["export", "minari", l, "--dataset-id", bad, "--root", r],
            None,
        ));
        assert!(e.contains("--dataset-id") && e.contains(bad), "{e}");
    }
    assert!(!root.join("ns").exists(), "nothing written for a bad id");

    ok(&marvel(
        &[
            "export",
            "minari",
            l,
            "--dataset-id",
            "ns/b-v0",
            "--root",
            r,
        ],
        None,
    ));
    let meta = root.join("ns/b-v0/data/metadata.json");
    let before = std::fs::read(&meta).unwrap();
    let e = err(&marvel(
        &[
            "export",
            "minari",
            l,
            "--dataset-id",
            "ns/b-v0",
            "--root",
            r,
        ],
        None,
    ));
    assert!(
        e.contains("ns/b-v0") && e.contains("already exists") && e.contains("--force"),
        "{e}"
    );
    assert_eq!(
        std::fs::read(&meta).unwrap(),
        before,
        "the existing dataset is untouched"
    );
    ok(&marvel(
        &[
            "export",
            "minari",
            l,
            "--dataset-id",
            "ns/b-v0",
            "--root",
            r,
            "--force",
        ],
        None,
    ));
}
