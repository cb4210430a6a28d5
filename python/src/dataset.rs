//! A dataset folder (`mmvae data gen`, docs/dataset-format.md) as numpy arrays, read by the
//! simulator's own reader, so Python sees exactly what the trainer trains on.

use std::path::PathBuf;

use mmvae_sim::dataset::{Dataset, STEP_DIM};
use numpy::ndarray::{Array1, Array2, Array3, Array4};
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{to_python, Error};

/// `{images (N, S, S, 3) uint8, trajectories (N, T, 4) float32 (each padded with its last
/// step), lengths (N,) int64, tokens (N, L) int64 (0-padded), instructions [str], scenes [dict],
/// meta dict}`; T and L are the dataset's stored maxima.
#[pyfunction]
pub fn load_dataset(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    let (meta, samples) = py
        .detach(|| {
            let dataset = Dataset::open(&path)?;
            let samples = dataset.load_all()?;
            Ok::<_, mmvae_sim::dataset::DatasetError>((dataset.meta, samples))
        })
        .map_err(|e| Error::new_err(e.to_string()))?;
    let (n, side) = (samples.len(), meta.image_size);
    let (t, l) = (meta.max_traj_len, meta.max_sentence_len);
    let mut images = Vec::with_capacity(n * side * side * 3);
    let mut trajectories = Vec::with_capacity(n * t * STEP_DIM);
    let mut tokens = Array2::<i64>::zeros((n, l));
    let mut lengths = Array1::<i64>::zeros(n);
    let (instructions, scenes) = (
        pyo3::types::PyList::empty(py),
        pyo3::types::PyList::empty(py),
    );
    for (i, s) in samples.iter().enumerate() {
        images.extend_from_slice(&s.image);
        let last = s.trajectory.last().copied().unwrap_or([0.0; STEP_DIM]);
        for k in 0..t {
            trajectories.extend_from_slice(s.trajectory.get(k).unwrap_or(&last));
        }
        lengths[i] = s.trajectory.len() as i64;
        for (k, &id) in s.tokens.iter().enumerate().take(l) {
            tokens[[i, k]] = i64::from(id);
        }
        let words = mmvae_sim::language::words(&s.tokens).map_err(Error::new_err)?;
        instructions.append(words.join(" "))?;
        scenes.append(to_python(py, &s.scene)?)?;
    }
    let images = Array4::from_shape_vec((n, side, side, 3), images)
        .map_err(|e| Error::new_err(format!("{}: images: {e}", path.display())))?;
    let trajectories = Array3::from_shape_vec((n, t, STEP_DIM), trajectories)
        .map_err(|e| Error::new_err(format!("{}: trajectories: {e}", path.display())))?;
    let out = PyDict::new(py);
    out.set_item("images", images.into_pyarray(py))?;
    out.set_item("trajectories", trajectories.into_pyarray(py))?;
    out.set_item("lengths", lengths.into_pyarray(py))?;
    out.set_item("tokens", tokens.into_pyarray(py))?;
    out.set_item("instructions", instructions)?;
    out.set_item("scenes", scenes)?;
    out.set_item("meta", to_python(py, &meta)?)?;
    Ok(out)
}
