//! Policies as ONNX models: reading a dense network exported by PyTorch, Stable-Baselines3 or
//! any ONNX producer ([`load`]), and writing a marvel policy as an ONNX model for deployment
//! ([`save`]). The format, the operator table and the errors are documented in
//! `docs/reference/onnx.md`.
//!
//! Only the part of `onnx.proto` a dense network needs is decoded ([`proto`], prost messages
//! with ONNX's field numbers). Reading is bounded: the file is at most [`ONNX_FILE`]'s limit
//! and every tensor (and every matrix composed from them) at most [`MAX_TENSOR_ELEMENTS`]
//! elements.

mod export;
mod import;
pub mod proto;

use std::path::Path;

use prost::Message;

pub use export::{model_from_policy, Precision};

use super::{Policy, PolicyError};
use crate::io::input::InputKind;

/// ONNX model files: a 4-layer MLP of 1024 units is about 12 MB in float32, 25 MB in float64.
/// Decoding takes at most a few times the file's size.
pub const ONNX_FILE: InputKind = InputKind {
    what: "ONNX model file",
    limit: 64 << 20,
};

/// The largest tensor (elements) an ONNX policy may hold: a 2048 × 4096 matrix.
pub const MAX_TENSOR_ELEMENTS: usize = 1 << 23;

/// The ONNX IR version marvel writes (ONNX 1.8 and later read it).
pub const IR_VERSION: i64 = 7;
/// The operator set version marvel writes (ONNX 1.8 and later read it).
pub const OPSET_VERSION: i64 = 13;

/// Metadata keys of marvel's export: the policy kind (`linear`, `zero` or `mlp`), the Gaussian
/// `log_std` (a JSON list) and the state layout, which the graph alone cannot carry.
pub const META_KIND: &str = "marvel.kind";
pub const META_LOG_STD: &str = "marvel.log_std";
pub const META_STATE_LAYOUT: &str = "marvel.state_layout";

/// Errors of the ONNX reader and writer, each naming the file and, inside the graph, the node
/// and its operator.
#[derive(Debug, thiserror::Error)]
pub enum OnnxError {
    #[error("{path}: not a valid ONNX model (protobuf): {message}")]
    Decode { path: String, message: String },
    #[error("{path}: {message}")]
    Model { path: String, message: String },
    #[error("{path}: {node} ({op}): {message}")]
    Node {
        path: String,
        node: String,
        op: String,
        message: String,
    },
    #[error("cannot export the policy to ONNX: {0}")]
    Export(String),
    #[error("{path}: cannot write ONNX file: {message}")]
    Write { path: String, message: String },
}

/// Whether a policy file is an ONNX model: by its extension `.onnx`, or by its first byte
/// (a serialized `ModelProto` starts with field 1, `ir_version`, tag byte `0x08`; a JSON policy
/// starts with `{` or white space).
pub fn is_onnx(path: &Path, bytes: &[u8]) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("onnx"))
        || bytes.first() == Some(&0x08)
}

/// Builds the policy an ONNX model's bytes compute; `source` names the file in errors.
pub fn policy_from_bytes(bytes: &[u8], source: &str) -> Result<Policy, PolicyError> {
    let model = proto::ModelProto::decode(bytes).map_err(|e| OnnxError::Decode {
        path: source.to_string(),
        message: e.to_string(),
    })?;
    import::policy_from_model(&model, source)
}

/// Reads an ONNX policy file (at most [`ONNX_FILE`]'s limit).
pub fn load(path: &Path) -> Result<Policy, PolicyError> {
    let name = path.display().to_string();
    let bytes =
        crate::io::input::read_bytes(path, ONNX_FILE).map_err(|source| PolicyError::Read {
            path: name.clone(),
            source,
        })?;
    policy_from_bytes(&bytes, &name)
}

/// Writes `policy` as an ONNX model to `path` through [`crate::io::AtomicOutput`].
pub fn save(policy: &Policy, path: &Path, precision: Precision) -> Result<(), OnnxError> {
    let bytes = model_from_policy(policy, precision)?.encode_to_vec();
    crate::io::write_file(path, &bytes).map_err(|e| OnnxError::Write {
        path: path.display().to_string(),
        message: e.message().to_string(),
    })
}

#[cfg(test)]
mod tests;
