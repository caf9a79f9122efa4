//! `marvel export onnx POLICY OUT`: write a policy (marvel's JSON, or an ONNX model marvel
//! reads) as an ONNX model for deployment (`docs/reference/onnx.md`). The model computes the
//! policy's mean action; in float64 (the default) it is exactly the verified policy, and
//! `marvel verify --policy OUT` gives the same verdict. The file is written to a temporary name
//! and renamed, so a reader never sees half a model.
//!
//! `marvel export minari LOG --dataset-id ID` and `marvel export d4rl LOG OUT`: a rollout log
//! as an offline-RL dataset (`docs/reference/datasets.md`, [`crate::rollout::dataset`]).

use std::path::{Path, PathBuf};

use crate::env::mujoco::load_task_model;
use crate::io::AtomicOutput;
use crate::rollout::dataset::minari::{self, Authorship, DatasetId};
use crate::rollout::dataset::{d4rl, Source};
use crate::rollout::hdf5_log::{read_batch, BatchMeta};
use crate::rollout::Batch;

use crate::policy::onnx::{self, Precision};
use crate::policy::Policy;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub format: Format,
}

#[derive(Debug, clap::Subcommand)]
pub enum Format {
    /// A policy as an ONNX model (Gemm layers with Tanh or Relu, Max/Min for the action clip).
    Onnx(OnnxArgs),
    /// A rollout log as a Minari dataset that `minari.load_dataset(ID)` reads.
    Minari(MinariArgs),
    /// A rollout log in D4RL's flat layout (observations, actions, rewards, terminals,
    /// timeouts, next_observations).
    D4rl(D4rlArgs),
}

#[derive(Debug, clap::Args)]
pub struct MinariArgs {
    /// The rollout log (`marvel rollout --out`).
    pub log: PathBuf,
    /// The dataset id, NAMESPACE/NAME-vN (e.g. marvel/hopper-random-v0).
    #[arg(long)]
    pub dataset_id: String,
    /// Minari's datasets root (default: $MINARI_DATASETS_PATH, else ~/.minari/datasets, where
    /// minari.load_dataset looks).
    #[arg(long)]
    pub root: Option<PathBuf>,
    /// Replace an existing dataset of the same id.
    #[arg(long)]
    pub force: bool,
    /// The dataset's author (Minari's `author`).
    #[arg(long)]
    pub author: Option<String>,
    /// The author's e-mail address (Minari's `author_email`).
    #[arg(long)]
    pub author_email: Option<String>,
    /// A link to the code that made the data (Minari's `code_permalink`).
    #[arg(long)]
    pub code_permalink: Option<String>,
    /// How the data was collected (Minari's `algorithm_name`; default: the policy file).
    #[arg(long)]
    pub algorithm_name: Option<String>,
    /// A description (default: task, gym id, MuJoCo version, seed and horizon).
    #[arg(long)]
    pub description: Option<String>,
}

#[derive(Debug, clap::Args)]
pub struct D4rlArgs {
    /// The rollout log (`marvel rollout --out`).
    pub log: PathBuf,
    /// The HDF5 file to write.
    pub out: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct OnnxArgs {
    /// The policy file (JSON, or ONNX).
    pub policy: PathBuf,
    /// The ONNX model to write.
    pub out: PathBuf,
    /// Store the weights as float32 (rounded) instead of float64. The rounded network is a
    /// different policy: verify the written file itself.
    #[arg(long)]
    pub float32: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.format {
        Format::Onnx(a) => run_onnx(a),
        Format::Minari(a) => run_minari(a),
        Format::D4rl(a) => run_d4rl(a),
    }
}

/// A rollout log read for export.
struct Log {
    batch: Batch,
    meta: BatchMeta,
    /// The action range of the task's model.
    action_range: Vec<(f64, f64)>,
    /// SHA-256 of the file's bytes.
    sha256: String,
}

impl Log {
    fn source<'a>(&'a self, path: &'a Path) -> Source<'a> {
        Source {
            batch: &self.batch,
            meta: &self.meta,
            log: path,
            log_sha256: self.sha256.clone(),
            action_range: self.action_range.clone(),
        }
    }
}

/// Reads a rollout log and the action range of its task's model (the model file the batch was
/// sampled with when the log names one that is still there, else the task's built-in model).
fn read_log(path: &Path) -> anyhow::Result<Log> {
    if !path.is_file() {
        anyhow::bail!(
            "{}: no such rollout log (write one with marvel rollout TASK --out FILE)",
            path.display()
        );
    }
    let sha256 =
        crate::io::sha256_file(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let (batch, meta) = read_batch(path)
        .map_err(|e| anyhow::anyhow!("{e} (expected a rollout log written by marvel rollout)"))?;
    let model = serde_json::from_str::<serde_json::Value>(&meta.flags)
        .ok()
        .and_then(|f| f.get("model").and_then(|m| m.as_str()).map(PathBuf::from))
        .filter(|p| p.is_file());
    let (_, model) = load_task_model(&batch.task, model.as_deref())
        .map_err(|e| anyhow::anyhow!("{}: attribute `task`: {e}", path.display()))?;
    let range = model.ctrl_range();
    anyhow::ensure!(
        range.len() == batch.act_dim,
        "{}: dataset `actions` has {} columns, the task's model {} actuators",
        path.display(),
        batch.act_dim,
        range.len()
    );
    Ok(Log {
        batch,
        meta,
        action_range: range,
        sha256,
    })
}

fn run_minari(args: MinariArgs) -> anyhow::Result<()> {
    let id: DatasetId = args
        .dataset_id
        .parse()
        .map_err(|e: String| anyhow::anyhow!("--dataset-id: {e}"))?;
    let root = match args.root {
        Some(r) => r,
        None => minari::default_root().map_err(anyhow::Error::msg)?,
    };
    let log = read_log(&args.log)?;
    let source = log.source(&args.log);
    let who = Authorship {
        author: args.author,
        author_email: args.author_email,
        code_permalink: args.code_permalink,
        algorithm_name: args.algorithm_name,
        description: args.description,
    };
    let w = minari::write(&source, &id, &root, args.force, &who)?;
    println!(
        "wrote Minari dataset {id} at {}: {} episodes, {} steps{}",
        w.dir.display(),
        w.episodes,
        w.steps,
        skipped_note(w.skipped)
    );
    if source.ignored_termination() {
        println!("note: the log was sampled with --ignore-termination: every episode is truncated");
    }
    Ok(())
}

fn run_d4rl(args: D4rlArgs) -> anyhow::Result<()> {
    let log = read_log(&args.log)?;
    let out = AtomicOutput::new(&args.out)?;
    let source = log.source(&args.log);
    let w = d4rl::write(&source, out)?;
    println!(
        "wrote {}: D4RL layout, {} episodes, {} transitions{}",
        args.out.display(),
        w.episodes,
        w.steps,
        skipped_note(w.skipped)
    );
    Ok(())
}

fn skipped_note(skipped: usize) -> String {
    if skipped == 0 {
        String::new()
    } else {
        format!(" ({skipped} rollouts that diverged at their first step left out)")
    }
}

fn run_onnx(args: OnnxArgs) -> anyhow::Result<()> {
    let policy = Policy::load(&args.policy)?;
    let precision = if args.float32 {
        Precision::Float
    } else {
        Precision::Double
    };
    onnx::save(&policy, &args.out, precision)?;
    println!(
        "wrote {}: ONNX model (IR version {}, opset {}), {}, {} -> {}, {} parameters",
        args.out.display(),
        onnx::IR_VERSION,
        onnx::OPSET_VERSION,
        if args.float32 { "float32" } else { "float64" },
        policy.obs_dim,
        policy.act_dim,
        policy.num_params()
    );
    if args.float32 {
        println!(
            "note: the weights are rounded to float32, so the model is not exactly the policy \
             of {}; verify the model itself: marvel verify BENCH --policy {}",
            args.policy.display(),
            args.out.display()
        );
    } else {
        println!("policy sha256 {}", policy.content_hash());
    }
    Ok(())
}
