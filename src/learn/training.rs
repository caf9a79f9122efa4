//! The `[training]` table of a benchmark file: the policy shape, the shaped reward that both the
//! NPG baseline and Marvel's reward steps optimise, and the learners' settings.
//!
//! ```toml
//! [training]
//! policy = "mlp"            # or "linear"
//! hidden = [4, 4]           # tanh hidden layers of the MLP (paper Sec. 5.1: 4 x 4)
//! init = "random"           # or "zero" (output layer 0), or "lqr": a linear policy starts
//!                           # from the LQR gain of the
//!                           # dynamics linearized at S0's center (plus the seeded random gain);
//!                           # an MLP starts as that gain through one tanh channel per action
//!                           # (learn::policy_init::embed_linear)
//! # reward r(s, u, s') = alive - sum_i q_i |s'_i - c_i| - sum_j r_j |u_j|
//! #                      - safety_weight * L(s', phi_safe) - unsafe_penalty * [s' violates phi_safe]
//! alive = 0.0
//! state_weights = [1.0, 1.0]
//! target = [0.0, 0.0]
//! action_weights = [0.0]
//! safety_weight = 10.0
//! unsafe_penalty = 100.0
//! terminate_unsafe = true   # an episode ends when it leaves phi_safe (as in VRL)
//! learning_rate = 0.1       # Marvel's Adam step on the abstract loss
//! margin = 0.02             # tightening of the training specification (learn::cegis)
//! max_parts = 64            # cap on the partition of S0
//! patience = 10             # iterations without 1 % improvement before refining
//! output_scale = 1.0        # factor on Adam's step for the output layer (a = c * f(s))
//! normalise_atoms = false   # train on each atom's violation relative to its width
//! log_loss = false          # descend the mean over parts of ln(1 + L_i)
//! # horizon_start = 25      # horizon curriculum: train on the safety of the first 25 steps,
//! #                         # double when that loss is 0, up to the benchmark's horizon
//! # restart_every = 500     # re-draw the random initialisation after 500 unverified steps
//! adam_beta1 = 0.9          # Adam's decay of the gradient's mean (momentum)
//! adam_beta2 = 0.999        # Adam's decay of the gradient's second moment
//! ```
//!
//! A `[training.random]` table (fields `learning_rate`, `margin`, `max_parts`, `patience`,
//! `output_scale`, `normalise_atoms`, `log_loss`, `horizon_start`, `restart_every`,
//! `adam_beta1`, `adam_beta2`) replaces those settings for a run that starts
//! from `init = "random"`, whether the file or `marvel train --init random` chose it: a benchmark
//! whose default is the LQR start keeps the settings of both routes.
//!
//! Every field is optional; the defaults are the ones above (`state_weights` 1 and `target` 0 per
//! state variable, `action_weights` 0). The reward is shaped with a penalty for leaving φ_safe, as
//! the paper does for both methods (Sec. 5): the concrete safety loss of Def. 4.5 measures how far.

use serde::{Deserialize, Serialize};

use crate::benchmark::Benchmark;
use crate::numbers;

/// Widest hidden layer of a trained MLP: the abstract transformers hold `width × width`
/// matrices per layer and part, so a width of 10^6 would need terabytes.
pub const MAX_HIDDEN_WIDTH: usize = 4096;
/// Most hidden layers of a trained MLP.
pub const MAX_HIDDEN_LAYERS: usize = 16;
/// Largest cap on the partition of S0 (each part holds its own abstract rollout).
pub const MAX_PARTS: usize = 1_000_000;

/// The policy architecture trained on a benchmark.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PolicyShape {
    /// `a = K s + k`.
    Linear,
    /// tanh hidden layers of these widths, then a linear output layer.
    Mlp { hidden: Vec<usize> },
}

/// Where a learner's policy starts. The variants' doc comments are `marvel train --help`'s text;
/// the code is [`crate::learn::policy_init::initial_policy`] (random, zero),
/// [`crate::learn::policy_init::lqr_policy`] and [`crate::learn::policy_init::embed_linear`]
/// (lqr).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum PolicyInit {
    /// mjrl's random initialisation of the benchmark's policy class, drawn from the seed.
    Random,
    /// The zero controller: the random initialisation with the output layer (a linear policy's
    /// gain and bias) set to 0, so every action starts at 0 and only the hidden layers depend on
    /// the seed.
    Zero,
    /// The LQR gain of the dynamics linearized at S0's center: a linear policy gets it plus the
    /// seeded random gain, an MLP gets it through one tanh channel per action beside its seeded
    /// random units.
    Lqr,
}

/// The shaped reward of a benchmark.
#[derive(Debug, Clone, PartialEq)]
pub struct RewardSpec {
    pub alive: f64,
    pub state_weights: Vec<f64>,
    pub target: Vec<f64>,
    pub action_weights: Vec<f64>,
    pub safety_weight: f64,
    pub unsafe_penalty: f64,
    pub terminate_unsafe: bool,
}

/// Everything `[training]` says, with defaults filled in.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingSpec {
    pub policy: PolicyShape,
    pub init: PolicyInit,
    pub reward: RewardSpec,
    pub learning_rate: f64,
    pub margin: f64,
    pub max_parts: usize,
    pub patience: usize,
    /// Factor on Adam's step for the output layer's parameters (all of a linear policy's):
    /// training `a = c · f_φ(s)` with `θ_out = c · φ_out`, since Adam's step does not depend on
    /// the gradient's scale (1: off).
    pub output_scale: f64,
    /// Train on φ_safe and φ_reach with every atom divided by its slack at S0's center
    /// ([`crate::learn::cegis::normalise_atoms`]; the sets are unchanged, the loss is counted in
    /// units of each constraint's width).
    pub normalise_atoms: bool,
    /// Descend the mean of `ln(1 + L_i)` over the parts ([`crate::learn::cegis::log_part_weight`]).
    pub log_loss: bool,
    /// The horizon curriculum's first training horizon ([`crate::learn::cegis::CegisState`]'s
    /// `curriculum`; `None`: off).
    pub horizon_start: Option<usize>,
    /// Gradient steps without a verified policy after which the policy is re-drawn from the
    /// random initialisation ([`crate::learn::cegis::restart`]; `None`: never).
    pub restart_every: Option<usize>,
    /// Adam's `(β₁, β₂)` ([`crate::learn::cegis::CegisConfig`]'s `adam_betas`; default
    /// `(0.9, 0.999)`), each in `[0, 1)`.
    pub adam_betas: (f64, f64),
    /// The `[training.random]` table: learner settings that replace the ones above when the
    /// policy starts from `init = "random"` (chosen by the file or by `--init`), so that one file
    /// carries the settings of both routes ([`TrainingSpec::for_init`]).
    pub random: RouteSettings,
}

/// Learner settings of one route (`[training.random]`); `None`: the `[training]` value.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RouteSettings {
    pub learning_rate: Option<f64>,
    pub margin: Option<f64>,
    pub max_parts: Option<usize>,
    pub patience: Option<usize>,
    pub output_scale: Option<f64>,
    pub normalise_atoms: Option<bool>,
    pub log_loss: Option<bool>,
    pub horizon_start: Option<usize>,
    pub restart_every: Option<usize>,
    pub adam_beta1: Option<f64>,
    pub adam_beta2: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RouteFile {
    learning_rate: Option<f64>,
    margin: Option<f64>,
    max_parts: Option<usize>,
    patience: Option<usize>,
    output_scale: Option<f64>,
    normalise_atoms: Option<bool>,
    log_loss: Option<bool>,
    horizon_start: Option<usize>,
    restart_every: Option<usize>,
    adam_beta1: Option<f64>,
    adam_beta2: Option<f64>,
}

/// Checks a route's settings; `err(field, message)` names the field.
fn route_settings(
    f: RouteFile,
    err: &dyn Fn(&str, String) -> TrainingError,
) -> Result<RouteSettings, TrainingError> {
    let learning_rate = match f.learning_rate {
        None => None,
        Some(x) => Some(numbers::positive(x).map_err(|m| err("learning_rate", m))?),
    };
    let margin = match f.margin {
        None => None,
        Some(x) => Some(numbers::non_negative(x).map_err(|m| err("margin", m))?),
    };
    let max_parts = match f.max_parts {
        None => None,
        Some(p) => {
            let p = numbers::at_least(p, 1).map_err(|m| err("max_parts", m))?;
            if p > MAX_PARTS {
                return Err(err("max_parts", format!("expected at most {MAX_PARTS}")));
            }
            Some(p)
        }
    };
    let patience = match f.patience {
        None => None,
        Some(p) => Some(numbers::at_least(p, 1).map_err(|m| err("patience", m))?),
    };
    let output_scale = match f.output_scale {
        None => None,
        Some(x) => Some(numbers::positive(x).map_err(|m| err("output_scale", m))?),
    };
    let horizon_start = match f.horizon_start {
        None => None,
        Some(h) => Some(numbers::at_least(h, 1).map_err(|m| err("horizon_start", m))?),
    };
    let restart_every = match f.restart_every {
        None => None,
        Some(n) => Some(numbers::at_least(n, 1).map_err(|m| err("restart_every", m))?),
    };
    let beta = |b: Option<f64>, field: &str| match b {
        Some(x) if !(0.0..1.0).contains(&x) => Err(err(
            field,
            format!("expected a number in [0, 1), found {x}"),
        )),
        b => Ok(b),
    };
    let adam_beta1 = beta(f.adam_beta1, "adam_beta1")?;
    let adam_beta2 = beta(f.adam_beta2, "adam_beta2")?;
    Ok(RouteSettings {
        learning_rate,
        margin,
        max_parts,
        patience,
        output_scale,
        normalise_atoms: f.normalise_atoms,
        log_loss: f.log_loss,
        horizon_start,
        restart_every,
        adam_beta1,
        adam_beta2,
    })
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct TrainingFile {
    policy: Option<String>,
    hidden: Option<Vec<usize>>,
    init: Option<String>,
    alive: Option<f64>,
    state_weights: Option<Vec<f64>>,
    target: Option<Vec<f64>>,
    action_weights: Option<Vec<f64>>,
    safety_weight: Option<f64>,
    unsafe_penalty: Option<f64>,
    terminate_unsafe: Option<bool>,
    learning_rate: Option<f64>,
    margin: Option<f64>,
    max_parts: Option<usize>,
    patience: Option<usize>,
    output_scale: Option<f64>,
    normalise_atoms: Option<bool>,
    log_loss: Option<bool>,
    horizon_start: Option<usize>,
    restart_every: Option<usize>,
    adam_beta1: Option<f64>,
    adam_beta2: Option<f64>,
    random: Option<RouteFile>,
}

/// A `[training]` error, naming the benchmark and the field.
#[derive(Debug, thiserror::Error)]
#[error("benchmark {benchmark}: field `training.{field}`: {message}")]
pub struct TrainingError {
    pub benchmark: String,
    pub field: String,
    pub message: String,
}

impl PolicyInit {
    /// The name used in benchmark files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            PolicyInit::Random => "random",
            PolicyInit::Zero => "zero",
            PolicyInit::Lqr => "lqr",
        }
    }
}

impl TrainingSpec {
    /// Reads the `[training]` table the benchmark's file was parsed into (the file is not read
    /// again).
    pub fn of(benchmark: &Benchmark) -> Result<TrainingSpec, TrainingError> {
        let err = |field: &str, message: String| TrainingError {
            benchmark: benchmark.name.clone(),
            field: field.to_string(),
            message,
        };
        let mut t: TrainingFile = match &benchmark.training {
            Some(table) => table
                .clone()
                .try_into()
                .map_err(|e: toml::de::Error| err("*", e.message().to_string()))?,
            None => TrainingFile::default(),
        };
        let (n, m) = (benchmark.state_dim(), benchmark.action_dim());
        let policy = match t.policy.as_deref().unwrap_or("mlp") {
            "linear" => {
                if t.hidden.is_some() {
                    return Err(err("hidden", "a linear policy has no hidden layers".into()));
                }
                PolicyShape::Linear
            }
            "mlp" => {
                let hidden = t.hidden.clone().unwrap_or_else(|| vec![4, 4]);
                if hidden.is_empty() || hidden.contains(&0) {
                    return Err(err(
                        "hidden",
                        "expected positive layer widths, e.g. [4, 4]".into(),
                    ));
                }
                if hidden.len() > MAX_HIDDEN_LAYERS || hidden.iter().any(|&w| w > MAX_HIDDEN_WIDTH)
                {
                    return Err(err(
                        "hidden",
                        format!(
                            "expected at most {MAX_HIDDEN_LAYERS} layers of at most \
                             {MAX_HIDDEN_WIDTH} units"
                        ),
                    ));
                }
                PolicyShape::Mlp { hidden }
            }
            other => {
                return Err(err(
                    "policy",
                    format!("expected \"linear\" or \"mlp\", found \"{other}\""),
                ))
            }
        };
        let vector = |v: &Option<Vec<f64>>, len: usize, default: f64, field: &str| match v {
            None => Ok(vec![default; len]),
            Some(v) if v.len() != len => Err(err(
                field,
                format!("expected {len} numbers, found {}", v.len()),
            )),
            Some(v) if v.iter().any(|x| !x.is_finite()) => {
                Err(err(field, "expected finite numbers".into()))
            }
            Some(v) => Ok(v.clone()),
        };
        let nonneg = |v: Option<f64>, default: f64, field: &str| match v {
            None => Ok(default),
            Some(x) => numbers::non_negative(x).map_err(|m| err(field, m)),
        };
        let reward = RewardSpec {
            alive: match t.alive {
                Some(a) if !a.is_finite() => {
                    return Err(err("alive", "expected a finite number".into()))
                }
                a => a.unwrap_or(0.0),
            },
            state_weights: vector(&t.state_weights, n, 1.0, "state_weights")?,
            target: vector(&t.target, n, 0.0, "target")?,
            action_weights: vector(&t.action_weights, m, 0.0, "action_weights")?,
            safety_weight: nonneg(t.safety_weight, 10.0, "safety_weight")?,
            unsafe_penalty: nonneg(t.unsafe_penalty, 100.0, "unsafe_penalty")?,
            terminate_unsafe: t.terminate_unsafe.unwrap_or(true),
        };
        let random = route_settings(t.random.take().unwrap_or_default(), &|field, message| {
            err(&format!("random.{field}"), message)
        })?;
        let main = route_settings(
            RouteFile {
                learning_rate: t.learning_rate,
                margin: t.margin,
                max_parts: t.max_parts,
                patience: t.patience,
                output_scale: t.output_scale,
                normalise_atoms: t.normalise_atoms,
                log_loss: t.log_loss,
                horizon_start: t.horizon_start,
                restart_every: t.restart_every,
                adam_beta1: t.adam_beta1,
                adam_beta2: t.adam_beta2,
            },
            &err,
        )?;
        let init = match t.init.as_deref().unwrap_or("random") {
            "random" => PolicyInit::Random,
            "zero" => PolicyInit::Zero,
            "lqr" => match &policy {
                PolicyShape::Mlp { hidden } if hidden.iter().any(|&w| w < m) => {
                    return Err(err(
                        "init",
                        format!("\"lqr\" with an MLP needs at least {m} unit(s) per hidden layer (one per action)"),
                    ))
                }
                _ => PolicyInit::Lqr,
            },
            other => {
                return Err(err(
                    "init",
                    format!("expected \"random\", \"zero\" or \"lqr\", found \"{other}\""),
                ))
            }
        };
        Ok(TrainingSpec {
            policy,
            init,
            reward,
            learning_rate: main.learning_rate.unwrap_or(0.1),
            margin: main.margin.unwrap_or(0.02),
            max_parts: main.max_parts.unwrap_or(64),
            patience: main.patience.unwrap_or(10),
            output_scale: main.output_scale.unwrap_or(1.0),
            normalise_atoms: main.normalise_atoms.unwrap_or(false),
            log_loss: main.log_loss.unwrap_or(false),
            horizon_start: main.horizon_start,
            restart_every: main.restart_every,
            adam_betas: (
                main.adam_beta1
                    .unwrap_or(crate::learn::cegis::DEFAULT_ADAM_BETAS.0),
                main.adam_beta2
                    .unwrap_or(crate::learn::cegis::DEFAULT_ADAM_BETAS.1),
            ),
            random,
        })
    }

    /// The spec of a run whose policy starts from `init` (`None`: the file's `init`): that
    /// `init`, and for `random` the `[training.random]` settings in place of `[training]`'s.
    pub fn for_init(&self, init: Option<PolicyInit>) -> TrainingSpec {
        let mut spec = self.clone();
        spec.init = init.unwrap_or(self.init);
        if spec.init == PolicyInit::Random {
            let r = &self.random;
            spec.learning_rate = r.learning_rate.unwrap_or(spec.learning_rate);
            spec.margin = r.margin.unwrap_or(spec.margin);
            spec.max_parts = r.max_parts.unwrap_or(spec.max_parts);
            spec.patience = r.patience.unwrap_or(spec.patience);
            spec.output_scale = r.output_scale.unwrap_or(spec.output_scale);
            spec.normalise_atoms = r.normalise_atoms.unwrap_or(spec.normalise_atoms);
            spec.log_loss = r.log_loss.unwrap_or(spec.log_loss);
            spec.horizon_start = r.horizon_start.or(spec.horizon_start);
            spec.restart_every = r.restart_every.or(spec.restart_every);
            spec.adam_betas = (
                r.adam_beta1.unwrap_or(spec.adam_betas.0),
                r.adam_beta2.unwrap_or(spec.adam_betas.1),
            );
        }
        spec
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = r#"
name = "di"
variables = ["x", "v"]
actions = ["u"]
horizon = 10
s0 = "-0.1 <= x <= 0.1 && -0.1 <= v <= 0.1"
safe = "-1 <= x <= 1"
[dynamics]
A = [[1, 0.1], [0, 1]]
B = [[0], [0.1]]
"#;

    #[test]
    fn a_file_without_training_gets_the_defaults() {
        let b = Benchmark::parse(BASE, "di.toml").unwrap();
        let t = TrainingSpec::of(&b).unwrap();
        assert_eq!(t.policy, PolicyShape::Mlp { hidden: vec![4, 4] });
        assert_eq!(t.reward.state_weights, vec![1.0, 1.0]);
        assert_eq!(t.reward.action_weights, vec![0.0]);
        assert_eq!(t.max_parts, 64);
    }

    #[test]
    fn policy_and_partition_sizes_beyond_their_limits_are_refused() {
        for (field, line, message) in [
            (
                "hidden",
                format!("hidden = [4, {}]", MAX_HIDDEN_WIDTH + 1),
                "expected at most 16 layers of at most 4096 units",
            ),
            (
                "hidden",
                format!("hidden = {:?}", vec![4; MAX_HIDDEN_LAYERS + 1]),
                "expected at most 16 layers of at most 4096 units",
            ),
            (
                "max_parts",
                format!("max_parts = {}", MAX_PARTS + 1),
                "expected at most 1000000",
            ),
        ] {
            let text = format!("{BASE}\n[training]\npolicy = \"mlp\"\n{line}\n");
            let b = Benchmark::parse(&text, "di.toml").unwrap();
            let e = TrainingSpec::of(&b).unwrap_err().to_string();
            assert!(
                e.contains(&format!("training.{field}`: {message}")),
                "{line}: {e}"
            );
        }
    }

    #[test]
    fn bad_training_fields_are_named() {
        let text = format!("{BASE}\n[training]\npolicy = \"rnn\"\n");
        let b = Benchmark::parse(&text, "di.toml").unwrap();
        let e = TrainingSpec::of(&b).unwrap_err().to_string();
        assert!(
            e.contains("field `training.policy`: expected \"linear\" or \"mlp\""),
            "{e}"
        );
        let text = format!("{BASE}\n[training]\nstate_weights = [1.0]\n");
        let b = Benchmark::parse(&text, "di.toml").unwrap();
        let e = TrainingSpec::of(&b).unwrap_err().to_string();
        assert!(
            e.contains("training.state_weights`: expected 2 numbers, found 1"),
            "{e}"
        );
        let two_actions = BASE
            .replace("actions = [\"u\"]", "actions = [\"u\", \"w\"]")
            .replace("B = [[0], [0.1]]", "B = [[0, 0.1], [0.1, 0]]");
        let text = format!("{two_actions}\n[training]\nhidden = [1, 4]\ninit = \"lqr\"\n");
        let b = Benchmark::parse(&text, "di.toml").unwrap();
        let e = TrainingSpec::of(&b).unwrap_err().to_string();
        assert!(
            e.contains(
                "training.init`: \"lqr\" with an MLP needs at least 2 unit(s) per hidden layer"
            ),
            "{e}"
        );
        let text = format!("{BASE}\n[training]\nlearning_rat = 0.1\n");
        let b = Benchmark::parse(&text, "di.toml").unwrap();
        assert!(TrainingSpec::of(&b)
            .unwrap_err()
            .to_string()
            .contains("learning_rat"));
    }

    #[test]
    fn every_embedded_benchmark_has_a_valid_training_table() {
        for (name, _) in crate::benchmark::EMBEDDED {
            let b = Benchmark::resolve(name).unwrap();
            TrainingSpec::of(&b).unwrap_or_else(|e| panic!("{e}"));
        }
        let acc = Benchmark::resolve("acc").unwrap();
        assert_eq!(TrainingSpec::of(&acc).unwrap().policy, PolicyShape::Linear);
    }

    #[test]
    fn the_random_table_replaces_the_learner_settings_only_for_a_random_start() {
        let text = format!(
            "{BASE}\n[training]\ninit = \"lqr\"\nlearning_rate = 0.001\n\
             [training.random]\nlearning_rate = 0.03\noutput_scale = 15.0\nlog_loss = true\n\
             normalise_atoms = true\n"
        );
        let b = Benchmark::parse(&text, "di.toml").unwrap();
        let t = TrainingSpec::of(&b).unwrap();
        for spec in [t.for_init(None), t.for_init(Some(PolicyInit::Lqr))] {
            assert_eq!(spec.init, PolicyInit::Lqr);
            assert_eq!(spec.learning_rate, 0.001);
            assert_eq!(spec.output_scale, 1.0);
            assert!(!spec.log_loss && !spec.normalise_atoms);
        }
        let r = t.for_init(Some(PolicyInit::Random));
        assert_eq!(r.init, PolicyInit::Random);
        assert_eq!(r.learning_rate, 0.03);
        assert_eq!(r.output_scale, 15.0);
        assert!(r.log_loss && r.normalise_atoms);
        // Settings the table leaves out keep the [training] value.
        assert_eq!(r.patience, t.patience);
        let z = t.for_init(Some(PolicyInit::Zero));
        assert_eq!(z.learning_rate, 0.001);
    }

    #[test]
    fn bad_fields_of_the_random_table_are_named() {
        for (line, message) in [
            ("learning_rate = -1.0", "training.random.learning_rate`"),
            ("output_scale = 0.0", "training.random.output_scale`"),
            ("max_parts = 0", "training.random.max_parts`"),
            ("horizon_start = 0", "training.random.horizon_start`"),
            ("restart_every = 0", "training.random.restart_every`"),
            (
                "adam_beta1 = 1.0",
                "training.random.adam_beta1`: expected a number in [0, 1)",
            ),
            (
                "adam_beta2 = -0.1",
                "training.random.adam_beta2`: expected a number in [0, 1)",
            ),
            ("init = \"lqr\"", "unknown field `init`"),
        ] {
            let text = format!("{BASE}\n[training]\n[training.random]\n{line}\n");
            let b = Benchmark::parse(&text, "di.toml").unwrap();
            let e = TrainingSpec::of(&b).unwrap_err().to_string();
            assert!(e.contains(message), "{line}: {e}");
        }
    }

    #[test]
    fn the_curriculum_and_restarts_are_off_unless_a_table_sets_them() {
        let b = Benchmark::parse(BASE, "di.toml").unwrap();
        let t = TrainingSpec::of(&b)
            .unwrap()
            .for_init(Some(PolicyInit::Random));
        assert_eq!((t.horizon_start, t.restart_every), (None, None));
        let text = format!(
            "{BASE}\n[training]\ninit = \"lqr\"\n[training.random]\nhorizon_start = 4\nrestart_every = 300\n"
        );
        let b = Benchmark::parse(&text, "di.toml").unwrap();
        let t = TrainingSpec::of(&b).unwrap();
        assert_eq!((t.horizon_start, t.restart_every), (None, None));
        let r = t.for_init(Some(PolicyInit::Random));
        assert_eq!((r.horizon_start, r.restart_every), (Some(4), Some(300)));
    }

    #[test]
    fn adams_betas_default_to_adams_and_the_random_table_may_replace_them() {
        let b = Benchmark::parse(BASE, "di.toml").unwrap();
        let t = TrainingSpec::of(&b).unwrap();
        assert_eq!(t.adam_betas, (0.9, 0.999));
        assert_eq!(
            t.for_init(Some(PolicyInit::Random)).adam_betas,
            (0.9, 0.999)
        );
        let text = format!(
            "{BASE}\n[training]\ninit = \"lqr\"\nadam_beta2 = 0.99\n[training.random]\nadam_beta1 = 0.5\n"
        );
        let b = Benchmark::parse(&text, "di.toml").unwrap();
        let t = TrainingSpec::of(&b).unwrap();
        assert_eq!(t.for_init(None).adam_betas, (0.9, 0.99));
        assert_eq!(t.for_init(Some(PolicyInit::Random)).adam_betas, (0.5, 0.99));
    }
}
