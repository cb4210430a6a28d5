//! LayerNorm over the last dimension (biased variance, eps inside the square root, as torch).

/// LayerNorm eps of every transformer layer (torch's default).
pub const LAYER_NORM_EPS: f32 = 1e-5;

/// `out (rows, d) = (x - mean) / sqrt(var + eps) · weight + bias`, each row on its own.
pub fn layer_norm(out: &mut [f32], x: &[f32], weight: &[f32], bias: &[f32], rows: usize, d: usize) {
    let (weight, bias) = (&weight[..d], &bias[..d]);
    for (o, xr) in out[..rows * d]
        .chunks_exact_mut(d)
        .zip(x[..rows * d].chunks_exact(d))
    {
        let mean = xr.iter().sum::<f32>() / d as f32;
        let var = xr.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
        let inv = 1.0 / libm::sqrtf(var + LAYER_NORM_EPS);
        for (((oi, &xi), &w), &b) in o.iter_mut().zip(xr).zip(weight).zip(bias) {
            *oi = (xi - mean) * inv * w + b;
        }
    }
}
