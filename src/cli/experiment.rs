//! `marvel experiment accuracy`: the model-accuracy experiment of paper Sec. 5.2 for Hopper,
//! Reacher, Pusher and Thrower (50 rollouts per fit, 1000 fresh rollouts), written as a Markdown
//! table next to the paper's numbers, plus one HDF5 log per task.

use std::io::Write;
use std::path::PathBuf;

use crate::io::AtomicOutput;

use super::accuracy::{
    measure, percent_with_ci, Args as AccuracyArgs, ControllerChoice, FitActions,
};

/// The paper's inaccuracy percentages (Sec. 5.2).
pub const PAPER_INACCURACY: &[(&str, f64)] = &[
    ("hopper", 0.37),
    ("reacher", 0.0),
    ("pusher", 1.17),
    ("thrower", 0.007),
];

/// Experiments that reproduce a paper result.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(Debug, clap::Subcommand)]
pub enum What {
    /// Model accuracy on Hopper, Reacher, Pusher, Thrower (Sec. 5.2).
    Accuracy(ExperimentAccuracyArgs),
    /// Table 1 and ACC (Sec. 5.1): Marvel against the NPG baseline, next to the paper's numbers.
    Table1(super::experiment_table1::Args),
    /// Unknown dynamics (Sec. 2, 5.2): the Marvel loop against the NPG baseline, both curves.
    Unknown(super::experiment_unknown::Args),
}

#[derive(Debug, clap::Args)]
pub struct ExperimentAccuracyArgs {
    /// Directory for accuracy.md and the per-task HDF5 logs (created if missing).
    #[arg(long, default_value = "results/accuracy")]
    pub out_dir: PathBuf,
    /// A directory with `<task>.json` policies; tasks without one use the exploration policy.
    #[arg(long)]
    pub policy_dir: Option<PathBuf>,
    #[arg(long, value_parser = super::flags::at_least_one, default_value_t = 1000)]
    pub rollouts: usize,
    #[arg(long, value_parser = super::flags::at_least_two, default_value_t = 50)]
    pub fit_rollouts: usize,
    #[arg(long, value_parser = super::flags::non_negative, default_value_t = crate::verify::tvlg::DEFAULT_COVERAGE)]
    pub coverage: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, value_parser = super::flags::at_least_one)]
    pub threads: Option<usize>,
    /// Only these tasks (comma-separated).
    #[arg(long, value_delimiter = ',')]
    pub tasks: Option<Vec<String>>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.what {
        What::Accuracy(a) => accuracy(a),
        What::Table1(a) => super::experiment_table1::run(a),
        What::Unknown(a) => super::experiment_unknown::run(a),
    }
}

fn accuracy(a: ExperimentAccuracyArgs) -> anyhow::Result<()> {
    std::fs::create_dir_all(&a.out_dir)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", a.out_dir.display()))?;
    let table_path = a.out_dir.join("accuracy.md");
    let table_out = AtomicOutput::new(&table_path)?;
    let mut rows = Vec::new();
    for (task, paper) in PAPER_INACCURACY {
        if let Some(only) = &a.tasks {
            if !only.iter().any(|t| t == task) {
                continue;
            }
        }
        let policy = a
            .policy_dir
            .as_ref()
            .map(|d| d.join(format!("{task}.json")))
            .filter(|p| p.is_file());
        let h5 = a.out_dir.join(format!("{task}.h5"));
        let args = AccuracyArgs {
            bench: task.to_string(),
            policy,
            model: None,
            rollouts: a.rollouts,
            fit_rollouts: a.fit_rollouts,
            coverage: a.coverage,
            controller: ControllerChoice::Fitted,
            horizon: None,
            seed: a.seed,
            threads: a.threads,
            out: Some(h5.clone()),
            save_model: Some(a.out_dir.join(format!("{task}-model.json"))),
            fit_actions: FitActions::Sampled,
        };
        eprintln!(
            "{task}: fitting from {} rollouts, measuring on {}",
            a.fit_rollouts, a.rollouts
        );
        let out = AtomicOutput::new(&h5)?;
        let r = measure(&args)?;
        let c = &r.counts;
        let (k, n) = c.coordinate_rate();
        crate::accuracy::write_log(
            out,
            &r.fresh,
            &r.rollout,
            c,
            &crate::accuracy::AccuracyMeta {
                benchmark: r.bench.name.clone(),
                policy_file: r.policy_file.clone(),
                model_file: "(fitted in this run)".into(),
                state_coords: r
                    .bench
                    .task
                    .verif_coords
                    .iter()
                    .map(|s| s.to_string())
                    .collect(),
                fit_rollouts: a.fit_rollouts,
            },
        )?;
        let row = format!(
            "| {} | {} | {} | {} | {} | {} | {} | {:.3} % |",
            task,
            r.bench.task.verif_dim,
            r.rollout.boxes.len() - 1,
            c.states,
            percent_with_ci(c.states_outside, c.states),
            percent_with_ci(k, n),
            r.policy_file,
            paper
        );
        println!("{row}");
        rows.push(row);
    }
    let mut text = String::new();
    text.push_str(&format!(
        "Model accuracy (paper Sec. 5.2): TVLG with GMM prior fitted from {} rollouts, measured on {} fresh rollouts, coverage n = {}, seed {}.\n\
         Inaccuracy = share of real states (steps 1..T) outside the interval concretization of the TVLG symbolic rollout, with 95 % Clopper–Pearson intervals.\n\
         Bounds hold {}.\n\n",
        a.fit_rollouts,
        a.rollouts,
        a.coverage,
        a.seed,
        crate::verify::tvlg::semantics(a.coverage)
    ));
    text.push_str("| task | dim | steps | states checked | inaccuracy (states) | inaccuracy (coordinates) | policy | paper |\n");
    text.push_str("|---|---|---|---|---|---|---|---|\n");
    for r in &rows {
        text.push_str(r);
        text.push('\n');
    }
    let mut f = std::fs::File::create(table_out.temp_path())
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", table_path.display()))?;
    f.write_all(text.as_bytes())
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", table_path.display()))?;
    drop(f);
    table_out.commit()?;
    println!("wrote {}", table_path.display());
    Ok(())
}
