//! The runtime's one error type: every variant names what is wrong (field, tensor, input).

use alloc::string::String;
use alloc::vec::Vec;
use core::fmt;

/// Everything that can go wrong in the runtime. No variant is ever produced by a panic.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// The model config is not valid JSON or lacks/mistypes a field (`detail` says which).
    ConfigParse { detail: String },
    /// A config field holds a value outside what the model can use.
    ConfigInvalid { field: &'static str, reason: String },
    /// The file's major format version is not the one this runtime reads.
    UnsupportedVersion {
        found: String,
        supported: &'static str,
    },
    /// The safetensors container itself is malformed (header, offsets, size).
    Container { detail: String },
    /// The `__metadata__` block lacks the config key.
    MissingConfig,
    /// A tensor the config requires is absent.
    MissingTensor { name: String },
    /// A tensor is present that the config does not describe.
    UnexpectedTensor { name: String },
    /// A tensor has the wrong shape.
    ShapeMismatch {
        name: String,
        expected: Vec<usize>,
        got: Vec<usize>,
    },
    /// A tensor has a dtype other than f32.
    DtypeMismatch { name: String, got: String },
    /// A tensor holds a NaN or an infinity.
    NonFinite { name: String, index: usize },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::ConfigParse { detail } => write!(f, "model config: {detail}"),
            Error::ConfigInvalid { field, reason } => {
                write!(f, "model config field `{field}`: {reason}")
            }
            Error::UnsupportedVersion { found, supported } => write!(
                f,
                "model format version {found} is not supported (this runtime reads {supported}.x)"
            ),
            Error::Container { detail } => write!(f, "safetensors container: {detail}"),
            Error::MissingConfig => write!(f, "the file has no `{}` metadata", crate::CONFIG_KEY),
            Error::MissingTensor { name } => write!(f, "tensor `{name}` is missing"),
            Error::UnexpectedTensor { name } => {
                write!(f, "tensor `{name}` is not part of this config")
            }
            Error::ShapeMismatch {
                name,
                expected,
                got,
            } => write!(
                f,
                "tensor `{name}` has shape {got:?}, expected {expected:?}"
            ),
            Error::DtypeMismatch { name, got } => {
                write!(f, "tensor `{name}` has dtype {got}, expected F32")
            }
            Error::NonFinite { name, index } => {
                write!(
                    f,
                    "tensor `{name}` holds a non-finite value at element {index}"
                )
            }
        }
    }
}

impl core::error::Error for Error {}
