//! The runtime's one error type: every variant names what is wrong (field, tensor, input).

use alloc::string::String;
use alloc::vec::Vec;
use core::fmt;

use crate::config::Modality;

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
    /// A caller buffer (`arg`) is shorter than the call needs.
    BufferTooSmall {
        arg: &'static str,
        needed: usize,
        got: usize,
    },
    /// An input argument (`arg`) has the wrong length or an out-of-range value.
    InvalidInput {
        arg: &'static str,
        reason: &'static str,
    },
    /// An input argument (`arg`) holds a NaN or an infinity at `index`.
    NonFiniteInput { arg: &'static str, index: usize },
    /// The call needs a modality the model does not have, or was given one it does not have.
    ModalityAbsent { modality: Modality },
    /// The call needs an input (`arg`) that was not given.
    MissingInput { arg: &'static str },
    /// A session was used with a model other than the one it was sized for.
    ModelMismatch,
    /// A word of the text (the `position`-th, 0-based) is not in the model's vocabulary.
    UnknownWord { position: usize, word: WordBuf },
}

/// The first bytes of an unknown word, held inline so that reporting it allocates nothing.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct WordBuf {
    bytes: [u8; WordBuf::CAPACITY],
    len: u8,
}

impl WordBuf {
    /// Longest prefix kept, in bytes; longer words are cut at a character boundary.
    pub const CAPACITY: usize = 32;

    pub fn new(word: &str) -> Self {
        let mut len = word.len().min(Self::CAPACITY);
        while !word.is_char_boundary(len) {
            len -= 1;
        }
        let mut bytes = [0u8; Self::CAPACITY];
        bytes[..len].copy_from_slice(&word.as_bytes()[..len]);
        WordBuf {
            bytes,
            len: len as u8,
        }
    }

    pub fn as_str(&self) -> &str {
        // `new` only stores a prefix ending at a character boundary.
        core::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or("")
    }
}

impl fmt::Debug for WordBuf {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self.as_str(), f)
    }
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
            Error::BufferTooSmall { arg, needed, got } => {
                write!(f, "`{arg}` holds {got} values, the call needs {needed}")
            }
            Error::InvalidInput { arg, reason } => write!(f, "`{arg}`: {reason}"),
            Error::NonFiniteInput { arg, index } => {
                write!(f, "`{arg}` holds a non-finite value at element {index}")
            }
            Error::ModalityAbsent { modality } => {
                write!(f, "the model has no {modality:?} modality")
            }
            Error::MissingInput { arg } => write!(f, "the call needs `{arg}`"),
            Error::ModelMismatch => {
                write!(f, "this session was created for another model")
            }
            Error::UnknownWord { position, word } => write!(
                f,
                "word {position} ({:?}) is not in the vocabulary",
                word.as_str()
            ),
        }
    }
}

impl core::error::Error for Error {}
