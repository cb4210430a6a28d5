//! Sinusoidal positional encodings: `pe[t, 2k] = sin(t / 10000^(2k/d))`, `pe[t, 2k+1] = cos(..)`.

/// `out (rows, d)` = the encodings of positions `0..rows`.
///
/// Computed in f64 and rounded once: the angle reaches `rows` radians, where f32 arithmetic
/// would already lose the 1e-6 relative accuracy parity needs.
pub fn positional_encoding(out: &mut [f32], rows: usize, d: usize) {
    for (t, row) in out[..rows * d].chunks_exact_mut(d).enumerate() {
        for (i, v) in row.iter_mut().enumerate() {
            let two_k = (i - i % 2) as f64;
            let angle = t as f64 / libm::pow(10000.0, two_k / d as f64);
            *v = if i % 2 == 0 {
                libm::sin(angle)
            } else {
                libm::cos(angle)
            } as f32;
        }
    }
}
