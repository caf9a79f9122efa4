//! Control policies: `Linear` (`a = K s + k`), `Mlp` (tanh/ReLU hidden layers, linear output) and
//! the two trivial policies `Zero` and `Uniform`, optionally made Gaussian by a state-independent
//! `log_std` (`a ~ N(mean(s), diag σ²)`, as in the paper's linear-Gaussian policies).
//!
//! Every policy has one JSON format (documented in `docs/reference/policy.md`):
//!
//! ```json
//! { "kind": "linear", "obs_dim": 2, "act_dim": 1,
//!   "gain": [[-1.0, -0.5]], "bias": [0.0], "log_std": [-1.0] }
//! { "kind": "mlp", "obs_dim": 2, "act_dim": 1,
//!   "layers": [ {"weight": [[0.1, 0.2], [0.3, 0.4]], "bias": [0, 0], "activation": "tanh"},
//!               {"weight": [[1.0, -1.0]], "bias": [0.0], "activation": "linear"} ],
//!   "action_low": [-1.0], "action_high": [1.0] }
//! { "kind": "zero", "obs_dim": 11, "act_dim": 3 }
//! { "kind": "uniform", "obs_dim": 11, "act_dim": 3, "action_low": [-1,-1,-1], "action_high": [1,1,1] }
//! ```
//!
//! Matrices are lists of rows. `log_std` (optional) turns the policy Gaussian; `action_low` /
//! `action_high` (optional for linear and mlp) clip the mean action, which is how an MLP's output is
//! kept inside the action bounds. `state_layout` (optional, a string) names the verification-state
//! layout a policy over a benchmark's verification state was trained for (the Marvel loop writes
//! it; `crate::benchmark::layout`); it is checked where such a policy is used with a benchmark.
//!
//! The parameters θ of a policy are one flat vector (`params` / `set_params`): for `Linear` the gain
//! row-major then the bias; for `Mlp` each layer's weight row-major then its bias, layer by layer.
//! `log_std` is not part of θ: it is exploration noise, handled by the learners.

pub mod abstract_forward;
pub mod onnx;

pub use abstract_forward::{PolicyDomain, PolicySaved};

use std::path::Path;

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::absint::{Activation, Layer};
use crate::linalg::{Matrix, Vector};

/// Errors from reading, checking or writing a policy file.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("{path}: cannot read policy file: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: line {line}, column {column}: not a valid policy file: {message}")]
    Json {
        path: String,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{path}: field `{field}`: {message}")]
    Shape {
        path: String,
        field: String,
        message: String,
    },
    #[error("{path}: cannot write policy file: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
    #[error(transparent)]
    Onnx(#[from] onnx::OnnxError),
    #[error("policy expects observations of dimension {expected}, but the task gives {found}")]
    ObsDim { expected: usize, found: usize },
    #[error("policy produces actions of dimension {expected}, but the task takes {found}")]
    ActDim { expected: usize, found: usize },
}

/// The deterministic part of a policy.
#[derive(Debug, Clone, PartialEq)]
pub enum PolicyKind {
    /// `a = K s + k`.
    Linear { gain: Matrix, bias: Vector },
    /// Dense layers applied in order.
    Mlp { layers: Vec<Layer> },
    /// Always the zero action.
    Zero,
    /// Uniformly random actions in `[low, high]` (ignores the state; no parameters).
    Uniform { low: Vector, high: Vector },
}

/// A policy: its deterministic mean, an optional mean clip and optional Gaussian exploration noise.
#[derive(Debug, Clone, PartialEq)]
pub struct Policy {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub kind: PolicyKind,
    /// Clip of the mean action to `[low, high]` (linear and mlp only).
    pub action_clip: Option<(Vector, Vector)>,
    /// Per-action log standard deviation; `None` means deterministic.
    pub log_std: Option<Vector>,
    /// The layout of the verification state the policy's input is, for a policy over a
    /// benchmark's verification state (a Marvel-loop policy: `crate::benchmark::layout`, e.g.
    /// `"thrower/2"`); `None` for a policy over gym's observation or a known-dynamics benchmark's
    /// state.
    pub state_layout: Option<String>,
}

impl Policy {
    /// A deterministic linear policy `a = K s + k`.
    pub fn linear(gain: Matrix, bias: Vector) -> Policy {
        Policy {
            obs_dim: gain.ncols(),
            act_dim: gain.nrows(),
            kind: PolicyKind::Linear { gain, bias },
            action_clip: None,
            log_std: None,
            state_layout: None,
        }
    }

    /// A deterministic MLP policy. The layers must chain (checked by [`Policy::validate`]).
    pub fn mlp(layers: Vec<Layer>) -> Policy {
        let obs_dim = layers.first().map_or(0, |l| l.weight.ncols());
        let act_dim = layers.last().map_or(0, |l| l.weight.nrows());
        Policy {
            obs_dim,
            act_dim,
            kind: PolicyKind::Mlp { layers },
            action_clip: None,
            log_std: None,
            state_layout: None,
        }
    }

    /// The zero policy.
    pub fn zero(obs_dim: usize, act_dim: usize) -> Policy {
        Policy {
            obs_dim,
            act_dim,
            kind: PolicyKind::Zero,
            action_clip: None,
            log_std: None,
            state_layout: None,
        }
    }

    /// Reads and checks a policy file: marvel's JSON, or an ONNX model (by the extension
    /// `.onnx` or by its content, [`onnx::is_onnx`]). Every command that takes a policy reads it
    /// here. Errors name the file and the line and column (JSON syntax), the field (shape) or
    /// the node and its operator (ONNX), and what was expected.
    pub fn load(path: &Path) -> Result<Policy, PolicyError> {
        if onnx::is_onnx(path, &[]) {
            return onnx::load(path);
        }
        let name = path.display().to_string();
        let read_error = |source| PolicyError::Read {
            path: name.clone(),
            source,
        };
        let bytes = crate::io::input::read_bytes(path, crate::io::input::POLICY_FILE)
            .map_err(read_error)?;
        if onnx::is_onnx(path, &bytes) {
            if bytes.len() as u64 > onnx::ONNX_FILE.limit {
                return Err(read_error(std::io::Error::other(format!(
                    "the file is {} bytes, larger than the limit of {} bytes for an {}",
                    bytes.len(),
                    onnx::ONNX_FILE.limit,
                    onnx::ONNX_FILE.what
                ))));
            }
            return onnx::policy_from_bytes(&bytes, &name);
        }
        let text = String::from_utf8(bytes).map_err(|e| {
            read_error(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!(
                    "the policy file is neither JSON nor an ONNX model: not UTF-8 text \
                     (invalid byte at offset {})",
                    e.utf8_error().valid_up_to()
                ),
            ))
        })?;
        Policy::from_json_str(&text, &name)
    }

    /// Parses and checks a policy from JSON text; `source` names it in error messages.
    pub fn from_json_str(text: &str, source: &str) -> Result<Policy, PolicyError> {
        let file: PolicyFile = serde_json::from_str(text).map_err(|e| PolicyError::Json {
            path: source.to_string(),
            line: e.line(),
            column: e.column(),
            message: strip_position(&e.to_string()),
        })?;
        file.into_policy(source)
    }

    /// The JSON text of this policy (the format of the module docs).
    /// Hex SHA-256 of [`Policy::to_json_string`]: identifies the parameters (certificates and
    /// fitted models record it, so a result can be tied to the policy it is about).
    pub fn content_hash(&self) -> String {
        crate::io::sha256_hex(self.to_json_string().as_bytes())
    }

    pub fn to_json_string(&self) -> String {
        let file = PolicyFile::from_policy(self);
        // Serializing plain numbers and strings cannot fail.
        serde_json::to_string_pretty(&file).unwrap_or_default()
    }

    /// Writes the policy to `path` through [`crate::io::AtomicOutput`], so a reader never sees
    /// half a policy.
    pub fn save(&self, path: &Path) -> Result<(), PolicyError> {
        crate::io::write_file(path, (self.to_json_string() + "\n").as_bytes()).map_err(|e| {
            PolicyError::Write {
                path: path.display().to_string(),
                source: std::io::Error::other(e.message().to_string()),
            }
        })
    }

    /// Checks that the policy fits a task with these observation and action dimensions.
    pub fn check_dims(&self, obs_dim: usize, act_dim: usize) -> Result<(), PolicyError> {
        if self.obs_dim != obs_dim {
            return Err(PolicyError::ObsDim {
                expected: self.obs_dim,
                found: obs_dim,
            });
        }
        if self.act_dim != act_dim {
            return Err(PolicyError::ActDim {
                expected: self.act_dim,
                found: act_dim,
            });
        }
        Ok(())
    }

    /// Checks internal consistency (layer chaining, vector lengths, finite numbers).
    pub fn validate(&self, source: &str) -> Result<(), PolicyError> {
        let bad = |field: &str, message: String| PolicyError::Shape {
            path: source.to_string(),
            field: field.to_string(),
            message,
        };
        if self.obs_dim == 0 || self.act_dim == 0 {
            return Err(bad("obs_dim", "dimensions must be positive".into()));
        }
        match &self.kind {
            PolicyKind::Linear { gain, bias } => {
                if gain.nrows() != self.act_dim || gain.ncols() != self.obs_dim {
                    return Err(bad(
                        "gain",
                        format!(
                            "expected {} rows of {} numbers (act_dim x obs_dim), found {}x{}",
                            self.act_dim,
                            self.obs_dim,
                            gain.nrows(),
                            gain.ncols()
                        ),
                    ));
                }
                check_len(bias, self.act_dim, "bias", source)?;
                check_finite(gain.as_slice(), "gain", source)?;
                check_finite(bias.as_slice(), "bias", source)?;
            }
            PolicyKind::Mlp { layers } => {
                if layers.is_empty() {
                    return Err(bad("layers", "expected at least one layer".into()));
                }
                let mut width = self.obs_dim;
                for (i, layer) in layers.iter().enumerate() {
                    let field = format!("layers[{i}].weight");
                    if layer.weight.ncols() != width {
                        return Err(bad(
                            &field,
                            format!(
                                "expected rows of {width} numbers (the previous width), found {}",
                                layer.weight.ncols()
                            ),
                        ));
                    }
                    check_finite(layer.weight.as_slice(), &field, source)?;
                    let bias_field = format!("layers[{i}].bias");
                    check_len(&layer.bias, layer.weight.nrows(), &bias_field, source)?;
                    check_finite(layer.bias.as_slice(), &bias_field, source)?;
                    width = layer.weight.nrows();
                }
                if width != self.act_dim {
                    return Err(bad(
                        "layers",
                        format!(
                            "the last layer has {width} outputs but act_dim is {}",
                            self.act_dim
                        ),
                    ));
                }
            }
            PolicyKind::Zero => {}
            PolicyKind::Uniform { low, high } => {
                check_len(low, self.act_dim, "action_low", source)?;
                check_len(high, self.act_dim, "action_high", source)?;
                check_bounds(low, high, source)?;
            }
        }
        if let Some((low, high)) = &self.action_clip {
            check_len(low, self.act_dim, "action_low", source)?;
            check_len(high, self.act_dim, "action_high", source)?;
            check_bounds(low, high, source)?;
        }
        if let Some(log_std) = &self.log_std {
            check_len(log_std, self.act_dim, "log_std", source)?;
            check_finite(log_std.as_slice(), "log_std", source)?;
        }
        Ok(())
    }

    /// The deterministic action (the Gaussian's mean) at `state`, written into `action`.
    /// `Uniform` has no mean in this sense; its mean action is the box center.
    pub fn mean_action(&self, state: &[f64], action: &mut [f64]) {
        debug_assert_eq!(state.len(), self.obs_dim);
        debug_assert_eq!(action.len(), self.act_dim);
        match &self.kind {
            PolicyKind::Linear { gain, bias } => {
                for (i, a) in action.iter_mut().enumerate() {
                    let mut sum = bias[i];
                    for (j, s) in state.iter().enumerate() {
                        sum += gain[(i, j)] * s;
                    }
                    *a = sum;
                }
            }
            PolicyKind::Mlp { layers } => {
                let mut x: Vec<f64> = state.to_vec();
                for layer in layers {
                    let mut y = vec![0.0; layer.weight.nrows()];
                    for (i, yi) in y.iter_mut().enumerate() {
                        let mut sum = layer.bias[i];
                        for (j, xj) in x.iter().enumerate() {
                            sum += layer.weight[(i, j)] * xj;
                        }
                        *yi = layer.activation.apply(sum);
                    }
                    x = y;
                }
                action.copy_from_slice(&x);
            }
            PolicyKind::Zero => action.iter_mut().for_each(|a| *a = 0.0),
            PolicyKind::Uniform { low, high } => {
                for (i, a) in action.iter_mut().enumerate() {
                    *a = 0.5 * (low[i] + high[i]);
                }
            }
        }
        if let Some((low, high)) = &self.action_clip {
            for (i, a) in action.iter_mut().enumerate() {
                *a = a.clamp(low[i], high[i]);
            }
        }
    }

    /// Samples an action at `state`: the mean plus Gaussian noise when `log_std` is set, or a
    /// uniform draw for `Uniform`. All randomness comes from `rng`, so a seeded `rng` gives a
    /// reproducible action.
    pub fn sample_action<R: Rng + ?Sized>(&self, state: &[f64], rng: &mut R, action: &mut [f64]) {
        if let PolicyKind::Uniform { low, high } = &self.kind {
            for (i, a) in action.iter_mut().enumerate() {
                let u: f64 = rng.gen();
                *a = low[i] + u * (high[i] - low[i]);
            }
            return;
        }
        self.mean_action(state, action);
        if let Some(log_std) = &self.log_std {
            for (i, a) in action.iter_mut().enumerate() {
                let z: f64 = StandardNormal.sample(rng);
                *a += log_std[i].exp() * z;
            }
        }
    }

    /// Number of parameters θ.
    pub fn num_params(&self) -> usize {
        match &self.kind {
            PolicyKind::Linear { gain, bias } => gain.len() + bias.len(),
            PolicyKind::Mlp { layers } => {
                layers.iter().map(|l| l.weight.len() + l.bias.len()).sum()
            }
            PolicyKind::Zero | PolicyKind::Uniform { .. } => 0,
        }
    }

    /// The parameters θ as one flat vector (order in the module docs).
    pub fn params(&self) -> Vector {
        let mut out = Vec::with_capacity(self.num_params());
        let push_matrix = |m: &Matrix, out: &mut Vec<f64>| {
            for i in 0..m.nrows() {
                for j in 0..m.ncols() {
                    out.push(m[(i, j)]);
                }
            }
        };
        match &self.kind {
            PolicyKind::Linear { gain, bias } => {
                push_matrix(gain, &mut out);
                out.extend(bias.iter());
            }
            PolicyKind::Mlp { layers } => {
                for l in layers {
                    push_matrix(&l.weight, &mut out);
                    out.extend(l.bias.iter());
                }
            }
            PolicyKind::Zero | PolicyKind::Uniform { .. } => {}
        }
        Vector::from_vec(out)
    }

    /// Replaces the parameters θ. Panics if `theta.len() != self.num_params()` (a programming
    /// error, never user input: θ always comes from `params` of the same policy).
    pub fn set_params(&mut self, theta: &[f64]) {
        assert_eq!(theta.len(), self.num_params(), "parameter vector length");
        let mut it = theta.iter().copied();
        let fill_matrix = |m: &mut Matrix, it: &mut dyn Iterator<Item = f64>| {
            for i in 0..m.nrows() {
                for j in 0..m.ncols() {
                    m[(i, j)] = it.next().unwrap_or(0.0);
                }
            }
        };
        match &mut self.kind {
            PolicyKind::Linear { gain, bias } => {
                fill_matrix(gain, &mut it);
                bias.iter_mut().for_each(|b| *b = it.next().unwrap_or(0.0));
            }
            PolicyKind::Mlp { layers } => {
                for l in layers {
                    fill_matrix(&mut l.weight, &mut it);
                    l.bias
                        .iter_mut()
                        .for_each(|b| *b = it.next().unwrap_or(0.0));
                }
            }
            PolicyKind::Zero | PolicyKind::Uniform { .. } => {}
        }
    }
}

/// serde_json appends " at line L column C"; the error already carries both as fields.
fn strip_position(message: &str) -> String {
    match message.rfind(" at line ") {
        Some(i) => message[..i].to_string(),
        None => message.to_string(),
    }
}

fn check_len(v: &Vector, expected: usize, field: &str, source: &str) -> Result<(), PolicyError> {
    if v.len() != expected {
        return Err(PolicyError::Shape {
            path: source.to_string(),
            field: field.to_string(),
            message: format!("expected {expected} numbers, found {}", v.len()),
        });
    }
    Ok(())
}

fn check_finite(values: &[f64], field: &str, source: &str) -> Result<(), PolicyError> {
    if values.iter().any(|v| !v.is_finite()) {
        return Err(PolicyError::Shape {
            path: source.to_string(),
            field: field.to_string(),
            message: "expected finite numbers".into(),
        });
    }
    Ok(())
}

fn check_bounds(low: &Vector, high: &Vector, source: &str) -> Result<(), PolicyError> {
    check_finite(low.as_slice(), "action_low", source)?;
    check_finite(high.as_slice(), "action_high", source)?;
    if let Some(i) = (0..low.len()).find(|&i| low[i] > high[i]) {
        return Err(PolicyError::Shape {
            path: source.to_string(),
            field: "action_low".into(),
            message: format!(
                "action_low[{i}] = {} exceeds action_high[{i}] = {}",
                low[i], high[i]
            ),
        });
    }
    Ok(())
}

/// The on-disk form of a policy (serde mirror of [`Policy`]).
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PolicyFile {
    kind: KindTag,
    obs_dim: usize,
    act_dim: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    gain: Option<Vec<Vec<f64>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    bias: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    layers: Option<Vec<LayerFile>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    action_low: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    action_high: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    log_std: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    state_layout: Option<String>,
}

#[derive(Serialize, Deserialize, Clone, Copy)]
#[serde(rename_all = "lowercase")]
enum KindTag {
    Linear,
    Mlp,
    Zero,
    Uniform,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LayerFile {
    weight: Vec<Vec<f64>>,
    bias: Vec<f64>,
    activation: Activation,
}

fn rows_to_matrix(rows: &[Vec<f64>], field: &str, source: &str) -> Result<Matrix, PolicyError> {
    let ncols = rows.first().map_or(0, |r| r.len());
    if let Some(i) = rows.iter().position(|r| r.len() != ncols) {
        return Err(PolicyError::Shape {
            path: source.to_string(),
            field: format!("{field}[{i}]"),
            message: format!(
                "expected {ncols} numbers like row 0, found {}",
                rows[i].len()
            ),
        });
    }
    Ok(Matrix::from_fn(rows.len(), ncols, |i, j| rows[i][j]))
}

fn matrix_to_rows(m: &Matrix) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

impl PolicyFile {
    fn into_policy(self, source: &str) -> Result<Policy, PolicyError> {
        let missing = |field: &str, kind: &str| PolicyError::Shape {
            path: source.to_string(),
            field: field.to_string(),
            message: format!("required for kind \"{kind}\""),
        };
        let unexpected = |field: &str, kind: &str| PolicyError::Shape {
            path: source.to_string(),
            field: field.to_string(),
            message: format!("not allowed for kind \"{kind}\""),
        };
        let clip = match (self.action_low, self.action_high) {
            (Some(l), Some(h)) => Some((Vector::from_vec(l), Vector::from_vec(h))),
            (None, None) => None,
            (Some(_), None) => return Err(missing("action_high", "with action_low")),
            (None, Some(_)) => return Err(missing("action_low", "with action_high")),
        };
        let (kind, action_clip) = match self.kind {
            KindTag::Linear => {
                if self.layers.is_some() {
                    return Err(unexpected("layers", "linear"));
                }
                let gain = self.gain.ok_or_else(|| missing("gain", "linear"))?;
                let bias = self.bias.ok_or_else(|| missing("bias", "linear"))?;
                let gain = rows_to_matrix(&gain, "gain", source)?;
                (
                    PolicyKind::Linear {
                        gain,
                        bias: Vector::from_vec(bias),
                    },
                    clip,
                )
            }
            KindTag::Mlp => {
                if self.gain.is_some() {
                    return Err(unexpected("gain", "mlp"));
                }
                if self.bias.is_some() {
                    return Err(unexpected("bias", "mlp"));
                }
                let layers = self.layers.ok_or_else(|| missing("layers", "mlp"))?;
                let layers = layers
                    .into_iter()
                    .enumerate()
                    .map(|(i, l)| {
                        Ok(Layer {
                            weight: rows_to_matrix(
                                &l.weight,
                                &format!("layers[{i}].weight"),
                                source,
                            )?,
                            bias: Vector::from_vec(l.bias),
                            activation: l.activation,
                        })
                    })
                    .collect::<Result<Vec<_>, PolicyError>>()?;
                (PolicyKind::Mlp { layers }, clip)
            }
            KindTag::Zero => {
                for (present, field) in [
                    (self.gain.is_some(), "gain"),
                    (self.bias.is_some(), "bias"),
                    (self.layers.is_some(), "layers"),
                ] {
                    if present {
                        return Err(unexpected(field, "zero"));
                    }
                }
                (PolicyKind::Zero, clip)
            }
            KindTag::Uniform => {
                let (low, high) = clip.ok_or_else(|| missing("action_low", "uniform"))?;
                (PolicyKind::Uniform { low, high }, None)
            }
        };
        let policy = Policy {
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            kind,
            action_clip,
            log_std: self.log_std.map(Vector::from_vec),
            state_layout: self.state_layout,
        };
        policy.validate(source)?;
        Ok(policy)
    }

    fn from_policy(p: &Policy) -> PolicyFile {
        let mut file = PolicyFile {
            kind: KindTag::Zero,
            obs_dim: p.obs_dim,
            act_dim: p.act_dim,
            gain: None,
            bias: None,
            layers: None,
            action_low: p.action_clip.as_ref().map(|(l, _)| l.as_slice().to_vec()),
            action_high: p.action_clip.as_ref().map(|(_, h)| h.as_slice().to_vec()),
            log_std: p.log_std.as_ref().map(|v| v.as_slice().to_vec()),
            state_layout: p.state_layout.clone(),
        };
        match &p.kind {
            PolicyKind::Linear { gain, bias } => {
                file.kind = KindTag::Linear;
                file.gain = Some(matrix_to_rows(gain));
                file.bias = Some(bias.as_slice().to_vec());
            }
            PolicyKind::Mlp { layers } => {
                file.kind = KindTag::Mlp;
                file.layers = Some(
                    layers
                        .iter()
                        .map(|l| LayerFile {
                            weight: matrix_to_rows(&l.weight),
                            bias: l.bias.as_slice().to_vec(),
                            activation: l.activation,
                        })
                        .collect(),
                );
            }
            PolicyKind::Zero => file.kind = KindTag::Zero,
            PolicyKind::Uniform { low, high } => {
                file.kind = KindTag::Uniform;
                file.action_low = Some(low.as_slice().to_vec());
                file.action_high = Some(high.as_slice().to_vec());
            }
        }
        file
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn mlp_json() -> &'static str {
        r#"{ "kind": "mlp", "obs_dim": 2, "act_dim": 1,
             "layers": [ {"weight": [[0.1, 0.2], [0.3, 0.4]], "bias": [0, 0], "activation": "tanh"},
                         {"weight": [[1.0, -1.0]], "bias": [0.5], "activation": "linear"} ],
             "action_low": [-1.0], "action_high": [1.0] }"#
    }

    #[test]
    fn linear_policy_computes_gain_times_state_plus_bias() {
        let text =
            r#"{"kind":"linear","obs_dim":2,"act_dim":1,"gain":[[-1.0,-0.5]],"bias":[0.25]}"#;
        let p = Policy::from_json_str(text, "p.json").unwrap();
        let mut a = [0.0];
        p.mean_action(&[2.0, 4.0], &mut a);
        assert_eq!(a[0], -2.0 - 2.0 + 0.25);
    }

    #[test]
    fn mlp_policy_applies_layers_and_clips_the_mean() {
        let p = Policy::from_json_str(mlp_json(), "p.json").unwrap();
        let mut a = [0.0];
        p.mean_action(&[1.0, 1.0], &mut a);
        let expected = (0.3f64).tanh() - (0.7f64).tanh() + 0.5;
        assert!((a[0] - expected).abs() < 1e-15);
        p.mean_action(&[100.0, -100.0], &mut a);
        assert!(a[0] <= 1.0 && a[0] >= -1.0);
    }

    #[test]
    fn json_round_trip_keeps_every_field() {
        let mut p = Policy::from_json_str(mlp_json(), "p.json").unwrap();
        p.log_std = Some(Vector::from_vec(vec![-0.5]));
        let q = Policy::from_json_str(&p.to_json_string(), "q.json").unwrap();
        assert_eq!(p, q);
    }

    #[test]
    fn flat_parameters_round_trip_and_change_the_action() {
        let mut p = Policy::from_json_str(mlp_json(), "p.json").unwrap();
        let theta = p.params();
        assert_eq!(theta.len(), p.num_params());
        assert_eq!(theta.len(), 4 + 2 + 2 + 1);
        let mut shifted = theta.clone();
        shifted[8] += 0.25; // the output bias
        p.set_params(shifted.as_slice());
        let mut a = [0.0];
        p.mean_action(&[0.0, 0.0], &mut a);
        assert!((a[0] - 0.75).abs() < 1e-15);
        assert_eq!(p.params(), shifted);
    }

    #[test]
    fn gaussian_sampling_is_reproducible_from_the_seed_and_centred_on_the_mean() {
        let text = r#"{"kind":"linear","obs_dim":1,"act_dim":1,"gain":[[2.0]],"bias":[1.0],"log_std":[-1.0]}"#;
        let p = Policy::from_json_str(text, "p.json").unwrap();
        let draw = |seed| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            (0..2000)
                .map(|_| {
                    let mut a = [0.0];
                    p.sample_action(&[1.0], &mut rng, &mut a);
                    a[0]
                })
                .collect::<Vec<_>>()
        };
        let xs = draw(7);
        assert_eq!(xs, draw(7));
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!((mean - 3.0).abs() < 0.03, "mean {mean}");
        assert!(
            (var.sqrt() - (-1.0f64).exp()).abs() < 0.02,
            "std {}",
            var.sqrt()
        );
    }

    #[test]
    fn wrong_shapes_and_syntax_are_reported_with_field_or_position() {
        let cases = [
            (
                r#"{"kind":"linear","obs_dim":2,"act_dim":1,"gain":[[1.0]],"bias":[0]}"#,
                "field `gain`",
            ),
            (
                r#"{"kind":"linear","obs_dim":1,"act_dim":1,"gain":[[1.0]],"bias":[0,1]}"#,
                "field `bias`",
            ),
            (
                r#"{"kind":"linear","obs_dim":1,"act_dim":1,"gain":[[1.0]]}"#,
                "field `bias`",
            ),
            (
                r#"{"kind":"mlp","obs_dim":2,"act_dim":1,"layers":[{"weight":[[1.0]],"bias":[0],"activation":"tanh"}]}"#,
                "layers[0].weight",
            ),
            (
                r#"{"kind":"zero","obs_dim":1,"act_dim":1,"extra":3}"#,
                "unknown field",
            ),
            ("{\n \"kind\": \"linear\",\n oops }", "line 3"),
            (
                r#"{"kind":"quadratic","obs_dim":1,"act_dim":1}"#,
                "unknown variant",
            ),
        ];
        for (text, expected) in cases {
            let err = Policy::from_json_str(text, "bad.json")
                .unwrap_err()
                .to_string();
            assert!(err.starts_with("bad.json"), "{err}");
            assert!(err.contains(expected), "{err} should mention {expected}");
        }
    }

    #[test]
    fn save_writes_the_file_atomically_and_load_reads_it_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("policy.json");
        let p = Policy::linear(
            Matrix::from_row_slice(1, 2, &[1.0, 2.0]),
            Vector::from_vec(vec![3.0]),
        );
        p.save(&path).unwrap();
        assert_eq!(Policy::load(&path).unwrap(), p);
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1, "no temporary file is left behind");
        assert!(p.save(&dir.path().join("missing/policy.json")).is_err());
    }
}
