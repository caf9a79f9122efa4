//! ONNX graph → [`Policy`]: the graph must be one chain from the observation input to the
//! action output, each node taking the previous node's output and otherwise only constants
//! (initializers or `Constant` nodes). Affine nodes (`Gemm`, `MatMul`, `Add`, `Sub`, `Mul`,
//! `Div`) are composed into one pending affine map; an activation (`Tanh`, `Relu`, `Sigmoid`)
//! closes it into a layer `act(W x + b)`; a trailing `Clip` / `Max` / `Min` becomes the policy's
//! action clip. So observation normalisation folds into the first layer and action scaling into
//! the last, and the policy marvel verifies is the graph's function in exact arithmetic.
//!
//! `Sigmoid` is represented through the identity `σ(z) = (1 + tanh(z / 2)) / 2`: the layer
//! becomes `tanh((W / 2) x + b / 2)` and the affine `0.5 y + 0.5` joins the next pending map.
//! Halving is exact in binary floating point, so the tanh layer sees the same pre-activations
//! up to the factor 2; the abstract domains then use their tanh transformers.

use std::collections::HashMap;

use super::proto::{self, ModelProto, NodeProto, TensorProto};
use super::{OnnxError, MAX_TENSOR_ELEMENTS};
use crate::absint::{Activation, Layer};
use crate::linalg::{Matrix, Vector};
use crate::policy::{Policy, PolicyError, PolicyKind};

/// A decoded constant: its shape and its values in row-major order.
struct Constant {
    dims: Vec<usize>,
    values: Vec<f64>,
}

/// The lower and upper bounds of the action clip, each once given.
type ClipBounds = (Option<Vec<f64>>, Option<Vec<f64>>);
/// An action clip `[low, high]`.
type ActionClip = (Vec<f64>, Vec<f64>);

/// Where the chain is: building layers, or in the final clip of the action.
struct Chain {
    layers: Vec<Layer>,
    /// The affine map applied since the last activation (`None`: the identity).
    pending: Option<(Matrix, Vector)>,
    /// Width of the current value.
    width: usize,
    /// Rank of the current value (1 or 2: `[n]` or `[batch, n]`).
    rank: usize,
    /// Once a clip node is seen: the lower and upper bounds so far.
    clip: Option<ClipBounds>,
}

/// Builds the policy an ONNX model computes; `path` names the file in errors.
pub fn policy_from_model(model: &ModelProto, path: &str) -> Result<Policy, PolicyError> {
    let model_err = |message: String| OnnxError::Model {
        path: path.to_string(),
        message,
    };
    let opset = model
        .opset_import
        .iter()
        .find(|o| o.domain.is_empty() || o.domain == "ai.onnx")
        .map(|o| o.version)
        .ok_or_else(|| {
            model_err("the model imports no version of the default ONNX operator set".into())
        })?;
    if opset < 7 {
        return Err(model_err(format!(
            "operator set version {opset}: expected 7 or later (Gemm's broadcasting of opset 7)"
        ))
        .into());
    }
    let graph = model
        .graph
        .as_ref()
        .ok_or_else(|| model_err("the model has no graph".into()))?;
    if !graph.sparse_initializer.is_empty() {
        return Err(model_err("sparse initializers are not supported".into()).into());
    }
    let constants: HashMap<&str, &TensorProto> = graph
        .initializer
        .iter()
        .map(|t| (t.name.as_str(), t))
        .collect();
    let data_inputs: Vec<&proto::ValueInfoProto> = graph
        .input
        .iter()
        .filter(|i| !constants.contains_key(i.name.as_str()))
        .collect();
    let [input] = data_inputs.as_slice() else {
        let names: Vec<&str> = data_inputs.iter().map(|i| i.name.as_str()).collect();
        return Err(model_err(format!(
            "expected one observation input (besides initializers), found {}: {names:?}",
            names.len()
        ))
        .into());
    };
    let (rank, obs_dim) = input_shape(input, path)?;
    let mut chain = Chain {
        layers: Vec::new(),
        pending: None,
        width: obs_dim,
        rank,
        clip: None,
    };
    let mut current: &str = input.name.as_str();
    let mut constant_nodes: HashMap<&str, Constant> = HashMap::new();
    // The values computed so far (the observation and every node's output).
    let mut computed: std::collections::HashSet<&str> = [current].into();
    for (index, node) in graph.node.iter().enumerate() {
        let err = |message: String| {
            PolicyError::from(OnnxError::Node {
                path: path.to_string(),
                node: node_label(index, node),
                op: node.op_type.clone(),
                message,
            })
        };
        if !(node.domain.is_empty() || node.domain == "ai.onnx") {
            return Err(err(format!(
                "operator domain `{}`: only the default ONNX domain is supported",
                node.domain
            )));
        }
        if node.output.len() != 1 || node.output[0].is_empty() {
            return Err(err(format!(
                "expected one output, found {}",
                node.output.iter().filter(|o| !o.is_empty()).count()
            )));
        }
        if node.op_type == "Constant" {
            let c = constant_node(node).map_err(err)?;
            constant_nodes.insert(node.output[0].as_str(), c);
            continue;
        }
        // Which input is the chain's value, which are constants.
        let mut data_at = None;
        let mut consts: Vec<Option<Constant>> = Vec::with_capacity(node.input.len());
        for (k, name) in node.input.iter().enumerate() {
            if name.is_empty() {
                consts.push(None);
            } else if name == current {
                if data_at.replace(k).is_some() {
                    return Err(err(format!(
                        "takes `{current}` twice: the graph is not a chain of dense layers"
                    )));
                }
                consts.push(None);
            } else if let Some(c) = constant_nodes.get(name.as_str()) {
                consts.push(Some(Constant {
                    dims: c.dims.clone(),
                    values: c.values.clone(),
                }));
            } else if let Some(t) = constants.get(name.as_str()) {
                consts.push(Some(
                    decode_tensor(t).map_err(|m| err(format!("initializer `{name}`: {m}")))?,
                ));
            } else if computed.contains(name.as_str()) {
                return Err(err(format!(
                    "input `{name}` is computed earlier, not by the previous node (which gives \
                     `{current}`): the graph is not a chain"
                )));
            } else {
                return Err(err(format!(
                    "input `{name}` is neither the output of the previous node (`{current}`) nor \
                     an initializer: an initializer is missing"
                )));
            }
        }
        let Some(data_at) = data_at else {
            return Err(err(format!(
                "does not take `{current}`, the output of the previous node: the graph is not a \
                 chain"
            )));
        };
        chain.apply(node, data_at, consts, opset).map_err(err)?;
        current = node.output[0].as_str();
        computed.insert(current);
    }
    let [output] = graph.output.as_slice() else {
        return Err(model_err(format!(
            "expected one output (the action), found {}",
            graph.output.len()
        ))
        .into());
    };
    if output.name != current {
        return Err(model_err(format!(
            "the graph's output `{}` is not the end of the chain (`{current}`): the graph is not \
             a chain",
            output.name
        ))
        .into());
    }
    let act_dim = chain.width;
    output_shape(output, act_dim, path)?;
    let (layers, clip) = chain.finish().map_err(model_err)?;
    let mut policy = Policy::mlp(layers);
    if let Some((low, high)) = clip {
        policy.action_clip = Some((Vector::from_vec(low), Vector::from_vec(high)));
    }
    apply_metadata(&mut policy, model).map_err(model_err)?;
    policy.validate(path)?;
    Ok(policy)
}

fn node_label(index: usize, node: &NodeProto) -> String {
    if node.name.is_empty() {
        format!("node {index}")
    } else {
        format!("node {index} `{}`", node.name)
    }
}

/// The observation input's rank (1 or 2) and width; refuses dynamic or non-float inputs.
fn input_shape(input: &proto::ValueInfoProto, path: &str) -> Result<(usize, usize), OnnxError> {
    let err = |message: String| OnnxError::Model {
        path: path.to_string(),
        message: format!("input `{}`: {message}", input.name),
    };
    let tensor = input
        .r#type
        .as_ref()
        .and_then(|t| t.tensor_type.as_ref())
        .ok_or_else(|| err("expected a tensor".into()))?;
    check_float(tensor.elem_type).map_err(err)?;
    let dims = &tensor
        .shape
        .as_ref()
        .ok_or_else(|| err("has no shape: expected [batch, n] or [n] with a fixed n".into()))?
        .dim;
    if !(1..=2).contains(&dims.len()) {
        return Err(err(format!(
            "has rank {}: expected [batch, n] or [n]",
            dims.len()
        )));
    }
    if dims.len() == 2 {
        if let Some(b) = dims[0].dim_value.filter(|&b| b != 1) {
            return Err(err(format!(
                "batch dimension {b}: expected 1 or a named (dynamic) batch"
            )));
        }
    }
    match dims[dims.len() - 1].dim_value {
        Some(n) if n > 0 && (n as u64) <= MAX_TENSOR_ELEMENTS as u64 => {
            Ok((dims.len(), n as usize))
        }
        Some(n) => Err(err(format!("width {n}: expected a positive size"))),
        None => Err(err(
            "the observation width is dynamic: expected a fixed size".into(),
        )),
    }
}

/// Checks the action output's type and, when it states one, its width.
fn output_shape(
    output: &proto::ValueInfoProto,
    act_dim: usize,
    path: &str,
) -> Result<(), OnnxError> {
    let err = |message: String| OnnxError::Model {
        path: path.to_string(),
        message: format!("output `{}`: {message}", output.name),
    };
    let Some(tensor) = output.r#type.as_ref().and_then(|t| t.tensor_type.as_ref()) else {
        return Ok(());
    };
    check_float(tensor.elem_type).map_err(err)?;
    if let Some(n) = tensor
        .shape
        .as_ref()
        .and_then(|s| s.dim.last())
        .and_then(|d| d.dim_value)
    {
        if n != act_dim as i64 {
            return Err(err(format!(
                "declares width {n}, but the network computes {act_dim} actions"
            )));
        }
    }
    Ok(())
}

fn check_float(elem_type: i32) -> Result<(), String> {
    match elem_type {
        proto::FLOAT | proto::DOUBLE => Ok(()),
        0 => Err("has no element type: expected float or double".into()),
        t => Err(format!(
            "element type {t} ({}): expected float (1) or double (11)",
            type_name(t)
        )),
    }
}

/// The name of a `TensorProto.DataType`.
fn type_name(t: i32) -> &'static str {
    match t {
        1 => "float",
        2 => "uint8",
        3 => "int8",
        4 => "uint16",
        5 => "int16",
        6 => "int32",
        7 => "int64",
        8 => "string",
        9 => "bool",
        10 => "float16",
        11 => "double",
        12 => "uint32",
        13 => "uint64",
        14 => "complex64",
        15 => "complex128",
        16 => "bfloat16",
        _ => "unknown",
    }
}

/// The values of a float or double tensor stored in the file, refusing other types, external
/// data, tensors over [`MAX_TENSOR_ELEMENTS`] and non-finite numbers.
fn decode_tensor(t: &TensorProto) -> Result<Constant, String> {
    if t.data_location == proto::EXTERNAL || !t.external_data.is_empty() {
        return Err("its data is in an external file: expected it inside the model".into());
    }
    let mut count: usize = 1;
    let mut dims = Vec::with_capacity(t.dims.len());
    for &d in &t.dims {
        let d = usize::try_from(d).map_err(|_| format!("negative dimension {d}"))?;
        count = count
            .checked_mul(d)
            .filter(|&c| c <= MAX_TENSOR_ELEMENTS)
            .ok_or_else(|| {
                format!(
                    "shape {:?} has more than {MAX_TENSOR_ELEMENTS} elements (the limit)",
                    t.dims
                )
            })?;
        dims.push(d);
    }
    let values: Vec<f64> = match t.data_type {
        proto::FLOAT if !t.raw_data.is_empty() => {
            if t.raw_data.len() != 4 * count {
                return Err(format!(
                    "raw data of {} bytes for {count} floats (expected {})",
                    t.raw_data.len(),
                    4 * count
                ));
            }
            t.raw_data
                .chunks_exact(4)
                .map(|b| f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])))
                .collect()
        }
        proto::FLOAT => t.float_data.iter().map(|&v| f64::from(v)).collect(),
        proto::DOUBLE if !t.raw_data.is_empty() => {
            if t.raw_data.len() != 8 * count {
                return Err(format!(
                    "raw data of {} bytes for {count} doubles (expected {})",
                    t.raw_data.len(),
                    8 * count
                ));
            }
            t.raw_data
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
                .collect()
        }
        proto::DOUBLE => t.double_data.clone(),
        other => {
            return Err(format!(
                "element type {other} ({}): expected float (1) or double (11)",
                type_name(other)
            ))
        }
    };
    if values.len() != count {
        return Err(format!(
            "{} values for shape {:?} ({count} elements)",
            values.len(),
            t.dims
        ));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(format!(
            "element {i} is {}: expected finite numbers",
            values[i]
        ));
    }
    Ok(Constant { dims, values })
}

/// The tensor of a `Constant` node (`value`, `value_float` or `value_floats`).
fn constant_node(node: &NodeProto) -> Result<Constant, String> {
    let [attr] = node.attribute.as_slice() else {
        return Err("expected one attribute (value, value_float or value_floats)".into());
    };
    match attr.name.as_str() {
        "value" => {
            let t = attr.t.as_ref().ok_or("attribute `value` has no tensor")?;
            decode_tensor(t).map_err(|m| format!("attribute `value`: {m}"))
        }
        "value_float" => {
            let v = f64::from(attr.f);
            if !v.is_finite() {
                return Err(format!(
                    "attribute `value_float` is {v}: expected a finite number"
                ));
            }
            Ok(Constant {
                dims: Vec::new(),
                values: vec![v],
            })
        }
        "value_floats" => {
            let values: Vec<f64> = attr.floats.iter().map(|&v| f64::from(v)).collect();
            if values.iter().any(|v| !v.is_finite()) {
                return Err("attribute `value_floats`: expected finite numbers".into());
            }
            Ok(Constant {
                dims: vec![values.len()],
                values,
            })
        }
        other => Err(format!(
            "attribute `{other}`: only float constants (value, value_float, value_floats) are \
             supported"
        )),
    }
}

/// A constant broadcast against a value of width `width` along its last axis: a scalar, `[1]`,
/// `[width]`, `[1, 1]` or `[1, width]`.
fn broadcast(c: &Constant, width: usize, rank: usize) -> Result<Vec<f64>, String> {
    let last = c.dims.last().copied().unwrap_or(1);
    let leading_ones = c.dims.iter().rev().skip(1).all(|&d| d == 1);
    if c.dims.len() > rank || !leading_ones || !(last == 1 || last == width) {
        return Err(format!(
            "constant of shape {:?} does not broadcast elementwise over a value of width {width}",
            c.dims
        ));
    }
    Ok(if last == width {
        c.values.clone()
    } else {
        vec![c.values[0]; width]
    })
}

/// A rank-2 constant as a matrix (rows of its first axis).
fn matrix(c: &Constant, what: &str) -> Result<Matrix, String> {
    let [rows, cols] = c.dims.as_slice() else {
        return Err(format!(
            "{what} has shape {:?}: expected a matrix (rank 2)",
            c.dims
        ));
    };
    Ok(Matrix::from_row_slice(*rows, *cols, &c.values))
}

fn attr_int(node: &NodeProto, name: &str, default: i64) -> Result<i64, String> {
    match node.attribute.iter().find(|a| a.name == name) {
        None => Ok(default),
        Some(a) if a.r#type == proto::ATTR_INT || a.r#type == 0 => Ok(a.i),
        Some(_) => Err(format!("attribute `{name}`: expected an integer")),
    }
}

fn attr_float(node: &NodeProto, name: &str) -> Result<Option<f64>, String> {
    match node.attribute.iter().find(|a| a.name == name) {
        None => Ok(None),
        Some(a) if a.r#type == proto::ATTR_FLOAT || a.r#type == 0 => {
            let v = f64::from(a.f);
            if v.is_finite() {
                Ok(Some(v))
            } else {
                Err(format!(
                    "attribute `{name}` is {v}: expected a finite number"
                ))
            }
        }
        Some(_) => Err(format!("attribute `{name}`: expected a float")),
    }
}

/// Refuses attributes other than `allowed` (an attribute changes an op's meaning).
fn only_attributes(node: &NodeProto, allowed: &[&str]) -> Result<(), String> {
    match node
        .attribute
        .iter()
        .find(|a| !allowed.contains(&a.name.as_str()) || !a.ref_attr_name.is_empty())
    {
        Some(a) => Err(format!("attribute `{}` is not supported", a.name)),
        None => Ok(()),
    }
}

const SUPPORTED: &str = "Gemm, MatMul, Add, Sub, Mul, Div, Tanh, Relu, Sigmoid, Identity, \
                         Flatten, Constant, and Clip/Max/Min at the end";

impl Chain {
    fn pending_mut(&mut self) -> &mut (Matrix, Vector) {
        let w = self.width;
        self.pending
            .get_or_insert_with(|| (Matrix::identity(w, w), Vector::zeros(w)))
    }

    /// Composes `x ↦ w x + b` after the pending map.
    fn compose(&mut self, w: Matrix, b: Vector) -> Result<(), String> {
        let (a, c) = match self.pending.take() {
            None => (w, b),
            Some((a, c)) => {
                let elements = w.nrows().checked_mul(a.ncols());
                if elements.is_none_or(|e| e > MAX_TENSOR_ELEMENTS) {
                    return Err(format!(
                        "composing with the preceding affine map gives a {}x{} matrix, over \
                         the limit of {MAX_TENSOR_ELEMENTS} elements",
                        w.nrows(),
                        a.ncols()
                    ));
                }
                (&w * a, &w * c + b)
            }
        };
        self.width = a.nrows();
        self.pending = Some((a, c));
        Ok(())
    }

    /// Closes the pending map into a layer with `activation`.
    fn close(&mut self, activation: Activation) {
        let (weight, bias) = self.pending.take().unwrap_or_else(|| {
            (
                Matrix::identity(self.width, self.width),
                Vector::zeros(self.width),
            )
        });
        self.layers.push(Layer {
            weight,
            bias,
            activation,
        });
    }

    fn apply(
        &mut self,
        node: &NodeProto,
        data_at: usize,
        mut consts: Vec<Option<Constant>>,
        opset: i64,
    ) -> Result<(), String> {
        let op = node.op_type.as_str();
        let is_clip = matches!(op, "Clip" | "Max" | "Min");
        if self.clip.is_some() && !is_clip && op != "Identity" {
            return Err(
                "follows a Clip, Max or Min: marvel clips only the final action, so only \
                 Clip, Max, Min or Identity may come after one"
                    .into(),
            );
        }
        let n_inputs = node.input.iter().filter(|i| !i.is_empty()).count();
        let take = |consts: &mut Vec<Option<Constant>>, k: usize, what: &str| {
            consts
                .get_mut(k)
                .and_then(Option::take)
                .ok_or_else(|| format!("expected {what} as input {k}"))
        };
        match op {
            "Gemm" => {
                only_attributes(node, &["alpha", "beta", "transA", "transB"])?;
                if data_at != 0 {
                    return Err("the observation must be Gemm's first input (A)".into());
                }
                if attr_int(node, "transA", 0)? != 0 {
                    return Err("transA = 1 transposes the batch: not a dense layer".into());
                }
                let b = take(&mut consts, 1, "a weight initializer")?;
                let mut w = matrix(&b, "the weight B")?;
                if attr_int(node, "transB", 0)? == 0 {
                    w = w.transpose();
                }
                if w.ncols() != self.width {
                    return Err(format!(
                        "weight for {} inputs, but the previous value has width {}",
                        w.ncols(),
                        self.width
                    ));
                }
                let alpha = attr_float(node, "alpha")?.unwrap_or(1.0);
                let beta = attr_float(node, "beta")?.unwrap_or(1.0);
                if alpha != 1.0 {
                    w *= alpha;
                }
                let bias = match consts.get_mut(2).and_then(Option::take) {
                    Some(c) => {
                        let mut v = Vector::from_vec(broadcast(&c, w.nrows(), 2)?);
                        if beta != 1.0 {
                            v *= beta;
                        }
                        v
                    }
                    None => Vector::zeros(w.nrows()),
                };
                self.compose(w, bias)
            }
            "MatMul" => {
                only_attributes(node, &[])?;
                if data_at != 0 || n_inputs != 2 {
                    return Err(
                        "expected the observation as the first input and a weight matrix as \
                         the second"
                            .into(),
                    );
                }
                let b = take(&mut consts, 1, "a weight initializer")?;
                let w = matrix(&b, "the weight")?.transpose();
                if w.ncols() != self.width {
                    return Err(format!(
                        "weight for {} inputs, but the previous value has width {}",
                        w.ncols(),
                        self.width
                    ));
                }
                let rows = w.nrows();
                self.compose(w, Vector::zeros(rows))
            }
            "Add" | "Sub" | "Mul" | "Div" => {
                only_attributes(node, &[])?;
                if n_inputs != 2 {
                    return Err("expected two inputs".into());
                }
                let other = 1 - data_at.min(1);
                let c = take(&mut consts, other, "a constant")?;
                let v = broadcast(&c, self.width, self.rank)?;
                let (a, b) = self.pending_mut();
                match (op, data_at) {
                    ("Add", _) => *b += Vector::from_vec(v),
                    ("Sub", 0) => *b -= Vector::from_vec(v),
                    ("Sub", _) => {
                        *a *= -1.0;
                        *b = Vector::from_vec(v) - &*b;
                    }
                    ("Mul", _) => {
                        for (i, s) in v.iter().enumerate() {
                            a.row_mut(i).scale_mut(*s);
                            b[i] *= s;
                        }
                    }
                    ("Div", 0) => {
                        if let Some(i) = v.iter().position(|s| *s == 0.0) {
                            return Err(format!("divides element {i} by zero"));
                        }
                        for (i, s) in v.iter().enumerate() {
                            a.row_mut(i).unscale_mut(*s);
                            b[i] /= s;
                        }
                    }
                    _ => {
                        return Err(
                            "divides a constant by the observation: not an affine map".into()
                        )
                    }
                }
                Ok(())
            }
            "Tanh" | "Relu" | "Sigmoid" => {
                only_attributes(node, &[])?;
                match op {
                    "Tanh" => self.close(Activation::Tanh),
                    "Relu" => self.close(Activation::Relu),
                    _ => {
                        // σ(z) = 0.5 tanh(z / 2) + 0.5.
                        let (a, b) = self.pending_mut();
                        *a *= 0.5;
                        *b *= 0.5;
                        self.close(Activation::Tanh);
                        let w = self.width;
                        self.pending = Some((
                            Matrix::from_diagonal_element(w, w, 0.5),
                            Vector::from_element(w, 0.5),
                        ));
                    }
                }
                Ok(())
            }
            "Identity" => only_attributes(node, &[]),
            "Flatten" => {
                only_attributes(node, &["axis"])?;
                if self.rank == 2 && attr_int(node, "axis", 1)? == 1 {
                    Ok(())
                } else {
                    Err(
                        "only Flatten of a [batch, n] value with axis 1 (a no-op) is supported"
                            .into(),
                    )
                }
            }
            "Clip" | "Max" | "Min" => {
                self.begin_clip();
                let width = self.width;
                let (mut low, mut high) = (None, None);
                if op == "Clip" {
                    only_attributes(node, &["min", "max"])?;
                    if opset < 11 {
                        low = attr_float(node, "min")?.map(|v| vec![v; width]);
                        high = attr_float(node, "max")?.map(|v| vec![v; width]);
                    } else {
                        if data_at != 0 {
                            return Err("the value must be Clip's first input".into());
                        }
                        let scalar = |c: Constant| {
                            if c.values.len() == 1 {
                                Ok(vec![c.values[0]; width])
                            } else {
                                Err(format!("bound of shape {:?}: expected a scalar", c.dims))
                            }
                        };
                        low = consts
                            .get_mut(1)
                            .and_then(Option::take)
                            .map(scalar)
                            .transpose()?;
                        high = consts
                            .get_mut(2)
                            .and_then(Option::take)
                            .map(scalar)
                            .transpose()?;
                    }
                } else {
                    only_attributes(node, &[])?;
                    if n_inputs != 2 {
                        return Err("expected two inputs: the value and a constant bound".into());
                    }
                    let other = 1 - data_at.min(1);
                    let c = take(&mut consts, other, "a constant bound")?;
                    let v = broadcast(&c, width, self.rank)?;
                    if op == "Max" {
                        low = Some(v);
                    } else {
                        high = Some(v);
                    }
                }
                let Some((lo, hi)) = self.clip.as_mut() else {
                    return Ok(());
                };
                tighten(lo, low, f64::max);
                tighten(hi, high, f64::min);
                Ok(())
            }
            other => Err(format!(
                "operator `{other}` is not supported (supported: {SUPPORTED})"
            )),
        }
    }

    /// Ends the layers: the pending map (or an identity, for a graph with no layer) becomes the
    /// linear output layer.
    fn begin_clip(&mut self) {
        if self.clip.is_none() {
            self.end_layers();
            self.clip = Some((None, None));
        }
    }

    fn end_layers(&mut self) {
        if self.pending.is_some() || self.layers.is_empty() {
            self.close(Activation::Linear);
        }
    }

    /// The layers and the action clip.
    fn finish(mut self) -> Result<(Vec<Layer>, Option<ActionClip>), String> {
        match self.clip.take() {
            None => {
                self.end_layers();
                Ok((self.layers, None))
            }
            Some((Some(low), Some(high))) => {
                if let Some(i) = (0..low.len()).find(|&i| low[i] > high[i]) {
                    return Err(format!(
                        "the action clip's lower bound {} exceeds its upper bound {} at action {i}",
                        low[i], high[i]
                    ));
                }
                Ok((self.layers, Some((low, high))))
            }
            Some(_) => Err(
                "the action is clipped on one side only: marvel clips actions to a finite box, \
                 so both a lower and an upper bound are needed"
                    .into(),
            ),
        }
    }
}

/// Intersects a clip bound with a new one (`pick`: max for lower bounds, min for upper).
fn tighten(bound: &mut Option<Vec<f64>>, new: Option<Vec<f64>>, pick: fn(f64, f64) -> f64) {
    if let Some(new) = new {
        *bound = Some(match bound.take() {
            None => new,
            Some(old) => old.iter().zip(&new).map(|(a, b)| pick(*a, *b)).collect(),
        });
    }
}

/// Restores what marvel's export records in the model's metadata: the policy kind (a linear or
/// zero policy is one affine layer in ONNX), the Gaussian `log_std` and the state layout.
fn apply_metadata(policy: &mut Policy, model: &ModelProto) -> Result<(), String> {
    for entry in &model.metadata_props {
        match entry.key.as_str() {
            super::META_KIND => {
                let PolicyKind::Mlp { layers } = &policy.kind else {
                    continue;
                };
                let single = match layers.as_slice() {
                    [l] if l.activation == Activation::Linear => Some(l),
                    _ => None,
                };
                match (entry.value.as_str(), single) {
                    ("mlp", _) => {}
                    ("linear", Some(l)) => {
                        policy.kind = PolicyKind::Linear {
                            gain: l.weight.clone(),
                            bias: l.bias.clone(),
                        }
                    }
                    ("zero", Some(l))
                        if l.weight.iter().chain(l.bias.iter()).all(|v| *v == 0.0) =>
                    {
                        policy.kind = PolicyKind::Zero
                    }
                    (kind, _) => {
                        return Err(format!(
                            "metadata `{}` says `{kind}`, but the graph is not a policy of that \
                             kind",
                            super::META_KIND
                        ))
                    }
                }
            }
            super::META_LOG_STD => {
                let v: Vec<f64> = serde_json::from_str(&entry.value).map_err(|e| {
                    format!(
                        "metadata `{}`: expected a JSON list of numbers: {e}",
                        super::META_LOG_STD
                    )
                })?;
                policy.log_std = Some(Vector::from_vec(v));
            }
            super::META_STATE_LAYOUT => policy.state_layout = Some(entry.value.clone()),
            _ => {}
        }
    }
    Ok(())
}
