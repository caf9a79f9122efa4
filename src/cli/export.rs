//! `marvel export onnx POLICY OUT`: write a policy (marvel's JSON, or an ONNX model marvel
//! reads) as an ONNX model for deployment (`docs/reference/onnx.md`). The model computes the
//! policy's mean action; in float64 (the default) it is exactly the verified policy, and
//! `marvel verify --policy OUT` gives the same verdict. The file is written to a temporary name
//! and renamed, so a reader never sees half a model.

use std::path::PathBuf;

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
