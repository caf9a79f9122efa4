//! [`Policy`] → ONNX model: the observation `obs` of shape `[batch, obs_dim]`, one `Gemm`
//! (`transB = 1`, weights stored as marvel's `act × in` rows) per layer followed by its `Tanh` or
//! `Relu`, then `Max` / `Min` with the per-action bounds of the action clip, and the output
//! `action`. In float64 the model computes exactly marvel's policy (importing it gives the same
//! policy, bit for bit); float32 rounds every weight.

use super::proto::{
    self, AttributeProto, Dimension, GraphProto, ModelProto, NodeProto, OperatorSetIdProto,
    StringStringEntryProto, TensorProto, TensorShapeProto, TensorTypeProto, TypeProto,
    ValueInfoProto,
};
use super::{OnnxError, IR_VERSION, META_KIND, META_LOG_STD, META_STATE_LAYOUT, OPSET_VERSION};
use crate::absint::{Activation, Layer};
use crate::linalg::{Matrix, Vector};
use crate::policy::{Policy, PolicyKind};

/// The element type of the exported tensors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    /// float64: the model computes marvel's policy exactly.
    Double,
    /// float32: what most runtimes and embedded targets run; every weight is rounded.
    Float,
}

impl Precision {
    fn elem_type(self) -> i32 {
        match self {
            Precision::Double => proto::DOUBLE,
            Precision::Float => proto::FLOAT,
        }
    }
}

/// The ONNX model of `policy` (its mean action; `log_std` and the state layout go to the
/// model's metadata).
pub fn model_from_policy(policy: &Policy, precision: Precision) -> Result<ModelProto, OnnxError> {
    let (layers, kind) = match &policy.kind {
        PolicyKind::Mlp { layers } => (layers.clone(), "mlp"),
        PolicyKind::Linear { gain, bias } => (
            vec![Layer {
                weight: gain.clone(),
                bias: bias.clone(),
                activation: Activation::Linear,
            }],
            "linear",
        ),
        PolicyKind::Zero => (
            vec![Layer {
                weight: Matrix::zeros(policy.act_dim, policy.obs_dim),
                bias: Vector::zeros(policy.act_dim),
                activation: Activation::Linear,
            }],
            "zero",
        ),
        PolicyKind::Uniform { .. } => {
            return Err(OnnxError::Export(
                "a uniform random policy has no network to export".into(),
            ))
        }
    };
    let mut nodes = Vec::new();
    let mut initializers = Vec::new();
    let mut current = "obs".to_string();
    for (i, layer) in layers.iter().enumerate() {
        let (w, b) = (format!("layer{i}.weight"), format!("layer{i}.bias"));
        initializers.push(tensor(
            &w,
            &[layer.weight.nrows(), layer.weight.ncols()],
            row_major(&layer.weight),
            precision,
        ));
        initializers.push(tensor(
            &b,
            &[layer.bias.len()],
            layer.bias.iter().copied().collect(),
            precision,
        ));
        let out = format!("layer{i}.linear");
        nodes.push(NodeProto {
            input: vec![current, w, b],
            output: vec![out.clone()],
            name: format!("layer{i}.gemm"),
            op_type: "Gemm".into(),
            attribute: vec![AttributeProto {
                name: "transB".into(),
                i: 1,
                r#type: proto::ATTR_INT,
                ..Default::default()
            }],
            ..Default::default()
        });
        current = out;
        let op = match layer.activation {
            Activation::Tanh => "Tanh",
            Activation::Relu => "Relu",
            Activation::Linear => continue,
        };
        let out = format!("layer{i}.{}", op.to_lowercase());
        nodes.push(NodeProto {
            input: vec![current],
            output: vec![out.clone()],
            name: out.clone(),
            op_type: op.into(),
            ..Default::default()
        });
        current = out;
    }
    if let Some((low, high)) = &policy.action_clip {
        for (op, name, bound) in [("Max", "action_low", low), ("Min", "action_high", high)] {
            initializers.push(tensor(
                name,
                &[bound.len()],
                bound.iter().copied().collect(),
                precision,
            ));
            let out = format!("clip.{}", op.to_lowercase());
            nodes.push(NodeProto {
                input: vec![current, name.into()],
                output: vec![out.clone()],
                name: out.clone(),
                op_type: op.into(),
                ..Default::default()
            });
            current = out;
        }
    }
    // The last node writes the graph's output.
    if let Some(last) = nodes.last_mut() {
        last.output = vec!["action".into()];
    }
    let mut metadata = vec![entry(META_KIND, kind)];
    if let Some(log_std) = &policy.log_std {
        let values: Vec<f64> = log_std.iter().copied().collect();
        let text = serde_json::to_string(&values)
            .map_err(|e| OnnxError::Export(format!("log_std: {e}")))?;
        metadata.push(entry(META_LOG_STD, &text));
    }
    if let Some(layout) = &policy.state_layout {
        metadata.push(entry(META_STATE_LAYOUT, layout));
    }
    let elem = precision.elem_type();
    Ok(ModelProto {
        ir_version: IR_VERSION,
        producer_name: "marvel".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        doc_string: "A marvel policy: the mean action of the observation".into(),
        graph: Some(GraphProto {
            node: nodes,
            name: "policy".into(),
            initializer: initializers,
            doc_string: String::new(),
            input: vec![value_info("obs", elem, policy.obs_dim)],
            output: vec![value_info("action", elem, policy.act_dim)],
            sparse_initializer: Vec::new(),
        }),
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: OPSET_VERSION,
        }],
        metadata_props: metadata,
    })
}

fn row_major(m: &Matrix) -> Vec<f64> {
    (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
        .collect()
}

/// A tensor stored as little-endian `raw_data`, as ONNX's own tools write it.
fn tensor(name: &str, dims: &[usize], values: Vec<f64>, precision: Precision) -> TensorProto {
    let raw_data = match precision {
        Precision::Double => values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        Precision::Float => values
            .iter()
            .flat_map(|v| (*v as f32).to_le_bytes())
            .collect(),
    };
    TensorProto {
        dims: dims.iter().map(|&d| d as i64).collect(),
        data_type: precision.elem_type(),
        name: name.into(),
        raw_data,
        ..Default::default()
    }
}

/// `[batch, width]` with a named batch dimension.
fn value_info(name: &str, elem_type: i32, width: usize) -> ValueInfoProto {
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            tensor_type: Some(TensorTypeProto {
                elem_type,
                shape: Some(TensorShapeProto {
                    dim: vec![
                        Dimension {
                            dim_value: None,
                            dim_param: Some("batch".into()),
                        },
                        Dimension {
                            dim_value: Some(width as i64),
                            dim_param: None,
                        },
                    ],
                }),
            }),
        }),
    }
}

fn entry(key: &str, value: &str) -> StringStringEntryProto {
    StringStringEntryProto {
        key: key.into(),
        value: value.into(),
    }
}
