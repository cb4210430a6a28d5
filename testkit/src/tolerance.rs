//! Named tolerance levels and the one comparison every parity test uses (after tract's).
//!
//! `close_enough` passes when `|a - b| <= atol + rtol · |reference|` for every element; its
//! error names the tensor, the first outlier (index, both values) and how many elements fail.

/// How close two results must be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Tolerance {
    /// Bit-identical: the runtime against itself (same build, same inputs).
    Exact,
    /// Kernels against their naive f32 references (reordered sums): 1e-5 abs + 1e-5 rel.
    Close,
    /// Runtime against another framework on the same weights (the 1e-5 relative),
    /// with 1e-6 absolute for values near zero.
    Parity,
    /// Any other level: (atol, rtol).
    Custom { atol: f32, rtol: f32 },
}

impl Tolerance {
    pub fn atol_rtol(self) -> (f32, f32) {
        match self {
            Tolerance::Exact => (0.0, 0.0),
            Tolerance::Close => (1e-5, 1e-5),
            Tolerance::Parity => (1e-6, 1e-5),
            Tolerance::Custom { atol, rtol } => (atol, rtol),
        }
    }
}

/// Compare `got` against `reference` element-wise at `tol`; `name` labels the error.
pub fn close_enough(
    name: &str,
    got: &[f32],
    reference: &[f32],
    tol: Tolerance,
) -> Result<(), String> {
    if got.len() != reference.len() {
        return Err(format!(
            "{name}: {} values, reference has {}",
            got.len(),
            reference.len()
        ));
    }
    let (atol, rtol) = tol.atol_rtol();
    let ok = |a: f32, r: f32| {
        if tol == Tolerance::Exact {
            a.to_bits() == r.to_bits()
        } else {
            (a.is_nan() && r.is_nan()) || (a - r).abs() <= atol + rtol * r.abs()
        }
    };
    let mut bad = got
        .iter()
        .zip(reference)
        .enumerate()
        .filter(|(_, (a, r))| !ok(**a, **r));
    match bad.next() {
        None => Ok(()),
        Some((i, (a, r))) => Err(format!(
            "{name}: element {i} is {a:e}, reference {r:e} (|diff| {:e}, allowed {:e}); {} outliers of {}",
            (a - r).abs(),
            atol + rtol * r.abs(),
            1 + bad.count(),
            got.len()
        )),
    }
}
