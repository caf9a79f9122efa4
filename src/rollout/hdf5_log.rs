//! Rollout batches as HDF5 files (one file per batch), in a layout that describes itself
//! (layout version 2, see `docs/reference/hdf5.md`): rollouts of different lengths stored back
//! to back without padding, found by offsets, chunked and compressed (shuffle + deflate), with
//! attributes naming every column, its unit where known, and the batch's provenance (seed,
//! policy and MJCF hashes, MuJoCo's and marvel's versions, the flags it was made with).
//!
//! | dataset | shape | type |
//! |---|---|---|
//! | `states` | `[N + S, n]` | f64, verification states, rollout `i` at rows `state_offsets[i]..state_offsets[i+1]` |
//! | `observations` | `[N + S, obs_dim]` | f64, gym observations, rows as `states` |
//! | `actions` | `[S, m]` | f64, rollout `i` at rows `step_offsets[i]..step_offsets[i+1]` |
//! | `rewards` | `[S]` | f64, rows as `actions` |
//! | `state_offsets`, `step_offsets` | `[N + 1]` | i64 |
//! | `lengths` | `[N]` | i64 |
//! | `terminated`, `diverged` | `[N]` | u8 (0/1) |
//!
//! (`S` the steps of all rollouts.) [`read_batch`] also reads the padded layout (version 1, no
//! `layout_version` attribute: every rollout padded with zeros to the horizon), which
//! [`write_batch_padded`] still writes as the baseline of `marvel bench log`.

use std::path::Path;
use std::str::FromStr;

use hdf5::types::VarLenUnicode;

use super::Batch;
use crate::io::{AtomicOutput, IoError};

/// The layout [`write_batch`] writes (the file attribute `layout_version`).
pub const LAYOUT_VERSION: u64 = 2;

/// The value of the file attribute `layout`.
pub const LAYOUT_NAME: &str = "marvel rollouts (ragged, by offsets)";

/// Rows per chunk of a compressed dataset (about 90 KB for Hopper's 11 states).
const CHUNK_ROWS: usize = 1024;

/// Deflate level of the compressed byte planes (see [`COMPRESSED_PLANES`]): deflate's fastest.
const DEFLATE_LEVEL: u8 = 1;

/// Provenance written beside the data.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BatchMeta {
    pub policy_file: String,
    pub policy_sha256: String,
    /// What each verification-state coordinate is.
    pub state_coords: Vec<String>,
    /// The gym task the batch's task models (e.g. `Hopper-v2`).
    pub gym_id: String,
    /// The MJCF model simulated: its file (or the built-in model's name) and the SHA-256 of its
    /// bytes.
    pub mjcf_file: String,
    pub mjcf_sha256: String,
    /// MuJoCo's version (e.g. `2.2.2`).
    pub mujoco_version: String,
    /// The version of marvel that wrote the file.
    pub marvel_version: String,
    /// The options the batch was made with, as one JSON object.
    pub flags: String,
}

/// The unit of a verification-state coordinate, from its name (see `docs/reference/tasks.md`):
/// slide joints (`rootx`, `rootz`, `slider`) in m and m/s, every other joint in rad and rad/s,
/// Cartesian coordinates (`… x`, `… y`, `… z`) in m. Empty where the name says nothing.
pub fn unit_of(coord: &str) -> &'static str {
    let joint = coord.split_whitespace().nth(1).unwrap_or("");
    let slide = matches!(joint, "rootx" | "rootz" | "slider");
    if coord.starts_with("qpos ") {
        if slide {
            "m"
        } else {
            "rad"
        }
    } else if coord.starts_with("qvel ") {
        if slide {
            "m/s"
        } else {
            "rad/s"
        }
    } else if coord.ends_with(" x") || coord.ends_with(" y") || coord.ends_with(" z") {
        "m"
    } else {
        ""
    }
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

/// Writes a string-array attribute on a dataset.
fn put_str_list(
    ds: &hdf5::Dataset,
    name: &str,
    values: &[String],
    path: &Path,
) -> Result<(), IoError> {
    let v = values
        .iter()
        .map(|s| VarLenUnicode::from_str(s))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| IoError::Write {
            path: path.to_path_buf(),
            message: format!("attribute {name}: {e}"),
        })?;
    ds.new_attr::<VarLenUnicode>()
        .shape([v.len()])
        .create(name)
        .and_then(|a| a.write_raw(&v))
        .map_err(h5err(path))
}

/// Writes a chunked, shuffled and deflated dataset of `rows` rows of `cols` values (`cols = 0`:
/// a 1-D dataset) taken from `segments` one after the other, with the attributes `columns` and
/// `units` when given. The chunks are made here and written as they are stored
/// ([`Chunk::deflate`]), so HDF5 copies and compresses nothing.
#[allow(clippy::too_many_arguments)]
fn put_table(
    file: &hdf5::File,
    name: &str,
    rows: usize,
    cols: usize,
    segments: &[&[f64]],
    columns: &[String],
    units: &[String],
    path: &Path,
) -> Result<(), IoError> {
    let chunk_rows = rows.min(CHUNK_ROWS);
    let mut builder = file.new_dataset::<f64>();
    // (HDF5 refuses a chunk larger than a fixed dimension: an empty table is left contiguous.)
    if rows > 0 {
        builder = builder.shuffle().deflate(DEFLATE_LEVEL);
        builder = if cols == 0 {
            builder.chunk([chunk_rows])
        } else {
            builder.chunk([chunk_rows, cols])
        };
    }
    let ds = if cols == 0 {
        builder.shape([rows]).create(name)
    } else {
        builder.shape([rows, cols]).create(name)
    }
    .map_err(h5err(path))?;
    if rows > 0 {
        let width = cols.max(1);
        let mut chunk = Chunk::new(chunk_rows * width);
        let mut pieces = segments.iter().copied().filter(|s| !s.is_empty());
        let mut piece: &[f64] = pieces.next().unwrap_or(&[]);
        for first_row in (0..rows).step_by(chunk_rows) {
            // Fill the chunk with the next rows (an edge chunk is stored whole, zero-padded).
            let mut filled = 0;
            let wanted = (rows - first_row).min(chunk_rows) * width;
            while filled < wanted {
                if piece.is_empty() {
                    piece = pieces.next().ok_or_else(|| IoError::Write {
                        path: path.to_path_buf(),
                        message: format!("dataset {name}: fewer values than {rows} rows"),
                    })?;
                }
                let take = piece.len().min(wanted - filled);
                chunk.values[filled..filled + take].copy_from_slice(&piece[..take]);
                filled += take;
                piece = &piece[take..];
            }
            chunk.values[filled..].fill(0.0);
            let stored = chunk.deflate().map_err(|message| IoError::Write {
                path: path.to_path_buf(),
                message: format!("dataset {name}: {message}"),
            })?;
            let offset = [first_row as u64, 0];
            // SAFETY: a valid dataset id; `offset` has the dataset's rank (1 or 2) entries
            // or more; `stored` is a complete filtered chunk of `stored.len()` bytes.
            let status = hdf5::sync::sync(|| unsafe {
                H5Dwrite_chunk(
                    ds.id(),
                    H5P_DEFAULT,
                    0,
                    offset.as_ptr(),
                    stored.len(),
                    stored.as_ptr().cast(),
                )
            });
            if status < 0 {
                return Err(IoError::Write {
                    path: path.to_path_buf(),
                    message: format!(
                        "dataset {name}: HDF5 could not write the chunk at row {first_row}"
                    ),
                });
            }
        }
    }
    if !columns.is_empty() {
        put_str_list(&ds, "columns", columns, path)?;
    }
    if !units.is_empty() {
        put_str_list(&ds, "units", units, path)?;
    }
    Ok(())
}

/// HDF5's default property list.
const H5P_DEFAULT: i64 = 0;

unsafe extern "C" {
    /// HDF5 1.10.3+: writes one chunk as stored (already filtered; `filters` is the mask of the
    /// filters skipped, 0 for none).
    fn H5Dwrite_chunk(
        dset_id: i64,
        dxpl_id: i64,
        filters: u32,
        offset: *const u64,
        data_size: usize,
        buf: *const std::ffi::c_void,
    ) -> i32;
}

/// One chunk's values and the buffers that turn them into the bytes HDF5 stores for the
/// shuffle and deflate filters.
struct Chunk {
    values: Vec<f64>,
    shuffled: Vec<u8>,
    stored: Vec<u8>,
    compressor: flate2::Compress,
}

/// Of each value's 8 little-endian bytes, how many (the most significant: sign, exponent and
/// the top mantissa bits) go through deflate's compressor; the others are kept as deflate's
/// stored blocks. Physics states' low mantissa bytes are noise that deflate cannot shrink
/// (measured on Pusher: the whole chunk at level 4 to 0.78 of its size for 13 µs a step, the
/// top two byte planes at level 1 to 0.87 for 1.5 µs).
const COMPRESSED_PLANES: usize = 2;

impl Chunk {
    fn new(len: usize) -> Chunk {
        Chunk {
            values: vec![0.0; len],
            shuffled: vec![0; 8 * len],
            stored: Vec::new(),
            compressor: flate2::Compress::new(
                flate2::Compression::new(DEFLATE_LEVEL.into()),
                false,
            ),
        }
    }

    /// The chunk as HDF5's filters store it: shuffled (byte `p` of every value, for `p` = 0 to
    /// 7, as the shuffle filter orders them), then one zlib stream (what the deflate filter
    /// inflates) of stored blocks for the low byte planes and a compressed block run for the
    /// top [`COMPRESSED_PLANES`].
    fn deflate(&mut self) -> Result<&[u8], String> {
        let n = self.values.len();
        for (i, v) in self.values.iter().enumerate() {
            for (p, byte) in v.to_le_bytes().into_iter().enumerate() {
                self.shuffled[p * n + i] = byte;
            }
        }
        let split = (8 - COMPRESSED_PLANES) * n;
        let (low, high) = self.shuffled.split_at(split);
        let out = &mut self.stored;
        out.clear();
        out.reserve(self.shuffled.len() + self.shuffled.len() / 16 + 64);
        // zlib header: deflate with a 32 KiB window, no dictionary (0x7801 is a multiple of 31).
        out.extend_from_slice(&[0x78, 0x01]);
        for block in low.chunks(usize::from(u16::MAX)) {
            // A stored block, not the last: its 3 header bits (BFINAL 0, BTYPE 00) padded to a
            // byte, then LEN and its one's complement, little-endian.
            let len = block.len() as u16;
            out.push(0);
            out.extend_from_slice(&len.to_le_bytes());
            out.extend_from_slice(&(!len).to_le_bytes());
            out.extend_from_slice(block);
        }
        // The compressed blocks start on the byte boundary where the stored ones end; the
        // last of them is final.
        self.compressor.reset();
        loop {
            let consumed = self.compressor.total_in() as usize;
            let status = self
                .compressor
                .compress_vec(&high[consumed..], out, flate2::FlushCompress::Finish)
                .map_err(|e| format!("deflate: {e}"))?;
            if status == flate2::Status::StreamEnd {
                break;
            }
            out.reserve(high.len() / 4 + 64);
        }
        out.extend_from_slice(&adler32(&self.shuffled).to_be_bytes());
        Ok(&self.stored)
    }
}

/// zlib's checksum of the uncompressed bytes (RFC 1950).
fn adler32(bytes: &[u8]) -> u32 {
    const MOD: u32 = 65521;
    // The largest run of bytes whose sums cannot overflow 32 bits before the modulo.
    const RUN: usize = 5552;
    let (mut a, mut b) = (1u32, 0u32);
    for run in bytes.chunks(RUN) {
        for &x in run {
            a += u32::from(x);
            b += a;
        }
        a %= MOD;
        b %= MOD;
    }
    (b << 16) | a
}

/// The rows of rollout `i` (`0..rows(i)`) of a padded `[N, stride, width]` array, as one slice
/// per rollout.
fn ragged(
    data: &[f64],
    n: usize,
    stride: usize,
    width: usize,
    rows: impl Fn(usize) -> usize,
) -> Vec<&[f64]> {
    (0..n)
        .map(|i| {
            let at = i * stride * width;
            &data[at..at + rows(i) * width]
        })
        .collect()
}

/// Writes `batch` to `out` (already reserved, see [`AtomicOutput::new`]) in the ragged layout
/// (see the module docs) and renames it into place.
pub fn write_batch(out: AtomicOutput, batch: &Batch, meta: &BatchMeta) -> Result<(), IoError> {
    let target = out.target().to_path_buf();
    let path = target.as_path();
    {
        let file = hdf5::File::create(out.temp_path()).map_err(h5err(path))?;
        let (n, t) = (batch.n, batch.horizon);
        let steps = batch.total_steps();
        // Signed: numpy turns `uint64 + 1` into a float, which cannot index an array.
        let mut state_offsets = vec![0i64; n + 1];
        let mut step_offsets = vec![0i64; n + 1];
        for i in 0..n {
            state_offsets[i + 1] = state_offsets[i] + batch.lengths[i] as i64 + 1;
            step_offsets[i + 1] = step_offsets[i] + batch.lengths[i] as i64;
        }
        let names = |prefix: &str, k: usize| -> Vec<String> {
            (0..k).map(|j| format!("{prefix} {j}")).collect()
        };
        let state_cols = if meta.state_coords.len() == batch.state_dim {
            meta.state_coords.clone()
        } else {
            names("state", batch.state_dim)
        };
        let state_units: Vec<String> = state_cols.iter().map(|c| unit_of(c).to_string()).collect();
        put_table(
            &file,
            "states",
            n + steps,
            batch.state_dim,
            &ragged(&batch.states, n, t + 1, batch.state_dim, |i| {
                batch.lengths[i] + 1
            }),
            &state_cols,
            &state_units,
            path,
        )?;
        put_table(
            &file,
            "observations",
            n + steps,
            batch.obs_dim,
            &ragged(&batch.observations, n, t + 1, batch.obs_dim, |i| {
                batch.lengths[i] + 1
            }),
            &names("observation", batch.obs_dim),
            &[],
            path,
        )?;
        put_table(
            &file,
            "actions",
            steps,
            batch.act_dim,
            &ragged(&batch.actions, n, t, batch.act_dim, |i| batch.lengths[i]),
            &names("actuator", batch.act_dim),
            &[],
            path,
        )?;
        put_table(
            &file,
            "rewards",
            steps,
            0,
            &ragged(&batch.rewards, n, t, 1, |i| batch.lengths[i]),
            &["reward".to_string()],
            &[],
            path,
        )?;
        put_data(&file, "state_offsets", &[n + 1], &state_offsets, path)?;
        put_data(&file, "step_offsets", &[n + 1], &step_offsets, path)?;
        let lengths: Vec<i64> = batch.lengths.iter().map(|&l| l as i64).collect();
        put_data(&file, "lengths", &[n], &lengths, path)?;
        let flags = |v: &[bool]| v.iter().map(|&b| u8::from(b)).collect::<Vec<u8>>();
        put_data(&file, "terminated", &[n], &flags(&batch.terminated), path)?;
        put_data(&file, "diverged", &[n], &flags(&batch.diverged), path)?;
        put_str(&file, "layout", LAYOUT_NAME, path)?;
        put_scalar(&file, "layout_version", LAYOUT_VERSION, path)?;
        put_str(&file, "task", &batch.task, path)?;
        put_str(&file, "gym_id", &meta.gym_id, path)?;
        put_scalar(&file, "seed", batch.seed, path)?;
        put_scalar(&file, "horizon", t as u64, path)?;
        put_scalar(&file, "rollouts", n as u64, path)?;
        put_scalar(&file, "steps", steps as u64, path)?;
        put_str(&file, "policy_file", &meta.policy_file, path)?;
        put_str(&file, "policy_sha256", &meta.policy_sha256, path)?;
        put_str(&file, "mjcf_file", &meta.mjcf_file, path)?;
        put_str(&file, "mjcf_sha256", &meta.mjcf_sha256, path)?;
        put_str(&file, "mujoco_version", &meta.mujoco_version, path)?;
        put_str(&file, "marvel_version", &meta.marvel_version, path)?;
        put_str(&file, "flags", &meta.flags, path)?;
        put_str(&file, "state_coords", &meta.state_coords.join(";"), path)?;
        file.flush().map_err(h5err(path))?;
    }
    out.commit()
}

/// Writes `batch` in the padded layout (version 1: `[N, T+1, .]` arrays, zeros past each
/// rollout's length, contiguous and uncompressed), the baseline `marvel bench log` measures the
/// ragged layout against.
pub fn write_batch_padded(
    out: AtomicOutput,
    batch: &Batch,
    meta: &BatchMeta,
) -> Result<(), IoError> {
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
        put_str(&file, "marvel_version", &meta.marvel_version, path)?;
        put_str(&file, "state_coords", &meta.state_coords.join(";"), path)?;
        file.flush().map_err(h5err(path))?;
    }
    out.commit()
}

/// Reads a batch file written by [`write_batch`] (the ragged layout) or in the padded layout
/// (version 1, [`write_batch_padded`]); a file of another layout version is refused with an
/// error naming it and the versions this reader knows.
pub fn read_batch(path: &Path) -> Result<(Batch, BatchMeta), IoError> {
    let rerr = |e: hdf5::Error| IoError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let file = hdf5::File::open(path).map_err(rerr)?;
    let version = if file
        .attr_names()
        .map_err(rerr)?
        .iter()
        .any(|a| a == "layout_version")
    {
        file.attr("layout_version")
            .and_then(|a| a.read_scalar::<u64>())
            .map_err(rerr)?
    } else {
        1
    };
    let bad = |what: String| IoError::Read {
        path: path.to_path_buf(),
        message: format!("not a rollout log of layout version {version}: {what}"),
    };
    if version != 1 && version != LAYOUT_VERSION {
        return Err(IoError::Read {
            path: path.to_path_buf(),
            message: format!(
                "rollout log layout version {version}; this marvel reads version {LAYOUT_VERSION} (ragged) and 1 (padded)"
            ),
        });
    }
    let ds = |name: &str| {
        file.dataset(name)
            .map_err(|e| bad(format!("dataset `{name}`: {e}")))
    };
    let str_attr = |name: &str| -> Result<String, IoError> {
        Ok(file
            .attr(name)
            .and_then(|a| a.read_scalar::<VarLenUnicode>())
            .map_err(|e| bad(format!("attribute `{name}`: {e}")))?
            .as_str()
            .to_string())
    };
    // Provenance the padded layout did not record reads as empty.
    let opt_str_attr = |name: &str| -> Result<String, IoError> {
        if version == 1 {
            Ok(String::new())
        } else {
            str_attr(name)
        }
    };
    let u64_attr = |name: &str| {
        file.attr(name)
            .and_then(|a| a.read_scalar::<u64>())
            .map_err(|e| bad(format!("attribute `{name}`: {e}")))
    };
    let to_bool = |v: Vec<u8>| v.into_iter().map(|b| b != 0).collect::<Vec<bool>>();
    let lengths: Vec<usize> = ds("lengths")?
        .read_raw::<u64>()
        .map_err(rerr)?
        .into_iter()
        .map(|l| l as usize)
        .collect();
    let n = lengths.len();
    let states_ds = ds("states")?;
    let obs_ds = ds("observations")?;
    let act_ds = ds("actions")?;
    let width = |d: &hdf5::Dataset, name: &str, axis: usize| -> Result<usize, IoError> {
        let shape = d.shape();
        if shape.len() != axis + 1 {
            return Err(bad(format!(
                "dataset `{name}` has shape {shape:?}, expected {} dimensions",
                axis + 1
            )));
        }
        Ok(shape[axis])
    };
    let (states, observations, actions, rewards, horizon, state_dim, obs_dim, act_dim);
    if version == 1 {
        let shape = states_ds.shape();
        if shape.len() != 3 || shape[1] == 0 || shape[0] != n {
            return Err(bad(format!(
                "dataset `states` has shape {shape:?}, expected [{n}, T+1, n]"
            )));
        }
        horizon = shape[1] - 1;
        state_dim = shape[2];
        obs_dim = width(&obs_ds, "observations", 2)?;
        act_dim = width(&act_ds, "actions", 2)?;
        states = states_ds.read_raw().map_err(rerr)?;
        observations = obs_ds.read_raw().map_err(rerr)?;
        actions = act_ds.read_raw().map_err(rerr)?;
        rewards = ds("rewards")?.read_raw().map_err(rerr)?;
    } else {
        horizon = u64_attr("horizon")? as usize;
        state_dim = width(&states_ds, "states", 1)?;
        obs_dim = width(&obs_ds, "observations", 1)?;
        act_dim = width(&act_ds, "actions", 1)?;
        let steps: usize = lengths.iter().sum();
        if let Some(l) = lengths.iter().find(|&&l| l > horizon) {
            return Err(bad(format!(
                "a rollout of {l} steps, past the horizon {horizon}"
            )));
        }
        let offsets = |name: &str, extra: u64| -> Result<(), IoError> {
            let v: Vec<u64> = ds(name)?.read_raw().map_err(rerr)?;
            let mut at = 0u64;
            let mut want = vec![0u64];
            for &l in &lengths {
                at += l as u64 + extra;
                want.push(at);
            }
            if v != want {
                return Err(bad(format!("dataset `{name}` does not match `lengths`")));
            }
            Ok(())
        };
        offsets("state_offsets", 1)?;
        offsets("step_offsets", 0)?;
        // Pads the back-to-back rows into `[N, stride, width]` arrays (zeros past each length).
        let pad = |d: &hdf5::Dataset, name: &str, stride: usize, w: usize, extra: usize| {
            let flat: Vec<f64> = d.read_raw().map_err(rerr)?;
            if flat.len() != (steps + extra * n) * w {
                return Err(bad(format!(
                    "dataset `{name}` has {} values, expected {}",
                    flat.len(),
                    (steps + extra * n) * w
                )));
            }
            let mut out = vec![0.0; n * stride * w];
            let mut at = 0;
            for (i, &l) in lengths.iter().enumerate() {
                let k = (l + extra) * w;
                out[i * stride * w..i * stride * w + k].copy_from_slice(&flat[at..at + k]);
                at += k;
            }
            Ok(out)
        };
        states = pad(&states_ds, "states", horizon + 1, state_dim, 1)?;
        observations = pad(&obs_ds, "observations", horizon + 1, obs_dim, 1)?;
        actions = pad(&act_ds, "actions", horizon, act_dim, 0)?;
        rewards = pad(&ds("rewards")?, "rewards", horizon, 1, 0)?;
    }
    let batch = Batch {
        task: str_attr("task")?,
        n,
        horizon,
        seed: u64_attr("seed")?,
        state_dim,
        obs_dim,
        act_dim,
        states,
        observations,
        actions,
        rewards,
        lengths,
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
        gym_id: opt_str_attr("gym_id")?,
        mjcf_file: opt_str_attr("mjcf_file")?,
        mjcf_sha256: opt_str_attr("mjcf_sha256")?,
        mujoco_version: opt_str_attr("mujoco_version")?,
        marvel_version: str_attr("marvel_version")?,
        flags: opt_str_attr("flags")?,
    };
    Ok((batch, meta))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three rollouts of lengths 4, 2 and 1 (horizon 4), zeros past each length as the sampler
    /// leaves them.
    fn small_batch() -> Batch {
        let (n, t, sd, od, ad) = (3, 4, 2, 3, 1);
        let lengths = vec![4, 2, 1];
        let f = |stride: usize, w: usize, extra: usize, k: f64| {
            let mut v = vec![0.0; n * stride * w];
            for (i, &l) in lengths.iter().enumerate() {
                for j in 0..(l + extra) * w {
                    v[i * stride * w + j] = (i * 100 + j) as f64 * k + 0.5;
                }
            }
            v
        };
        Batch {
            task: "hopper".into(),
            n,
            horizon: t,
            seed: 12345678901234,
            state_dim: sd,
            obs_dim: od,
            act_dim: ad,
            states: f(t + 1, sd, 1, 0.1),
            observations: f(t + 1, od, 1, -0.2),
            actions: f(t, ad, 0, 1e-3),
            rewards: f(t, 1, 0, 3.0),
            lengths: lengths.clone(),
            terminated: vec![false, true, false],
            diverged: vec![false, false, true],
        }
    }

    fn meta() -> BatchMeta {
        BatchMeta {
            policy_file: "p.json".into(),
            policy_sha256: crate::io::sha256_hex(b"{}"),
            state_coords: vec!["qpos rootz (height)".into(), "qvel thigh_joint".into()],
            gym_id: "Hopper-v2".into(),
            mjcf_file: "models/hopper.xml".into(),
            mjcf_sha256: crate::io::sha256_hex(b"<mujoco/>"),
            mujoco_version: "2.2.2".into(),
            marvel_version: "0.1.0".into(),
            flags: r#"{"n":3}"#.into(),
        }
    }

    fn str_list(ds: &hdf5::Dataset, name: &str) -> Vec<String> {
        ds.attr(name)
            .unwrap()
            .read_raw::<VarLenUnicode>()
            .unwrap()
            .iter()
            .map(|s| s.as_str().to_string())
            .collect()
    }

    #[test]
    fn a_ragged_batch_round_trips_exactly_with_its_attributes() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.h5");
        let b = small_batch();
        write_batch(AtomicOutput::new(&p).unwrap(), &b, &meta()).unwrap();
        let (b2, meta2) = read_batch(&p).unwrap();
        assert_eq!(b, b2);
        assert_eq!(meta(), meta2);
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "no temporary left"
        );
        let f = hdf5::File::open(&p).unwrap();
        // No padding: 7 steps, 7 + 3 states.
        assert_eq!(f.dataset("states").unwrap().shape(), vec![10, 2]);
        assert_eq!(f.dataset("actions").unwrap().shape(), vec![7, 1]);
        assert_eq!(f.dataset("rewards").unwrap().shape(), vec![7]);
        let so: Vec<u64> = f.dataset("state_offsets").unwrap().read_raw().unwrap();
        let to: Vec<u64> = f.dataset("step_offsets").unwrap().read_raw().unwrap();
        assert_eq!((so, to), (vec![0, 5, 8, 10], vec![0, 4, 6, 7]));
        let states = f.dataset("states").unwrap();
        assert_eq!(
            str_list(&states, "columns"),
            vec!["qpos rootz (height)", "qvel thigh_joint"]
        );
        assert_eq!(str_list(&states, "units"), vec!["m", "rad/s"]);
        assert_eq!(
            str_list(&f.dataset("actions").unwrap(), "columns"),
            vec!["actuator 0"]
        );
        let filters = states.filters();
        assert!(
            filters.contains(&hdf5::filters::Filter::Shuffle)
                && filters.contains(&hdf5::filters::Filter::Deflate(DEFLATE_LEVEL)),
            "{filters:?}"
        );
        assert!(states.chunk().is_some());
        let attr = |n: &str| {
            f.attr(n)
                .unwrap()
                .read_scalar::<VarLenUnicode>()
                .unwrap()
                .as_str()
                .to_string()
        };
        assert_eq!(attr("layout"), LAYOUT_NAME);
        assert_eq!(attr("mujoco_version"), "2.2.2");
        assert_eq!(attr("flags"), r#"{"n":3}"#);
        let version: u64 = f.attr("layout_version").unwrap().read_scalar().unwrap();
        assert_eq!(version, LAYOUT_VERSION);
    }

    #[test]
    fn chunks_made_here_read_back_bit_for_bit_through_hdf5s_filters() {
        // Several chunks per table, an edge chunk, low byte planes longer than one stored
        // block (1024 rows x 11 values x 6 planes > 65535 bytes), and values whose bytes are
        // anything: NaN, infinities, -0, subnormals, noise.
        let (n, t, sd, od, ad) = (3, 1500, 11, 4, 3);
        let lengths = vec![1500, 700, 1];
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut value = |k: usize| -> f64 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            match k % 97 {
                0 => f64::NAN,
                1 => f64::NEG_INFINITY,
                2 => -0.0,
                3 => f64::MIN_POSITIVE / 3.0,
                4 => f64::from_bits(x),
                _ => (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5,
            }
        };
        let mut padded =
            |stride: usize, w: usize| (0..n * stride * w).map(&mut value).collect::<Vec<f64>>();
        let b = Batch {
            task: "hopper".into(),
            n,
            horizon: t,
            seed: 7,
            state_dim: sd,
            obs_dim: od,
            act_dim: ad,
            states: padded(t + 1, sd),
            observations: padded(t + 1, od),
            actions: padded(t, ad),
            rewards: padded(t, 1),
            lengths: lengths.clone(),
            terminated: vec![false; n],
            diverged: vec![false; n],
        };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.h5");
        write_batch(AtomicOutput::new(&p).unwrap(), &b, &meta()).unwrap();
        let (r, _) = read_batch(&p).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for (i, &length) in lengths.iter().enumerate() {
            for k in 0..=length {
                assert_eq!(bits(r.state(i, k)), bits(b.state(i, k)), "state {i} {k}");
                assert_eq!(bits(r.observation(i, k)), bits(b.observation(i, k)));
            }
            for k in 0..length {
                assert_eq!(bits(r.action(i, k)), bits(b.action(i, k)), "action {i} {k}");
                assert_eq!(r.reward(i, k).to_bits(), b.reward(i, k).to_bits());
            }
        }
        let f = hdf5::File::open(&p).unwrap();
        assert_eq!(f.dataset("states").unwrap().num_chunks(), Some(3));
    }

    #[test]
    fn adler32_is_zlibs_checksum() {
        assert_eq!(adler32(b""), 1);
        assert_eq!(adler32(b"Wikipedia"), 0x11e6_0398);
        // Past one run of 5552 bytes, where the sums are reduced.
        let long: Vec<u8> = (0..20_000u32).map(|i| (i * 7 % 251) as u8).collect();
        let (mut a, mut b) = (1u64, 0u64);
        for &x in &long {
            a = (a + u64::from(x)) % 65521;
            b = (b + a) % 65521;
        }
        assert_eq!(adler32(&long), ((b << 16) | a) as u32);
    }

    #[test]
    fn a_batch_of_rollouts_without_steps_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("empty.h5");
        let mut b = small_batch();
        b.lengths = vec![0, 0, 0];
        for v in [
            &mut b.states,
            &mut b.observations,
            &mut b.actions,
            &mut b.rewards,
        ] {
            v.iter_mut().for_each(|x| *x = 0.0);
        }
        write_batch(AtomicOutput::new(&p).unwrap(), &b, &meta()).unwrap();
        assert_eq!(read_batch(&p).unwrap().0, b);
    }

    #[test]
    fn a_padded_log_is_still_read() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("padded.h5");
        let b = small_batch();
        write_batch_padded(AtomicOutput::new(&p).unwrap(), &b, &meta()).unwrap();
        let (b2, meta2) = read_batch(&p).unwrap();
        assert_eq!(b, b2);
        // The padded layout records no MJCF, MuJoCo or flags.
        assert_eq!(meta2.mjcf_sha256, "");
        assert_eq!(meta2.policy_sha256, meta().policy_sha256);
        assert_eq!(meta2.state_coords, meta().state_coords);
    }

    #[test]
    fn a_log_of_an_unknown_layout_version_is_refused_naming_file_and_versions() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("future.h5");
        write_batch(AtomicOutput::new(&p).unwrap(), &small_batch(), &meta()).unwrap();
        {
            let f = hdf5::File::open_rw(&p).unwrap();
            f.delete_attr("layout_version").unwrap();
            f.new_attr::<u64>()
                .shape(())
                .create("layout_version")
                .unwrap()
                .write_scalar(&9u64)
                .unwrap();
        }
        let e = read_batch(&p).unwrap_err().to_string();
        assert!(
            e.contains("future.h5") && e.contains("layout version 9") && e.contains("version 2"),
            "{e}"
        );
    }

    #[test]
    fn a_log_whose_offsets_disagree_with_its_lengths_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.h5");
        write_batch(AtomicOutput::new(&p).unwrap(), &small_batch(), &meta()).unwrap();
        {
            let f = hdf5::File::open_rw(&p).unwrap();
            f.unlink("lengths").unwrap();
            put_data(&f, "lengths", &[3], &[4u64, 1, 2], &p).unwrap();
        }
        let e = read_batch(&p).unwrap_err().to_string();
        assert!(e.contains("state_offsets") && e.contains("lengths"), "{e}");
    }

    #[test]
    fn units_follow_from_the_coordinate_names() {
        assert_eq!(unit_of("qpos rootz (height)"), "m");
        assert_eq!(unit_of("qvel rootx"), "m/s");
        assert_eq!(unit_of("qpos slider (cart x)"), "m");
        assert_eq!(unit_of("qpos rooty (torso angle)"), "rad");
        assert_eq!(unit_of("qvel r_wrist_flex"), "rad/s");
        assert_eq!(unit_of("fingertip - target y"), "m");
        assert_eq!(unit_of("something"), "");
    }
}
