//! `marvel accuracy BENCH`: how accurate a learned TVLG model is on the real environment
//! (paper Sec. 5.2); the measurement is [`crate::jobs::accuracy`]. Prints the inaccuracy
//! overall, per coordinate and per step with 95 % Clopper–Pearson intervals, or with `--json`
//! the summary as one JSON object.

use std::path::PathBuf;

use crate::jobs::accuracy::{self as job, clopper_pearson, AccuracyConfig, AccuracyCounts};
use crate::verify::tvlg::DEFAULT_COVERAGE;

/// Which linear-Gaussian controller closes the loop in the symbolic rollout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ControllerChoice {
    /// A time-varying linear-Gaussian fit of the actions the policy took in the fit rollouts
    /// (works for any policy, including ones that see gym observations).
    Fitted,
    /// The policy itself (must be `linear` over the verification state, no mean clip).
    Policy,
}

/// Which actions the model's `B_t` is regressed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FitActions {
    /// The actions the policy sampled (before MuJoCo clamps them to the control range): the
    /// same unclipped actions the symbolic rollout feeds the model with `--controller policy`.
    Sampled,
    /// The actions the environment applied (clipped to the control range), as the Marvel loop
    /// fits its models.
    Applied,
}

/// Measure a learned TVLG model's accuracy on fresh rollouts of the real environment.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// MuJoCo benchmark: an embedded name (hopper, reacher, pusher, thrower) or a TOML file.
    pub bench: String,
    /// Policy JSON file (default: Gaussian exploration around the action range's center,
    /// σ = 0.1 of the range).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// A saved TVLG model (JSON); without it one is fitted from `--fit-rollouts` rollouts.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Fresh rollouts to measure on.
    #[arg(long, value_parser = super::flags::at_least_one, default_value_t = 1000)]
    pub rollouts: usize,
    /// Rollouts to fit the model from (when no `--model` is given).
    #[arg(long, value_parser = super::flags::at_least_two, default_value_t = 50)]
    pub fit_rollouts: usize,
    /// Coverage n: each step's box is widened by n·sqrt(diag Ω_t).
    #[arg(long, value_parser = super::flags::non_negative, default_value_t = DEFAULT_COVERAGE)]
    pub coverage: f64,
    #[arg(long, value_enum, default_value_t = ControllerChoice::Fitted)]
    pub controller: ControllerChoice,
    /// Steps (default: the benchmark's horizon).
    #[arg(long, value_parser = super::flags::at_least_one)]
    pub horizon: Option<usize>,
    /// Seed of the fit rollouts; the fresh rollouts use seed + 1.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long, value_parser = super::flags::at_least_one)]
    pub threads: Option<usize>,
    /// HDF5 log (default: `accuracy-BENCH.h5`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write the model fitted here (JSON) to this file (not with --model).
    #[arg(long, conflicts_with = "model")]
    pub save_model: Option<PathBuf>,
    /// The actions the fit regresses on (when no `--model` is given).
    #[arg(long, value_enum, default_value_t = FitActions::Sampled)]
    pub fit_actions: FitActions,
    /// Strength of the fit's GMM prior (GPS's and VELM's 1): its pseudo-counts `m` and `n₀`
    /// scale with it. 0 fits every step by least squares plus the regulariser alone.
    #[arg(long, value_parser = super::flags::non_negative, default_value_t = 1.0, conflicts_with = "model")]
    pub prior_strength: f64,
    /// Clusters of the GMM prior at most (VELM's 20).
    #[arg(long, value_parser = super::flags::at_least_two, default_value_t = 20, conflicts_with = "model")]
    pub prior_clusters: usize,
    /// The regulariser added to the `[x, u]` block of each step's joint covariance (GPS's
    /// sig_reg; default: the benchmark's `[tvlg] fit_regularization`, 1e-6 unless it names one).
    #[arg(long, value_parser = super::flags::positive, conflicts_with = "model")]
    pub fit_regularization: Option<f64>,
    /// Keep each step's in-sample Σ_t: do not raise it to the covariance of the fit's
    /// leave-one-out errors.
    #[arg(long, conflicts_with = "model")]
    pub no_held_out_noise: bool,
    /// Do not scale each step's Σ_t by the degrees-of-freedom factor N_t/(N_t − p).
    #[arg(long, conflicts_with = "model")]
    pub no_dof_correction: bool,
    /// Print one JSON object (the counts with their 95 % intervals) instead of the report.
    #[arg(long)]
    pub json: bool,
}

impl From<ControllerChoice> for job::ControllerChoice {
    fn from(c: ControllerChoice) -> Self {
        match c {
            ControllerChoice::Fitted => job::ControllerChoice::Fitted,
            ControllerChoice::Policy => job::ControllerChoice::Policy,
        }
    }
}

impl From<FitActions> for job::FitActions {
    fn from(f: FitActions) -> Self {
        match f {
            FitActions::Sampled => job::FitActions::Sampled,
            FitActions::Applied => job::FitActions::Applied,
        }
    }
}

impl Args {
    /// The measurement these flags ask for.
    pub fn config(&self) -> AccuracyConfig {
        AccuracyConfig {
            bench: self.bench.clone(),
            policy: self.policy.clone(),
            model: self.model.clone(),
            rollouts: self.rollouts,
            fit_rollouts: self.fit_rollouts,
            coverage: self.coverage,
            controller: self.controller.into(),
            horizon: self.horizon,
            seed: self.seed,
            threads: self.threads.unwrap_or_else(super::default_threads),
            out: self.out.clone(),
            save_model: self.save_model.clone(),
            fit_actions: self.fit_actions.into(),
            fit: job::FitChoices {
                prior_strength: self.prior_strength,
                prior_clusters: self.prior_clusters,
                regularization: self.fit_regularization,
                held_out_noise: !self.no_held_out_noise,
                residual_dof_correction: !self.no_dof_correction,
            },
        }
    }
}

/// `k / n` as a percentage with its 95 % Clopper–Pearson interval.
pub fn percent_with_ci(k: u64, n: u64) -> String {
    let (lo, hi) = clopper_pearson(k, n, 0.95);
    let rate = if n == 0 { 0.0 } else { k as f64 / n as f64 };
    format!(
        "{:.3} % [{:.3}, {:.3}] ({k}/{n})",
        100.0 * rate,
        100.0 * lo,
        100.0 * hi
    )
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let r = job::run(&args.config(), &super::Bars::default())?;
    for w in &r.warnings {
        eprintln!("marvel: warning: {w}");
    }
    if args.json {
        super::print_json(&r)?;
        return Ok(());
    }
    println!(
        "{}: model from {} (horizon {}), symbolic rollout of {} steps at coverage n = {}; {} fresh rollouts",
        r.bench,
        r.model_file.as_ref().map_or_else(
            || format!("{} fit rollouts", r.fit_rollouts),
            |p| p.display().to_string()
        ),
        r.model_horizon,
        r.symbolic_steps,
        r.coverage,
        r.fresh_rollouts
    );
    let f = &r.fit;
    println!(
        "fit: prior {}, regularization {:e}, held-out Σ_t {}, degrees-of-freedom factor {}",
        f.prior.map_or_else(
            || "none".to_string(),
            |p| format!(
                "strength {} (at most {} clusters)",
                p.strength, p.max_clusters
            )
        ),
        f.regularization,
        if f.held_out_noise { "on" } else { "off" },
        if f.residual_dof_correction {
            "on"
        } else {
            "off"
        }
    );
    if let Some(n) = r.s0_from_resets {
        println!("S0: the hull of {n} seeded resets (an estimate)");
    }
    let width = if r.loop_sampled { 12 } else { 28 };
    print_counts(&r.counts, &r.coords, width);
    print_tightness(&r, width);
    if let Some(k) = r.unsafe_rollouts {
        println!(
            "unsafe rollouts (the real state leaves phi_safe within {} steps): {}",
            r.fresh_horizon,
            percent_with_ci(k as u64, r.fresh_rollouts as u64)
        );
    }
    match r.seconds_verifying {
        Some(v) => println!(
            "time: sampling {:.2} s, fitting {:.2} s, symbolic rollout {:.4} s",
            r.seconds_sampling, r.seconds_fitting, v
        ),
        None => println!(
            "time: sampling {:.2} s, fitting {:.2} s",
            r.seconds_sampling, r.seconds_fitting
        ),
    }
    println!("bounds hold {}", r.bounds_hold);
    if let Some(p) = &r.saved_model {
        println!("wrote {}", p.display());
    }
    println!("wrote {}", r.output);
    Ok(())
}

/// `x` with three decimals, or `–` for none.
fn ratio(x: Option<f64>) -> String {
    x.map_or_else(|| "–".into(), |x| format!("{x:.3}"))
}

/// Prints the tightness of the boxes overall and per coordinate.
fn print_tightness(r: &job::AccuracySummary, width: usize) {
    println!(
        "tightness (box width / real [0.1 %, 99.9 %] range; a well-fitted Gaussian model at n = 5 gives 1.62): median {}, 90th percentile {} over {} (step, coordinate) pairs",
        ratio(r.tightness.median),
        ratio(r.tightness.p90),
        r.tightness.pairs
    );
    if r.tightness_steps_too_few_states > 0 || r.tightness_degenerate_pairs > 0 {
        println!(
            "  left out: {} steps with fewer than {} real states, {} pairs whose real states do not spread",
            r.tightness_steps_too_few_states,
            job::tightness::MIN_STATES,
            r.tightness_degenerate_pairs
        );
    }
    println!("tightness per dimension (median, 90th percentile over steps):");
    for (j, c) in r.tightness_per_coordinate.iter().enumerate() {
        println!(
            "  {:>2} {:<width$} {} {}",
            j,
            c.coord,
            ratio(c.stats.median),
            ratio(c.stats.p90)
        );
    }
}

/// Prints the inaccuracy of `c` overall, per coordinate-sample, per dimension (`names`, padded
/// to `width`) and for the first 20 steps that have states outside their box.
pub fn print_counts<S: AsRef<str>>(c: &AccuracyCounts, names: &[S], width: usize) {
    println!(
        "inaccuracy (states with a coordinate outside its box): {}",
        percent_with_ci(c.states_outside, c.states)
    );
    let (k, n) = c.coordinate_rate();
    println!(
        "inaccuracy per coordinate-sample:                      {}",
        percent_with_ci(k, n)
    );
    println!("per dimension:");
    for (j, name) in names.iter().enumerate() {
        println!(
            "  {:>2} {:<width$} {}",
            j,
            name.as_ref(),
            percent_with_ci(c.per_dim_outside[j], c.states)
        );
    }
    let bad: Vec<usize> = (1..c.per_step_total.len())
        .filter(|&t| c.per_step_outside[t] > 0)
        .collect();
    println!(
        "per step: {} of {} steps have inaccurate states{}",
        bad.len(),
        c.per_step_total.len() - 1,
        if bad.is_empty() { "" } else { ":" }
    );
    for &t in bad.iter().take(20) {
        println!(
            "  step {:>4}: {}",
            t,
            percent_with_ci(c.per_step_outside[t], c.per_step_total[t])
        );
    }
    if bad.len() > 20 {
        println!(
            "  … {} more (all steps are in the HDF5 log)",
            bad.len() - 20
        );
    }
}
