//! `Model`: a model file and its runtime session. Every call checks its arrays, copies them, and
//! computes with the GIL released; the session sits behind a mutex taken only while detached, so
//! threads sharing a model take turns and never wait for it while holding the GIL.

use std::path::PathBuf;
use std::sync::Mutex;

use mmvae_runtime::{GenerateOptions, Inputs, Model as Weights, ScoredDraws, Session};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

use crate::{arrays, to_python, Error};

fn runtime(e: mmvae_runtime::Error) -> PyErr {
    Error::new_err(e.to_string())
}

/// A model file loaded and checked once, with the buffers of its inference passes.
#[pyclass(module = "mmvae._native", frozen)]
pub struct Model {
    weights: Weights,
    session: Mutex<Session>,
}

/// The point estimate and variance `encode` returns.
type Latent<'py> = (Bound<'py, PyArray1<f32>>, Bound<'py, PyArray1<f32>>);

/// The `(value, steps)` of an optional trajectory argument.
type Trajectory = Option<(Vec<f32>, usize)>;

impl Model {
    fn of(weights: Weights) -> PyResult<Self> {
        let session = Session::new(&weights).map_err(runtime)?;
        Ok(Model {
            weights,
            session: Mutex::new(session),
        })
    }

    /// Runs `f` on the session with the GIL released.
    fn detached<T: Send>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&Weights, &mut Session) -> Result<T, mmvae_runtime::Error> + Send,
    ) -> PyResult<T> {
        py.detach(|| {
            // A panic inside a call poisons the lock; the runtime never panics, and a poisoned
            // session is still a sized one (every call rewrites what it reads).
            let mut session = self.session.lock().unwrap_or_else(|p| p.into_inner());
            f(&self.weights, &mut session)
        })
        .map_err(runtime)
    }

    /// `image` as the model's `(size, size, channels)` uint8 bytes; empty for `None`.
    fn image(&self, image: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<u8>> {
        let mut bytes = Vec::new();
        match (image, &self.weights.config().image) {
            (None, _) => {}
            (Some(obj), Some(c)) => {
                let shape = [Some(c.size), Some(c.size), Some(c.channels)];
                arrays::read(obj, "image", "uint8", &shape, &mut bytes)?;
            }
            (Some(_), None) => {
                return Err(Error::new_err(
                    "image: the model has no image modality; pass image=None",
                ))
            }
        }
        Ok(bytes)
    }

    /// Token ids of `instruction`: a sentence (tokenized by the model), a sequence of ids, or
    /// `None` (empty).
    fn tokens(&self, instruction: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<u32>> {
        let Some(obj) = instruction else {
            return Ok(Vec::new());
        };
        if let Ok(text) = obj.cast::<PyString>() {
            return self.tokenize(&text.to_cow()?);
        }
        let ids: Vec<i64> = obj
            .extract()
            .map_err(|_| Error::new_err("instruction must be a str or a sequence of token ids"))?;
        let words = self
            .weights
            .config()
            .language
            .as_ref()
            .map_or(0, |l| l.vocab.len());
        ids.iter()
            .map(|&id| match u32::try_from(id) {
                Ok(ok) if (ok as usize) < words => Ok(ok),
                _ => Err(Error::new_err(format!(
                    "instruction: token id {id} is outside the model's {words}-word vocabulary"
                ))),
            })
            .collect()
    }

    /// `trajectory` as `(steps, dim)` float32 values of this model.
    fn trajectory(&self, trajectory: Option<&Bound<'_, PyAny>>) -> PyResult<Trajectory> {
        let Some(obj) = trajectory else {
            return Ok(None);
        };
        let Some(c) = &self.weights.config().trajectory else {
            return Err(Error::new_err(
                "trajectory: the model has no trajectory modality; pass trajectory=None",
            ));
        };
        let mut values = Vec::new();
        let shape = arrays::read(
            obj,
            "trajectory",
            "float32",
            &[None, Some(c.dim)],
            &mut values,
        )?;
        Ok(Some((values, shape[0])))
    }
}

#[pymethods]
impl Model {
    /// Load a model file (the format of docs/model-format.md).
    #[new]
    fn new(path: PathBuf) -> PyResult<Self> {
        let bytes = std::fs::read(&path).map_err(|e| {
            let msg = format!("{}: {e}", path.display());
            match e.kind() {
                std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(msg),
                _ => PyOSError::new_err(msg),
            }
        })?;
        let weights = Weights::from_safetensors(&bytes)
            .map_err(|e| Error::new_err(format!("{}: {e}", path.display())))?;
        Self::of(weights)
    }

    /// A model from the bytes of a model file.
    #[staticmethod]
    fn from_bytes(data: &[u8]) -> PyResult<Self> {
        Self::of(Weights::from_safetensors(data).map_err(runtime)?)
    }

    /// The model's config (as stored in the file), its fingerprint and its session's size.
    #[getter]
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let info = PyDict::new(py);
        info.set_item("config", to_python(py, self.weights.config())?)?;
        info.set_item("fingerprint", self.weights.fingerprint())?;
        let bytes = self.session.lock().map_or(0, |s| s.workspace_bytes());
        info.set_item("workspace_bytes", bytes)?;
        Ok(info)
    }

    /// Image (+ instruction) -> trajectory `(steps, dim)` float32 in world units: `steps` rows
    /// (default: every step the decoder writes). `sample_seed`: decode one seeded sample instead
    /// of the point estimate; `scored_draws`: the best of that many instruction-scored draws
    /// (seeded by `draw_seed`).
    #[pyo3(signature = (image, instruction=None, steps=None, *, sample_seed=None, scored_draws=0, draw_seed=1))]
    #[allow(clippy::too_many_arguments)] // the Python signature, keyword arguments included
    fn generate<'py>(
        &self,
        py: Python<'py>,
        image: Option<&Bound<'py, PyAny>>,
        instruction: Option<&Bound<'py, PyAny>>,
        steps: Option<usize>,
        sample_seed: Option<u64>,
        scored_draws: u32,
        draw_seed: u64,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let Some(c) = &self.weights.config().trajectory else {
            return Err(Error::new_err(
                "the model has no trajectory modality to generate",
            ));
        };
        let (max_len, dim) = (c.max_len, c.dim);
        let steps = steps.unwrap_or(max_len);
        if !(1..=max_len).contains(&steps) {
            return Err(Error::new_err(format!(
                "steps: {steps} is outside 1..={max_len} (the model's trajectory max_len)"
            )));
        }
        let (image, tokens) = (self.image(image)?, self.tokens(instruction)?);
        let opts = GenerateOptions {
            sample_seed,
            scored_draws: ScoredDraws::of(scored_draws, draw_seed),
        };
        let mut out = vec![0f32; max_len * dim];
        self.detached(py, |w, s| s.generate(w, &image, &tokens, &mut out, &opts))?;
        out.truncate(steps * dim);
        let rows = Array2::from_shape_vec((steps, dim), out).expect("steps x dim values");
        Ok(rows.into_pyarray(py))
    }

    /// Trajectory `(steps, dim)` float32 (+ image) -> the instruction it carries out.
    #[pyo3(signature = (trajectory, image=None))]
    fn caption(
        &self,
        py: Python<'_>,
        trajectory: &Bound<'_, PyAny>,
        image: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<String> {
        let max_len = match &self.weights.config().language {
            Some(l) => l.max_len,
            None => {
                return Err(Error::new_err(
                    "the model has no language modality to caption",
                ))
            }
        };
        let (trajectory, image) = (self.trajectory(Some(trajectory))?, self.image(image)?);
        let (values, steps) = trajectory.expect("given");
        let mut ids = vec![0u32; max_len];
        let n = self.detached(py, |w, s| s.caption(w, &values, steps, &image, &mut ids))?;
        let words: Vec<&str> = ids[..n]
            .iter()
            .map(|&id| self.weights.word(id).unwrap_or("?"))
            .collect();
        Ok(words.join(" "))
    }

    /// Any non-empty subset of modalities -> the joint's point estimate and its variance, each
    /// `(latent_dim,)` float32.
    #[pyo3(signature = (image=None, trajectory=None, instruction=None))]
    fn encode<'py>(
        &self,
        py: Python<'py>,
        image: Option<&Bound<'py, PyAny>>,
        trajectory: Option<&Bound<'py, PyAny>>,
        instruction: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Latent<'py>> {
        let image = image.map(|i| self.image(Some(i))).transpose()?;
        let trajectory = self.trajectory(trajectory)?;
        let tokens = instruction.map(|t| self.tokens(Some(t))).transpose()?;
        let z = self.weights.config().latent_dim;
        let (mut mu, mut var) = (vec![0f32; z], vec![0f32; z]);
        self.detached(py, |w, s| {
            let inputs = Inputs {
                image: image.as_deref(),
                trajectory: trajectory.as_ref().map(|(v, n)| (&v[..], *n)),
                tokens: tokens.as_deref(),
            };
            s.encode(w, &inputs, &mut mu, &mut var)
        })?;
        Ok((mu.into_pyarray(py), var.into_pyarray(py)))
    }

    /// Token ids of a sentence (unknown words are an error naming the word).
    fn tokenize(&self, text: &str) -> PyResult<Vec<u32>> {
        let max_len = self
            .weights
            .config()
            .language
            .as_ref()
            .map_or(0, |l| l.max_len);
        let mut ids = vec![0u32; max_len];
        let n = self.weights.tokenize(text, &mut ids).map_err(runtime)?;
        ids.truncate(n);
        Ok(ids)
    }

    fn __repr__(&self) -> String {
        let c = self.weights.config();
        format!(
            "Model(mixing={:?}, latent_dim={}, fingerprint={:#018x})",
            c.mixing,
            c.latent_dim,
            self.weights.fingerprint()
        )
    }
}
