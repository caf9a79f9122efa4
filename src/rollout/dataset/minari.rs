//! A batch as a Minari dataset (the `hdf5` data format of Minari 0.5): a directory
//! `ROOT/NAMESPACE/NAME-vN/data/` holding `metadata.json` and `main_data.hdf5`, which
//! `minari.load_dataset("NAMESPACE/NAME-vN")` reads when `ROOT` is Minari's datasets root.
//!
//! `main_data.hdf5` has one group `episode_K` per episode (attributes `id`, `total_steps`)
//! with `observations [steps+1, obs_dim]`, `actions [steps, act_dim]`, `rewards [steps]` (f64),
//! `terminations` and `truncations [steps]` (HDF5 booleans, as h5py stores numpy's), and
//! `infos/state [steps+1, state_dim]`, the verification states. `metadata.json` holds what
//! Minari's own writer puts there (the spaces serialised as Minari serialises gymnasium
//! spaces) and marvel's provenance under the key `marvel`.
//!
//! The dataset is built in a hidden temporary directory beside its place (Minari lists no
//! hidden directory) and renamed into place whole.

use std::path::{Path, PathBuf};

use super::{put, put_attr, rows, Source};
use crate::io::IoError;

/// The Minari version the written files declare: the storage format is Minari 0.5's, and
/// every 0.5 release accepts this version.
pub const MINARI_VERSION: &str = "0.5.0";

/// Minari's file names.
const MAIN_FILE: &str = "main_data.hdf5";
const METADATA_FILE: &str = "metadata.json";
const NAMESPACE_METADATA_FILE: &str = "namespace_metadata.json";

/// A dataset id `NAMESPACE/NAME-vN`, checked against Minari's id syntax.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DatasetId {
    pub namespace: String,
    pub name: String,
    pub version: u64,
}

/// A character Minari allows in a name (`[-_\w]`; marvel keeps to ASCII).
fn name_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_' || c == '-'
}

impl std::str::FromStr for DatasetId {
    type Err = String;
    fn from_str(id: &str) -> Result<DatasetId, String> {
        let form = "expected NAMESPACE/NAME-vN (letters, digits, `_` and `-`; the namespace may \
                    nest with `/`), e.g. marvel/hopper-random-v0";
        let Some((namespace, rest)) = id.rsplit_once('/') else {
            return Err(format!("dataset id `{id}` has no namespace: {form}"));
        };
        let Some((name, version)) = rest.rsplit_once("-v") else {
            return Err(format!("dataset id `{id}` has no version `-vN`: {form}"));
        };
        if version.is_empty() || !version.bytes().all(|b| b.is_ascii_digit()) {
            return Err(format!(
                "dataset id `{id}`: the version `{version}` is not a number: {form}"
            ));
        }
        let version: u64 = version
            .parse()
            .map_err(|_| format!("dataset id `{id}`: the version is too large"))?;
        if name.is_empty() || !name.chars().all(name_char) {
            return Err(format!("dataset id `{id}`: bad name `{name}`: {form}"));
        }
        let parts: Vec<&str> = namespace.split('/').collect();
        if namespace.len() < 2
            || parts
                .iter()
                .any(|p| p.is_empty() || !p.chars().all(name_char))
        {
            return Err(format!(
                "dataset id `{id}`: bad namespace `{namespace}` (at least 2 characters, \
                 components of letters, digits, `_` and `-`): {form}"
            ));
        }
        Ok(DatasetId {
            namespace: namespace.to_string(),
            name: name.to_string(),
            version,
        })
    }
}

impl std::fmt::Display for DatasetId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}-v{}", self.namespace, self.name, self.version)
    }
}

/// Minari's datasets root: `$MINARI_DATASETS_PATH`, else `~/.minari/datasets` (as
/// `minari.storage.get_dataset_path` resolves it).
pub fn default_root() -> Result<PathBuf, String> {
    if let Some(p) = std::env::var_os("MINARI_DATASETS_PATH") {
        return Ok(PathBuf::from(p));
    }
    std::env::var_os("HOME")
        .map(|h| PathBuf::from(h).join(".minari").join("datasets"))
        .ok_or_else(|| {
            "neither MINARI_DATASETS_PATH nor HOME is set: give the datasets root with --root"
                .to_string()
        })
}

/// Who made the dataset (Minari's optional metadata fields; absent ones are left out).
#[derive(Debug, Clone, Default)]
pub struct Authorship {
    pub author: Option<String>,
    pub author_email: Option<String>,
    pub code_permalink: Option<String>,
    pub algorithm_name: Option<String>,
    pub description: Option<String>,
}

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    /// The dataset's directory (`ROOT/NAMESPACE/NAME-vN`).
    pub dir: PathBuf,
    pub episodes: usize,
    pub steps: usize,
    /// Rollouts of the log left out (diverged at their first step).
    pub skipped: usize,
}

/// A float as Python's `json` writes it (`Infinity` for infinities, which `json.loads` reads).
fn py_float(x: f64) -> String {
    if x == f64::INFINITY {
        "Infinity".into()
    } else if x == f64::NEG_INFINITY {
        "-Infinity".into()
    } else if x.is_nan() {
        "NaN".into()
    } else {
        format!("{x:?}")
    }
}

/// A float64 `Box` space serialised as Minari serialises gymnasium's (`serialize_space`).
pub fn box_space(low: &[f64], high: &[f64]) -> String {
    let list = |v: &[f64]| {
        v.iter()
            .map(|&x| py_float(x))
            .collect::<Vec<_>>()
            .join(", ")
    };
    format!(
        "{{\"type\": \"Box\", \"dtype\": \"float64\", \"shape\": [{}], \"low\": [{}], \"high\": [{}]}}",
        low.len(),
        list(low),
        list(high)
    )
}

/// Removes a directory tree when dropped (unless disarmed).
struct TempDir(Option<PathBuf>);

impl Drop for TempDir {
    fn drop(&mut self) {
        if let Some(p) = self.0.take() {
            let _ = std::fs::remove_dir_all(p);
        }
    }
}

/// Writes `source` as the Minari dataset `id` under `root`. An existing dataset of that id is
/// refused unless `force`, and then replaced whole.
pub fn write(
    source: &Source<'_>,
    id: &DatasetId,
    root: &Path,
    force: bool,
    who: &Authorship,
) -> Result<Written, IoError> {
    let parent = root.join(&id.namespace);
    let leaf = format!("{}-v{}", id.name, id.version);
    let dir = parent.join(&leaf);
    let werr = |p: &Path, message: String| IoError::Write {
        path: p.to_path_buf(),
        message,
    };
    if std::fs::symlink_metadata(&dir).is_ok() && !force {
        return Err(werr(
            &dir,
            format!("the dataset {id} already exists (give --force to replace it)"),
        ));
    }
    std::fs::create_dir_all(&parent).map_err(|e| werr(&parent, e.to_string()))?;
    // Minari marks each namespace directory with this file.
    let ns_meta = parent.join(NAMESPACE_METADATA_FILE);
    if !ns_meta.exists() {
        crate::io::write_file(&ns_meta, b"{}")?;
    }
    let temp_path = parent.join(format!(".{leaf}.tmp{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&temp_path);
    let data = temp_path.join("data");
    std::fs::create_dir_all(&data).map_err(|e| werr(&temp_path, e.to_string()))?;
    let mut temp = TempDir(Some(temp_path.clone()));

    let episodes = source.episodes();
    let b = source.batch;
    let (od, ad, sd) = (b.obs_dim, b.act_dim, b.state_dim);
    let main = data.join(MAIN_FILE);
    let shown = dir.join("data").join(MAIN_FILE);
    {
        let file = hdf5::File::create(&main).map_err(super::h5err(&shown))?;
        for (k, e) in episodes.iter().enumerate() {
            let g = file
                .create_group(&format!("episode_{k}"))
                .map_err(super::h5err(&shown))?;
            let (i, s) = (e.rollout, e.steps);
            put_attr(&g, "id", k as i64, &shown)?;
            put_attr(&g, "total_steps", s as i64, &shown)?;
            put_attr(&g, "marvel_rollout", i as i64, &shown)?;
            put_attr(&g, "marvel_diverged", e.diverged, &shown)?;
            let t1 = b.horizon + 1;
            put(
                &g,
                "observations",
                &[s + 1, od],
                rows(&b.observations, i, t1, od, 0, s + 1),
                false,
                &shown,
            )?;
            put(
                &g,
                "actions",
                &[s, ad],
                rows(&b.actions, i, b.horizon, ad, 0, s),
                false,
                &shown,
            )?;
            put(
                &g,
                "rewards",
                &[s],
                rows(&b.rewards, i, b.horizon, 1, 0, s),
                false,
                &shown,
            )?;
            let mut terminations = vec![false; s];
            let mut truncations = vec![false; s];
            terminations[s - 1] = e.terminated;
            truncations[s - 1] = !e.terminated;
            put(&g, "terminations", &[s], &terminations, false, &shown)?;
            put(&g, "truncations", &[s], &truncations, false, &shown)?;
            let infos = g.create_group("infos").map_err(super::h5err(&shown))?;
            put(
                &infos,
                "state",
                &[s + 1, sd],
                rows(&b.states, i, t1, sd, 0, s + 1),
                false,
                &shown,
            )?;
        }
        file.flush().map_err(super::h5err(&shown))?;
    }
    let size_mb = std::fs::metadata(&main)
        .map(|m| m.len() as f64 / 1e6)
        .unwrap_or(0.0);
    let steps: usize = episodes.iter().map(|e| e.steps).sum();
    let obs_space = box_space(&vec![f64::NEG_INFINITY; od], &vec![f64::INFINITY; od]);
    let (low, high): (Vec<f64>, Vec<f64>) = source.action_range.iter().copied().unzip();
    let act_space = box_space(&low, &high);
    let mut meta = serde_json::json!({
        "total_episodes": episodes.len(),
        "total_steps": steps,
        "data_format": "hdf5",
        "jpeg_encoding": false,
        "observation_space": obs_space,
        "action_space": act_space,
        "env_spec": serde_json::Value::Null,
        "dataset_id": id.to_string(),
        "algorithm_name": who.algorithm_name.clone().unwrap_or_else(|| {
            // A policy file, or a description in parentheses (the uniform random policy).
            let p = source.meta.policy_file.trim_start_matches('(').trim_end_matches(')');
            if p.is_empty() {
                "marvel rollout".to_string()
            } else if p.len() < source.meta.policy_file.len() {
                format!("marvel rollout, {p}")
            } else {
                format!("marvel rollout of the policy {p}")
            }
        }),
        "description": who.description.clone().unwrap_or_else(|| format!(
            "{} rollouts of marvel's {} task (a model of gym's {}, MuJoCo {}), seed {}, horizon {}",
            b.n, b.task, source.meta.gym_id, source.meta.mujoco_version, b.seed, b.horizon
        )),
        "minari_version": MINARI_VERSION,
        "dataset_size": (size_mb * 10.0).round() / 10.0,
        "marvel": source.provenance(),
    });
    let obj = meta.as_object_mut().expect("a JSON object");
    if let Some(a) = &who.author {
        obj.insert("author".into(), serde_json::json!([a]));
    }
    if let Some(a) = &who.author_email {
        obj.insert("author_email".into(), serde_json::json!([a]));
    }
    if let Some(c) = &who.code_permalink {
        obj.insert("code_permalink".into(), serde_json::json!(c));
    }
    let text = serde_json::to_string(&meta).map_err(|e| werr(&dir, e.to_string()))?;
    crate::io::write_file(&data.join(METADATA_FILE), text.as_bytes())?;

    // Into place: an existing dataset (with --force) is moved aside first and removed after.
    let aside = parent.join(format!(".{leaf}.old{}", std::process::id()));
    let replacing = std::fs::symlink_metadata(&dir).is_ok();
    if replacing {
        let _ = std::fs::remove_dir_all(&aside);
        std::fs::rename(&dir, &aside).map_err(|e| werr(&dir, e.to_string()))?;
    }
    if let Err(e) = std::fs::rename(&temp_path, &dir) {
        if replacing {
            let _ = std::fs::rename(&aside, &dir);
        }
        return Err(werr(&dir, e.to_string()));
    }
    temp.0 = None;
    if replacing {
        let _ = std::fs::remove_dir_all(&aside).or_else(|_| std::fs::remove_file(&aside));
    }
    Ok(Written {
        dir,
        episodes: episodes.len(),
        steps,
        skipped: b.n - episodes.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::super::tests::{batch, meta, source};
    use super::*;

    #[test]
    fn dataset_ids_follow_minaris_syntax() {
        let id: DatasetId = "marvel/hopper-random-v3".parse().unwrap();
        assert_eq!(
            id,
            DatasetId {
                namespace: "marvel".into(),
                name: "hopper-random".into(),
                version: 3
            }
        );
        assert_eq!(id.to_string(), "marvel/hopper-random-v3");
        assert!("a/b/name-v0".parse::<DatasetId>().is_ok());
        for bad in [
            "hopper-v0",
            "marvel/hopper",
            "marvel/hopper-vx",
            "marvel/-v1",
            "m/hopper-v1",
            "marvel//x/hopper-v1",
            "../x/hopper-v1",
            "marvel/hop per-v1",
        ] {
            let e = bad.parse::<DatasetId>().unwrap_err();
            assert!(e.contains(bad) && e.contains("NAMESPACE/NAME-vN"), "{e}");
        }
    }

    #[test]
    fn spaces_are_serialised_as_minari_does() {
        assert_eq!(
            box_space(&[-1.0, f64::NEG_INFINITY], &[0.5, f64::INFINITY]),
            "{\"type\": \"Box\", \"dtype\": \"float64\", \"shape\": [2], \"low\": [-1.0, -Infinity], \"high\": [0.5, Infinity]}"
        );
    }

    #[test]
    fn an_existing_dataset_is_refused_without_force_and_replaced_whole_with_it() {
        let root = tempfile::tempdir().unwrap();
        let b = batch();
        let m = meta("{}");
        let id: DatasetId = "ns/t-v0".parse().unwrap();
        let w = write(
            &source(&b, &m),
            &id,
            root.path(),
            false,
            &Authorship::default(),
        )
        .unwrap();
        assert_eq!((w.episodes, w.steps, w.skipped), (3, 6, 1));
        let e = write(
            &source(&b, &m),
            &id,
            root.path(),
            false,
            &Authorship::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("ns/t-v0") && e.contains("--force"), "{e}");
        write(
            &source(&b, &m),
            &id,
            root.path(),
            true,
            &Authorship::default(),
        )
        .unwrap();
        let mut left: Vec<String> = std::fs::read_dir(root.path().join("ns"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(
            left,
            vec!["namespace_metadata.json", "t-v0"],
            "no temporary left"
        );
        let f = hdf5::File::open(w.dir.join("data").join(MAIN_FILE)).unwrap();
        let term: Vec<bool> = f
            .dataset("episode_0/terminations")
            .unwrap()
            .read_raw()
            .unwrap();
        let trunc: Vec<bool> = f
            .dataset("episode_1/truncations")
            .unwrap()
            .read_raw()
            .unwrap();
        assert_eq!((term, trunc), (vec![false, true], vec![false, false, true]));
    }
}
