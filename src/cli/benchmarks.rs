//! `marvel benchmarks`: the embedded benchmark files with their dimensions, horizon, policy
//! shape and description. Any of the names (or a path to a TOML file) is a `BENCH` argument.

use crate::benchmark::mujoco::{MujocoBenchmark, EMBEDDED_MUJOCO};
use crate::benchmark::{Benchmark, EMBEDDED};
use crate::learn::{PolicyShape, TrainingSpec};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Print this benchmark's file text instead of the list.
    pub show: Option<String>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(name) = args.show {
        match EMBEDDED_MUJOCO.iter().find(|(n, _)| *n == name) {
            Some((_, text)) => print!("{text}"),
            None => print!("{}", Benchmark::resolve(&name)?.source_text),
        }
        return Ok(());
    }
    println!(
        "{:<16} {:>4} {:>4} {:>4}  {:<8} {:<10} description",
        "name", "dim", "act", "T", "policy", "reach"
    );
    for (name, _) in EMBEDDED {
        let b = Benchmark::resolve(name)?;
        let policy = match TrainingSpec::of(&b)?.policy {
            PolicyShape::Linear => "linear".to_string(),
            PolicyShape::Mlp { hidden } => format!(
                "mlp {}",
                hidden
                    .iter()
                    .map(|h| h.to_string())
                    .collect::<Vec<_>>()
                    .join("x")
            ),
        };
        let reach = if b.reach_is_s0() {
            "S0 (ind.)"
        } else if b.reach.is_some() {
            "reach"
        } else {
            "-"
        };
        println!(
            "{:<16} {:>4} {:>4} {:>4}  {:<8} {:<10} {}",
            name,
            b.state_dim(),
            b.action_dim(),
            b.horizon,
            policy,
            reach,
            b.description
        );
    }
    // The MuJoCo benchmarks: dynamics unknown to the learner, a linear-Gaussian policy over the
    // verification state (the Marvel loop of `marvel train`).
    for (name, _) in EMBEDDED_MUJOCO {
        let b = MujocoBenchmark::resolve(name)?;
        println!(
            "{:<16} {:>4} {:>4} {:>4}  {:<8} {:<10} {}",
            name,
            b.task.verif_dim,
            b.task.act_dim,
            b.horizon,
            "linear",
            if b.reach.is_some() { "reach" } else { "-" },
            b.description
        );
    }
    Ok(())
}
