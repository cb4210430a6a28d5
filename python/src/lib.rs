//! `mmvae._native`: the runtime and the simulator as Python classes over numpy arrays. The
//! Python half of the package (`python/mmvae/`) builds the Gymnasium environment, the evaluation
//! loop and the ONNX export on top; nothing Python-specific enters the runtime or sim crates.
//!
//! - [`arrays`]: numpy inputs checked for type, dtype and shape, with errors naming the argument.
//! - [`model`]: `Model`, a model file with its session: generate, caption, encode.
//! - [`episode`]: `Episode`, one unseen test scene executed step by step and judged.
//! - [`dataset`]: a dataset folder as numpy arrays.
#![forbid(unsafe_code)]

mod arrays;
mod dataset;
mod episode;
mod model;

use pyo3::prelude::*;

pyo3::create_exception!(
    _native,
    Error,
    pyo3::exceptions::PyValueError,
    "Bad input to the runtime or the simulator; the message names the argument."
);

/// A Python object from the JSON text of a serde value (one description of every struct: its
/// serde form, as in the files the CLI writes).
fn to_python<'py, T: serde::Serialize>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(|e| Error::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("Error", py.get_type::<Error>())?;
    m.add_class::<model::Model>()?;
    m.add_class::<episode::Episode>()?;
    m.add_function(wrap_pyfunction!(dataset::load_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(episode::presets, m)?)?;
    m.add("FORMAT_VERSION", mmvae_runtime::FORMAT_VERSION)?;
    m.add("VOCAB", mmvae_sim::language::VOCAB.to_vec())?;
    m.add("STEP_DIM", mmvae_sim::dataset::STEP_DIM)?;
    m.add("MAX_WORDS", mmvae_sim::language::MAX_SENTENCE_LEN)?;
    m.add("IMAGE_SIZE", mmvae_sim::camera::IMAGE_SIZE)?;
    m.add("DEFAULT_STEPS", mmvae_sim::success::DEFAULT_STEPS)?;
    m.add(
        "CURVE_THRESHOLDS",
        mmvae_sim::success::CURVE_THRESHOLDS.to_vec(),
    )?;
    Ok(())
}
