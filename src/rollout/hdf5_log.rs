//! Rollout batches as HDF5 files (one file per batch), readable with h5py:
//!
//! | dataset | shape | type |
//! |---|---|---|
//! | `states` | `[N, T+1, n]` | f64, verification states |
//! | `observations` | `[N, T+1, obs_dim]` | f64, gym observations |
//! | `actions` | `[N, T, m]` | f64 |
//! | `rewards` | `[N, T]` | f64 |
//! | `lengths` | `[N]` | u64 |
//! | `terminated`, `diverged` | `[N]` | u8 (0/1) |
//!
//! File attributes: `task`, `seed` (u64), `horizon` (u64), `policy_file`, `policy_sha256`
//! (hex SHA-256 of the policy file's bytes), `marvel_version`, `state_coords` (the meaning of
//! each state coordinate, `;`-separated). Entries past `lengths[i]` are zero.

use std::path::Path;
use std::str::FromStr;

use hdf5::types::VarLenUnicode;

use super::Batch;
use crate::io::{AtomicOutput, IoError};

/// Provenance written beside the data.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchMeta {
    pub policy_file: String,
    pub policy_sha256: String,
    pub state_coords: Vec<String>,
}

/// Maps an HDF5 error to a write error naming the file (shared by every HDF5 log marvel writes).
pub(crate) fn h5err(path: &Path) -> impl Fn(hdf5::Error) -> IoError + '_ {
    move |e| IoError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Writes a string attribute.
pub(crate) fn put_str(
    file: &hdf5::File,
    name: &str,
    value: &str,
    path: &Path,
) -> Result<(), IoError> {
    let v = VarLenUnicode::from_str(value).map_err(|e| IoError::Write {
        path: path.to_path_buf(),
        message: format!("attribute {name}: {e}"),
    })?;
    file.new_attr::<VarLenUnicode>()
        .shape(())
        .create(name)
        .and_then(|a| a.write_scalar(&v))
        .map_err(h5err(path))
}

/// Writes a scalar attribute.
pub(crate) fn put_scalar<T: hdf5::H5Type>(
    file: &hdf5::File,
    name: &str,
    value: T,
    path: &Path,
) -> Result<(), IoError> {
    file.new_attr::<T>()
        .shape(())
        .create(name)
        .and_then(|a| a.write_scalar(&value))
        .map_err(h5err(path))
}

/// Writes a dataset of the given shape from row-major data.
pub(crate) fn put_data<T: hdf5::H5Type>(
    file: &hdf5::File,
    name: &str,
    shape: &[usize],
    data: &[T],
    path: &Path,
) -> Result<(), IoError> {
    file.new_dataset::<T>()
        .shape(shape)
        .create(name)
        .and_then(|d| d.write_raw(data))
        .map_err(h5err(path))
}

/// Writes `batch` to `out` (already reserved, see [`AtomicOutput::new`]) and renames it into
/// place.
pub fn write_batch(out: AtomicOutput, batch: &Batch, meta: &BatchMeta) -> Result<(), IoError> {
    let target = out.target().to_path_buf();
    let path = target.as_path();
    {
        let file = hdf5::File::create(out.temp_path()).map_err(h5err(path))?;
        let (n, t) = (batch.n, batch.horizon);
        put_data(
            &file,
            "states",
            &[n, t + 1, batch.state_dim],
            &batch.states,
            path,
        )?;
        put_data(
            &file,
            "observations",
            &[n, t + 1, batch.obs_dim],
            &batch.observations,
            path,
        )?;
        put_data(
            &file,
            "actions",
            &[n, t, batch.act_dim],
            &batch.actions,
            path,
        )?;
        put_data(&file, "rewards", &[n, t], &batch.rewards, path)?;
        let lengths: Vec<u64> = batch.lengths.iter().map(|&l| l as u64).collect();
        put_data(&file, "lengths", &[n], &lengths, path)?;
        let flags = |v: &[bool]| v.iter().map(|&b| u8::from(b)).collect::<Vec<u8>>();
        put_data(&file, "terminated", &[n], &flags(&batch.terminated), path)?;
        put_data(&file, "diverged", &[n], &flags(&batch.diverged), path)?;
        put_str(&file, "task", &batch.task, path)?;
        put_scalar(&file, "seed", batch.seed, path)?;
        put_scalar(&file, "horizon", t as u64, path)?;
        put_str(&file, "policy_file", &meta.policy_file, path)?;
        put_str(&file, "policy_sha256", &meta.policy_sha256, path)?;
        put_str(&file, "marvel_version", env!("CARGO_PKG_VERSION"), path)?;
        put_str(&file, "state_coords", &meta.state_coords.join(";"), path)?;
        file.flush().map_err(h5err(path))?;
    }
    out.commit()
}

/// Reads a batch file written by [`write_batch`].
pub fn read_batch(path: &Path) -> Result<(Batch, BatchMeta), IoError> {
    let rerr = |e: hdf5::Error| IoError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let file = hdf5::File::open(path).map_err(rerr)?;
    let ds = |name: &str| file.dataset(name).map_err(rerr);
    let states_ds = ds("states")?;
    let shape = states_ds.shape();
    let bad = |what: &str| IoError::Read {
        path: path.to_path_buf(),
        message: format!("unexpected layout: {what}"),
    };
    if shape.len() != 3 || shape[1] == 0 {
        return Err(bad("states must be [N, T+1, n]"));
    }
    let (n, horizon, state_dim) = (shape[0], shape[1] - 1, shape[2]);
    let obs_ds = ds("observations")?;
    let act_ds = ds("actions")?;
    let (obs_dim, act_dim) = (
        *obs_ds
            .shape()
            .get(2)
            .ok_or_else(|| bad("observations must be 3-D"))?,
        *act_ds
            .shape()
            .get(2)
            .ok_or_else(|| bad("actions must be 3-D"))?,
    );
    let str_attr = |name: &str| -> Result<String, IoError> {
        Ok(file
            .attr(name)
            .and_then(|a| a.read_scalar::<VarLenUnicode>())
            .map_err(rerr)?
            .as_str()
            .to_string())
    };
    let u64_attr = |name: &str| {
        file.attr(name)
            .and_then(|a| a.read_scalar::<u64>())
            .map_err(rerr)
    };
    let to_bool = |v: Vec<u8>| v.into_iter().map(|b| b != 0).collect::<Vec<bool>>();
    let batch = Batch {
        task: str_attr("task")?,
        n,
        horizon,
        seed: u64_attr("seed")?,
        state_dim,
        obs_dim,
        act_dim,
        states: states_ds.read_raw().map_err(rerr)?,
        observations: obs_ds.read_raw().map_err(rerr)?,
        actions: act_ds.read_raw().map_err(rerr)?,
        rewards: ds("rewards")?.read_raw().map_err(rerr)?,
        lengths: ds("lengths")?
            .read_raw::<u64>()
            .map_err(rerr)?
            .into_iter()
            .map(|l| l as usize)
            .collect(),
        terminated: to_bool(ds("terminated")?.read_raw().map_err(rerr)?),
        diverged: to_bool(ds("diverged")?.read_raw().map_err(rerr)?),
    };
    let coords = str_attr("state_coords")?;
    let meta = BatchMeta {
        policy_file: str_attr("policy_file")?,
        policy_sha256: str_attr("policy_sha256")?,
        state_coords: if coords.is_empty() {
            vec![]
        } else {
            coords.split(';').map(str::to_string).collect()
        },
    };
    Ok((batch, meta))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_batch() -> Batch {
        let (n, t, sd, od, ad) = (3, 4, 2, 3, 1);
        let f = |len: usize, k: f64| (0..len).map(|i| i as f64 * k + 0.5).collect::<Vec<f64>>();
        Batch {
            task: "hopper".into(),
            n,
            horizon: t,
            seed: 12345678901234,
            state_dim: sd,
            obs_dim: od,
            act_dim: ad,
            states: f(n * (t + 1) * sd, 0.1),
            observations: f(n * (t + 1) * od, -0.2),
            actions: f(n * t * ad, 1e-3),
            rewards: f(n * t, 3.0),
            lengths: vec![4, 2, 1],
            terminated: vec![false, true, false],
            diverged: vec![false, false, true],
        }
    }

    #[test]
    fn batch_round_trips_through_hdf5_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.h5");
        let b = small_batch();
        let meta = BatchMeta {
            policy_file: "p.json".into(),
            policy_sha256: crate::io::sha256_hex(b"{}"),
            state_coords: vec!["a".into(), "b".into()],
        };
        write_batch(AtomicOutput::new(&p).unwrap(), &b, &meta).unwrap();
        let (b2, meta2) = read_batch(&p).unwrap();
        assert_eq!(b, b2);
        assert_eq!(meta, meta2);
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "no temporary left"
        );
    }
}
