//! numpy inputs: the type, dtype and shape checked before anything runs, each error naming the
//! argument and what it got, then the values copied in C order (any strides).

use numpy::{
    Element, PyArrayDescrMethods, PyReadonlyArrayDyn, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;

use crate::Error;

/// `obj` as a numpy array of `T` (named `dtype` in messages) whose shape matches `shape` (`None`:
/// any length in that axis), its values written into `out` in C order. Returns the shape.
pub fn read<T: Element + Copy>(
    obj: &Bound<'_, PyAny>,
    arg: &str,
    dtype: &str,
    shape: &[Option<usize>],
    out: &mut Vec<T>,
) -> PyResult<Vec<usize>> {
    let py = obj.py();
    let array = obj.cast::<PyUntypedArray>().map_err(|_| {
        let got = obj
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_else(|_| "?".into());
        PyTypeError::new_err(format!(
            "{arg} must be a numpy.ndarray of {dtype}, got {got}"
        ))
    })?;
    if !array.dtype().is_equiv_to(&numpy::dtype::<T>(py)) {
        return Err(PyTypeError::new_err(format!(
            "{arg} must have dtype {dtype}, got {} (convert it with .astype(numpy.{dtype}))",
            array.dtype().str()?
        )));
    }
    let got = array.shape().to_vec();
    let fits = got.len() == shape.len()
        && got
            .iter()
            .zip(shape)
            .all(|(&g, want)| want.is_none_or(|w| w == g));
    if !fits {
        let want: Vec<String> = shape
            .iter()
            .map(|w| w.map_or("n".to_string(), |w| w.to_string()))
            .collect();
        let got: Vec<String> = got.iter().map(usize::to_string).collect();
        return Err(Error::new_err(format!(
            "{arg} has shape ({}), expected ({})",
            got.join(", "),
            want.join(", ")
        )));
    }
    let values: PyReadonlyArrayDyn<'_, T> = obj.extract()?;
    out.clear();
    match values.as_slice() {
        Ok(contiguous) => out.extend_from_slice(contiguous),
        Err(_) => out.extend(values.as_array().iter().copied()),
    }
    Ok(got)
}
