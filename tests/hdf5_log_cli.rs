//! A rollout log as a Python user reads it: `marvel rollout` writes the ragged layout, and h5py
//! (Debian's python3-h5py, installed by `.ci/install-deps`) finds every rollout by its offsets,
//! the columns' names and units, the compression and the provenance attributes.

use std::process::Command;

use marvel::rollout::hdf5_log::read_batch;

const READER: &str = r#"
import json, sys
import h5py
with h5py.File(sys.argv[1], "r") as f:
    so, to, n = f["state_offsets"][:], f["step_offsets"][:], f["lengths"][:]
    first = f["states"][so[0]:so[1]]
    # Signed offsets and lengths: numpy arithmetic on them still indexes.
    assert (f["states"][so[0]:so[0] + n[0] + 1] == first).all()
    out = {
        "layout_version": int(f.attrs["layout_version"]),
        "seed": int(f.attrs["seed"]),
        "rows": [int(so[i + 1] - so[i]) for i in range(len(n))],
        "steps": [int(to[i + 1] - to[i]) for i in range(len(n))],
        "lengths": [int(x) for x in n],
        "first_rollout_sum": float(first.sum()),
        "returns": [float(f["rewards"][to[i]:to[i + 1]].sum()) for i in range(len(n))],
        "columns": [str(c) for c in f["states"].attrs["columns"]],
        "units": [str(u) for u in f["states"].attrs["units"]],
        "compression": f["states"].compression,
        "shuffle": bool(f["states"].shuffle),
        "attrs": {k: str(f.attrs[k]) for k in ("policy_sha256", "mjcf_sha256", "mujoco_version", "marvel_version", "flags", "gym_id")},
    }
print(json.dumps(out))
"#;

#[test]
fn h5py_reads_a_ragged_rollout_log_by_its_offsets_with_names_units_and_provenance() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("hopper.h5");
    let o = Command::new(env!("CARGO_BIN_EXE_marvel"))
        .args([
            "rollout",
            "hopper",
            "--n",
            "6",
            "--horizon",
            "300",
            "--seed",
            "3",
            "--threads",
            "1",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Not skipped when h5py is missing: the test is about what a Python user sees.
    let py = Command::new("/usr/bin/python3")
        .arg("-c")
        .arg(READER)
        .arg(&out)
        .output()
        .expect("/usr/bin/python3 runs (install python3-h5py with .ci/install-deps)");
    assert!(
        py.status.success(),
        "h5py could not read the log (python3-h5py installed by .ci/install-deps?): {}",
        String::from_utf8_lossy(&py.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    let (batch, meta) = read_batch(&out).unwrap();
    assert_eq!(j["layout_version"], 2);
    assert_eq!(j["seed"], 3);
    let lengths: Vec<u64> = batch.lengths.iter().map(|&l| l as u64).collect();
    assert_eq!(j["lengths"], serde_json::json!(lengths));
    // A random Hopper falls: the rollouts are shorter than the horizon and of different lengths.
    assert!(lengths.iter().any(|&l| l < 300), "{lengths:?}");
    let rows: Vec<u64> = lengths.iter().map(|l| l + 1).collect();
    assert_eq!(j["rows"], serde_json::json!(rows));
    assert_eq!(j["steps"], serde_json::json!(lengths));
    let first: f64 = (0..=batch.lengths[0])
        .flat_map(|t| batch.state(0, t).iter().copied())
        .sum();
    assert!((j["first_rollout_sum"].as_f64().unwrap() - first).abs() < 1e-9 * (1.0 + first.abs()));
    for (i, r) in j["returns"].as_array().unwrap().iter().enumerate() {
        let want = batch.episode_return(i);
        assert!(
            (r.as_f64().unwrap() - want).abs() < 1e-9 * (1.0 + want.abs()),
            "{i}"
        );
    }
    assert_eq!(j["columns"][0], "qpos rootz (height)");
    assert_eq!(j["units"][0], "m");
    assert_eq!(j["units"][1], "rad");
    assert_eq!(j["compression"], "gzip");
    assert_eq!(j["shuffle"], true);
    let attrs = &j["attrs"];
    assert_eq!(attrs["policy_sha256"], meta.policy_sha256.as_str());
    assert_eq!(attrs["mjcf_sha256"].as_str().unwrap().len(), 64);
    assert_eq!(attrs["mujoco_version"], "2.2.2");
    assert_eq!(attrs["gym_id"], "Hopper-v2");
    assert_eq!(attrs["marvel_version"], env!("CARGO_PKG_VERSION"));
    let flags: serde_json::Value = serde_json::from_str(attrs["flags"].as_str().unwrap()).unwrap();
    assert_eq!(flags["n"], 6);
    assert_eq!(flags["horizon"], 300);
    assert_eq!(flags["seed"], 3);
}
