use std::path::PathBuf;

use prost::Message;

use super::*;
use crate::absint::{Activation, Layer};
use crate::linalg::{Matrix, Vector};
use crate::policy::PolicyKind;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/onnx")
        .join(name)
}

fn error_of(name: &str) -> String {
    match Policy::load(&fixture(name)) {
        Ok(_) => panic!("{name} was accepted"),
        Err(e) => e.to_string(),
    }
}

/// The fixtures' actions from a float64 numpy evaluation of each graph (make_fixtures.py).
#[test]
fn fixtures_give_numpys_actions() {
    let text = std::fs::read_to_string(fixture("expected.json")).unwrap();
    let expected: serde_json::Value = serde_json::from_str(&text).unwrap();
    let cases = expected.as_object().unwrap();
    assert_eq!(cases.len(), 2);
    for (name, case) in cases {
        let policy = Policy::load(&fixture(name)).unwrap();
        let obs = case["obs"].as_array().unwrap();
        let actions = case["actions"].as_array().unwrap();
        for (o, a) in obs.iter().zip(actions) {
            let o: Vec<f64> = serde_json::from_value(o.clone()).unwrap();
            let a: Vec<f64> = serde_json::from_value(a.clone()).unwrap();
            let mut got = vec![0.0; policy.act_dim];
            policy.mean_action(&o, &mut got);
            for (g, e) in got.iter().zip(&a) {
                assert!(
                    (g - e).abs() <= 1e-12 * (1.0 + e.abs()),
                    "{name}: {got:?} vs {a:?}"
                );
            }
        }
    }
}

#[test]
fn sb3_actor_folds_normalisation_and_scaling_into_three_tanh_layers_and_an_affine_output() {
    let policy = Policy::load(&fixture("sb3_actor.onnx")).unwrap();
    assert_eq!((policy.obs_dim, policy.act_dim), (4, 2));
    let PolicyKind::Mlp { layers } = &policy.kind else {
        panic!("expected an mlp")
    };
    let acts: Vec<Activation> = layers.iter().map(|l| l.activation).collect();
    use Activation::{Linear, Tanh};
    assert_eq!(acts, [Tanh, Tanh, Tanh, Linear]);
    assert_eq!(layers[0].weight.shape(), (16, 4));
    assert!(policy.action_clip.is_none());
}

#[test]
fn sigmoid_becomes_a_halved_tanh_layer_and_the_clip_the_action_clip() {
    let policy = Policy::load(&fixture("mixed_ops.onnx")).unwrap();
    let PolicyKind::Mlp { layers } = &policy.kind else {
        panic!("expected an mlp")
    };
    let acts: Vec<Activation> = layers.iter().map(|l| l.activation).collect();
    assert_eq!(
        acts,
        [Activation::Relu, Activation::Tanh, Activation::Linear]
    );
    let (low, high) = policy.action_clip.clone().unwrap();
    assert_eq!(
        (low.as_slice(), high.as_slice()),
        (&[-1.0, -1.0][..], &[1.0, 1.0][..])
    );
}

#[test]
fn unsupported_cases_name_the_file_node_and_op() {
    let cases = [
        ("unsupported_op.onnx", "node 1 `softplus` (Softplus): operator `Softplus` is not supported"),
        ("two_heads.onnx", "node 2 `critic_head` (Relu): input `z` is computed earlier, not by the previous node (which gives `action`): the graph is not a chain"),
        ("residual.onnx", "node 2 `residual` (Add): input `z` is computed earlier, not by the previous node (which gives `h`)"),
        ("int_tensor.onnx", "node 1 `int_add` (Add): initializer `offset`: element type 7 (int64)"),
        ("dynamic_shape.onnx", "input `obs`: the observation width is dynamic"),
        ("missing_initializer.onnx", "node 1 `dense2` (Gemm): input `w_missing` is neither the output of the previous node (`z`) nor an initializer: an initializer is missing"),
    ];
    for (name, message) in cases {
        let e = error_of(name);
        assert!(e.contains(name), "{e}");
        assert!(e.contains(message), "{name}: {e}");
    }
}

fn mlp_policy() -> Policy {
    let mut p = Policy::mlp(vec![
        Layer {
            weight: Matrix::from_row_slice(3, 2, &[0.1, -0.7, 1.3, 0.25, -2.0, 0.5]),
            bias: Vector::from_vec(vec![0.01, -0.3, 0.7]),
            activation: Activation::Tanh,
        },
        Layer {
            weight: Matrix::from_row_slice(2, 3, &[0.3, -0.1, 0.9, 1.1, 0.0, -0.4]),
            bias: Vector::from_vec(vec![0.2, -0.1]),
            activation: Activation::Relu,
        },
        Layer {
            weight: Matrix::from_row_slice(1, 2, &[1.0 / 3.0, -2.5]),
            bias: Vector::from_vec(vec![0.1]),
            activation: Activation::Linear,
        },
    ]);
    p.action_clip = Some((Vector::from_vec(vec![-0.5]), Vector::from_vec(vec![0.75])));
    p.log_std = Some(Vector::from_vec(vec![-1.5]));
    p.state_layout = Some("thrower/2".into());
    p
}

fn round_trip(policy: &Policy, precision: Precision) -> Policy {
    let bytes = model_from_policy(policy, precision)
        .unwrap()
        .encode_to_vec();
    policy_from_bytes(&bytes, "<exported>").unwrap()
}

#[test]
fn float64_export_then_import_gives_the_same_policy_bit_for_bit() {
    let mlp = mlp_policy();
    assert_eq!(round_trip(&mlp, Precision::Double), mlp);
    assert_eq!(
        round_trip(&mlp, Precision::Double).content_hash(),
        mlp.content_hash()
    );
    let linear = Policy::linear(
        Matrix::from_row_slice(1, 3, &[0.1, 0.2, -0.3]),
        Vector::from_vec(vec![0.5]),
    );
    assert_eq!(round_trip(&linear, Precision::Double), linear);
    let zero = Policy::zero(3, 2);
    assert_eq!(round_trip(&zero, Precision::Double), zero);
}

#[test]
fn float32_export_rounds_each_weight_to_float32() {
    let mlp = mlp_policy();
    let back = round_trip(&mlp, Precision::Float);
    let (PolicyKind::Mlp { layers: a }, PolicyKind::Mlp { layers: b }) = (&mlp.kind, &back.kind)
    else {
        panic!("expected mlps")
    };
    for (x, y) in a.iter().zip(b) {
        for (u, v) in x.weight.iter().zip(y.weight.iter()) {
            assert_eq!(*v, f64::from(*u as f32));
        }
    }
    assert_ne!(back, mlp);
}

#[test]
fn uniform_policy_is_not_exported() {
    let mut p = Policy::zero(2, 1);
    p.kind = PolicyKind::Uniform {
        low: Vector::from_vec(vec![-1.0]),
        high: Vector::from_vec(vec![1.0]),
    };
    let e = model_from_policy(&p, Precision::Double)
        .unwrap_err()
        .to_string();
    assert!(e.contains("uniform random policy"), "{e}");
}

#[test]
fn json_is_still_read_and_non_protobuf_bytes_are_a_decode_error() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("p.json");
    std::fs::write(&json, mlp_policy().to_json_string()).unwrap();
    assert_eq!(Policy::load(&json).unwrap(), mlp_policy());
    let junk = dir.path().join("junk.onnx");
    std::fs::write(&junk, b"\x08\x07\xff\xff\xff").unwrap();
    let e = Policy::load(&junk).unwrap_err().to_string();
    assert!(
        e.contains("junk.onnx: not a valid ONNX model (protobuf)"),
        "{e}"
    );
    // The content decides when the extension does not: an ONNX model named .json.
    let renamed = dir.path().join("model.json");
    std::fs::copy(fixture("sb3_actor.onnx"), &renamed).unwrap();
    assert_eq!(Policy::load(&renamed).unwrap().obs_dim, 4);
}

/// A hand-built graph: the observation of width 2, then `nodes` with `inits`.
fn graph_model(nodes: Vec<proto::NodeProto>, inits: Vec<proto::TensorProto>, out: &str) -> Vec<u8> {
    let mut model = model_from_policy(&Policy::zero(2, 2), Precision::Double).unwrap();
    let graph = model.graph.as_mut().unwrap();
    graph.node = nodes;
    graph.initializer = inits;
    graph.output[0].name = out.into();
    model.metadata_props.clear();
    model.encode_to_vec()
}

fn node(op: &str, inputs: &[&str], output: &str) -> proto::NodeProto {
    proto::NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.into()],
        name: format!("n_{output}"),
        op_type: op.into(),
        ..Default::default()
    }
}

fn doubles(name: &str, dims: &[i64], values: &[f64]) -> proto::TensorProto {
    proto::TensorProto {
        dims: dims.to_vec(),
        data_type: proto::DOUBLE,
        name: name.into(),
        double_data: values.to_vec(),
        ..Default::default()
    }
}

#[test]
fn sub_of_the_observation_from_a_constant_negates_the_map() {
    let bytes = graph_model(
        vec![node("Sub", &["c", "obs"], "action")],
        vec![doubles("c", &[2], &[1.0, 2.0])],
        "action",
    );
    let p = policy_from_bytes(&bytes, "m").unwrap();
    let mut a = [0.0; 2];
    p.mean_action(&[0.5, 4.0], &mut a);
    assert_eq!(a, [0.5, -2.0]);
}

#[test]
fn a_one_sided_clip_and_a_node_after_a_clip_are_refused() {
    let bytes = graph_model(
        vec![node("Max", &["obs", "lo"], "action")],
        vec![doubles("lo", &[], &[0.0])],
        "action",
    );
    let e = policy_from_bytes(&bytes, "m").unwrap_err().to_string();
    assert!(e.contains("clipped on one side only"), "{e}");
    let bytes = graph_model(
        vec![
            node("Clip", &["obs", "lo", "hi"], "c"),
            node("Tanh", &["c"], "action"),
        ],
        vec![doubles("lo", &[], &[0.0]), doubles("hi", &[], &[1.0])],
        "action",
    );
    let e = policy_from_bytes(&bytes, "m").unwrap_err().to_string();
    assert!(
        e.contains("node 1 `n_action` (Tanh): follows a Clip"),
        "{e}"
    );
}

#[test]
fn oversized_and_non_finite_tensors_are_refused() {
    let bytes = graph_model(
        vec![node("Add", &["obs", "c"], "action")],
        vec![doubles("c", &[1 << 22, 4], &[])],
        "action",
    );
    let e = policy_from_bytes(&bytes, "m").unwrap_err().to_string();
    assert!(e.contains("more than 8388608 elements (the limit)"), "{e}");
    let bytes = graph_model(
        vec![node("Add", &["obs", "c"], "action")],
        vec![doubles("c", &[2], &[1.0, f64::NAN])],
        "action",
    );
    let e = policy_from_bytes(&bytes, "m").unwrap_err().to_string();
    assert!(
        e.contains("element 1 is NaN: expected finite numbers"),
        "{e}"
    );
}

#[test]
fn division_by_zero_is_refused() {
    let bytes = graph_model(
        vec![node("Div", &["obs", "c"], "action")],
        vec![doubles("c", &[2], &[1.0, 0.0])],
        "action",
    );
    let e = policy_from_bytes(&bytes, "m").unwrap_err().to_string();
    assert!(e.contains("(Div): divides element 1 by zero"), "{e}");
}
