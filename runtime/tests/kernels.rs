//! Every kernel against a naive reference at the `Close` tolerance, on seeded random inputs.

//! Each runs on every instruction set this CPU has (`isas`).

use mmvae_runtime::kernels::activations::{bias_gelu_in_place, layer_norm, softmax_rows};
use mmvae_runtime::kernels::attention::{attention, attention_scratch};
use mmvae_runtime::kernels::conv::{
    conv2d, conv2d_phases, conv2d_scratch, conv2d_taps, conv2d_weights, pixels_to_phases,
    split_phases, ConvDims,
};
use mmvae_runtime::kernels::gemm::{gemm, Accum, Strided};
use mmvae_runtime::kernels::linear::linear;
use mmvae_runtime::kernels::positional::positional_encoding;
use mmvae_runtime::kernels::spatial::spatial_softmax;
use mmvae_runtime::kernels::Isa;
use mmvae_runtime::rng::Rng;
use mmvae_testkit::tolerance::{close_enough, Tolerance};

fn random(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = Rng::new(seed);
    (0..n).map(|_| (2.0 * rng.uniform() - 1.0) as f32).collect()
}

fn isas() -> impl Iterator<Item = Isa> {
    Isa::available().into_iter().flatten()
}

fn check(name: &str, got: &[f32], reference: &[f32]) {
    close_enough(name, got, reference, Tolerance::Close).unwrap();
}

/// `(m, n)` of `lhs (m, k) @ rhs`, rhs read through `b(p, j)`, in f64.
fn naive_product(
    a: &[f32],
    lda: usize,
    b: impl Fn(usize, usize) -> f32,
    m: usize,
    k: usize,
    n: usize,
) -> Vec<f32> {
    let mut out = vec![0.0; m * n];
    for i in 0..m {
        for j in 0..n {
            out[i * n + j] = (0..k)
                .map(|p| f64::from(a[i * lda + p]) * f64::from(b(p, j)))
                .sum::<f64>() as f32;
        }
    }
    out
}

#[test]
fn gemm_matches_the_naive_product_with_strides_and_keeps_to_its_columns() {
    for &(m, k, n) in &[
        (1, 1, 1),
        (3, 5, 2),
        (17, 33, 9),
        (64, 32, 100),
        (100, 48, 256),
    ] {
        let (ld_a, ld_b) = (k + 3, n + 2);
        let a = random(m * ld_a, 1);
        let b = random(k * ld_b, 2);
        let reference = naive_product(&a, ld_a, |p, j| b[p * ld_b + j], m, k, n);
        let ld_out = n + 1;
        for isa in isas() {
            let mut out = vec![7.0; m * ld_out];
            let lhs = Strided { data: &a, ld: ld_a };
            let rhs = Strided { data: &b, ld: ld_b };
            gemm(isa, &mut out, ld_out, lhs, rhs, Accum::Replace, (m, k, n));
            let got: Vec<f32> = out.chunks(ld_out).flat_map(|r| r[..n].to_vec()).collect();
            check(
                &format!("gemm {m}x{k}x{n} {}", isa.name()),
                &got,
                &reference,
            );
            assert!(
                out.chunks(ld_out).all(|r| r[n] == 7.0),
                "gemm wrote past its columns"
            );
        }
    }
}

#[test]
fn linear_adds_the_bias_to_x_times_w() {
    let (m, k, n) = (5, 7, 3);
    let (x, w_t, b) = (random(m * k, 3), random(k * n, 4), random(n, 5));
    let mut reference = naive_product(&x, k, |p, j| w_t[p * n + j], m, k, n);
    for (i, v) in reference.iter_mut().enumerate() {
        *v += b[i % n];
    }
    for isa in isas() {
        let mut out = vec![0.0; m * n];
        linear(isa, &mut out, &x, &w_t, &b, m, k, n);
        check("linear", &out, &reference);
    }
}

#[test]
fn layer_norm_rows_have_zero_mean_unit_variance_before_the_affine() {
    let (rows, d) = (4, 10);
    let x = random(rows * d, 6);
    let (w, b) = (random(d, 7), random(d, 8));
    let mut out = vec![0.0; rows * d];
    layer_norm(Isa::detect(), &mut out, &x, &w, &b, rows, d);
    let reference: Vec<f32> = x
        .chunks(d)
        .flat_map(|r| {
            let mean = r.iter().map(|&v| f64::from(v)).sum::<f64>() / d as f64;
            let var = r
                .iter()
                .map(|&v| (f64::from(v) - mean).powi(2))
                .sum::<f64>()
                / d as f64;
            (0..d).map(move |i| ((f64::from(r[i]) - mean) / (var + 1e-5).sqrt()) as f32)
        })
        .enumerate()
        .map(|(i, v)| v * w[i % d] + b[i % d])
        .collect();
    check("layer_norm", &out, &reference);
}

#[test]
fn bias_gelu_is_u_times_the_normal_cdf_of_u_plus_bias() {
    // 27 rows of 3, each row plus the bias (0.5, 0, -1)
    let bias = [0.5f32, 0.0, -1.0];
    let mut x: Vec<f32> = (-40..=40).map(|i| i as f32 * 0.15).collect();
    let reference: Vec<f32> = x
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            let u = f64::from(v + bias[i % 3]);
            (0.5 * u * (1.0 + libm::erf(u / 2f64.sqrt()))) as f32
        })
        .collect();
    bias_gelu_in_place(Isa::detect(), &mut x, &bias);
    check("bias_gelu", &x, &reference);
}

#[test]
fn softmax_of_one_value_is_exactly_one() {
    let mut x = [123.0f32, 9.0];
    softmax_rows(Isa::detect(), &mut x[..1], 1, 1.0);
    assert_eq!(x, [1.0, 9.0]);
    let mut y = [1.0f32, 2.0, 3.0];
    softmax_rows(Isa::detect(), &mut y, 3, 1.0);
    let e: Vec<f32> = [1.0f64, 2.0, 3.0]
        .iter()
        .map(|v| v.exp() / (1f64.exp() + 2f64.exp() + 3f64.exp()))
        .map(|v| v as f32)
        .collect();
    check("softmax", &y, &e);
}

/// Naive multi-head attention over the first `tk` keys, in f64.
fn naive_attention(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    tq: usize,
    tk: usize,
    d: usize,
    heads: usize,
) -> Vec<f32> {
    let dh = d / heads;
    let mut out = vec![0.0; tq * d];
    for h in 0..heads {
        for i in 0..tq {
            let s: Vec<f64> = (0..tk)
                .map(|j| {
                    (0..dh)
                        .map(|c| {
                            f64::from(q[i * d + h * dh + c]) * f64::from(k[j * d + h * dh + c])
                        })
                        .sum::<f64>()
                        / (dh as f64).sqrt()
                })
                .collect();
            let max = s.iter().cloned().fold(f64::MIN, f64::max);
            let e: Vec<f64> = s.iter().map(|x| (x - max).exp()).collect();
            let sum: f64 = e.iter().sum();
            for c in 0..dh {
                out[i * d + h * dh + c] = (0..tk)
                    .map(|j| e[j] / sum * f64::from(v[j * d + h * dh + c]))
                    .sum::<f64>() as f32;
            }
        }
    }
    out
}

#[test]
fn attention_matches_the_naive_reference_and_ignores_masked_keys() {
    let (tq, tk, d, heads) = (7, 5, 8, 2);
    let (q, k, mut v) = (random(tq * d, 9), random(tq * d, 10), random(tq * d, 11));
    let mut scratch = vec![0.0; attention_scratch(tq, tq, d, heads)];
    let mut out = vec![0.0; tq * d];
    attention(
        &mut out,
        &q,
        &k,
        &v,
        Isa::detect(),
        &mut scratch,
        tq,
        tk,
        d,
        heads,
    );
    check(
        "attention",
        &out,
        &naive_attention(&q, &k, &v, tq, tk, d, heads),
    );
    // Keys past tk are masked: changing their values changes nothing.
    v[tk * d..].fill(1e6);
    let mut again = vec![0.0; tq * d];
    attention(
        &mut again,
        &q,
        &k,
        &v,
        Isa::detect(),
        &mut scratch,
        tq,
        tk,
        d,
        heads,
    );
    assert_eq!(again, out);
}

/// `relu`: the input's ReLU taken as [`split_phases`] copies it, against the chain over the
/// rectified input (`v < 0 ? 0 : v`).
fn check_conv(dims: ConvDims, relu: bool) {
    let (c, side, o, k, st, p) = (
        dims.channels,
        dims.side,
        dims.out,
        dims.kernel,
        dims.stride,
        dims.padding,
    );
    let os = dims.out_side();
    let x = random(c * side * side, 12);
    let w = random(o * c * k * k, 13);
    let b = random(o, 14);
    // what the convolution sees: the input, or its ReLU
    let seen: Vec<f32> = match relu {
        true => x.iter().map(|&v| if v < 0.0 { 0.0 } else { v }).collect(),
        false => x.clone(),
    };
    // the phases start as garbage: splitting writes every value, the padding's zeros too
    let mut phases = vec![f32::NAN; conv2d_phases(&dims)];
    let mut scratch = vec![0.0; conv2d_scratch(&dims)];
    let taps = conv2d_taps(&dims);
    let packed = conv2d_weights(&w, &dims);
    // every value is its bias, then fma(w, x, acc) over (in, ki, kj) in order, zeros included
    let mut chain = vec![0.0f32; o * os * os];
    for oc in 0..o {
        for oy in 0..os {
            for ox in 0..os {
                let mut acc = b[oc];
                for ci in 0..c {
                    for ki in 0..k {
                        for kj in 0..k {
                            let (y, xx) = (
                                (oy * st + ki).wrapping_sub(p),
                                (ox * st + kj).wrapping_sub(p),
                            );
                            let v = if y < side && xx < side {
                                seen[(ci * side + y) * side + xx]
                            } else {
                                0.0
                            };
                            acc = w[((oc * c + ci) * k + ki) * k + kj].mul_add(v, acc);
                        }
                    }
                }
                chain[(oc * os + oy) * os + ox] = acc;
            }
        }
    }
    let mut out = vec![0.0; o * os * os];
    for isa in Isa::available().into_iter().flatten() {
        out.fill(f32::NAN);
        split_phases(isa, &mut phases, &x, relu, &dims);
        conv2d(
            &mut out,
            &phases,
            &packed,
            &b,
            &taps,
            isa,
            &mut scratch,
            &dims,
        );
        let differs = (0..out.len()).find(|&i| out[i].to_bits() != chain[i].to_bits());
        assert_eq!(
            differs,
            None,
            "conv2d {dims:?} (relu {relu}) on {} is not the chain",
            isa.name()
        );
    }
    let mut reference = vec![0.0; o * os * os];
    for oc in 0..o {
        for oy in 0..os {
            for ox in 0..os {
                let mut acc = f64::from(b[oc]);
                for ci in 0..c {
                    for ki in 0..k {
                        for kj in 0..k {
                            let (y, xx) = (
                                (oy * st + ki) as i64 - p as i64,
                                (ox * st + kj) as i64 - p as i64,
                            );
                            if (0..side as i64).contains(&y) && (0..side as i64).contains(&xx) {
                                acc += f64::from(w[((oc * c + ci) * k + ki) * k + kj])
                                    * f64::from(
                                        seen[ci * side * side + y as usize * side + xx as usize],
                                    );
                            }
                        }
                    }
                }
                reference[(oc * os + oy) * os + ox] = acc as f32;
            }
        }
    }
    check(&format!("conv2d {dims:?}"), &out, &reference);
}

/// Some of `dims`' shapes twice, with the input's ReLU taken as it is split.
fn check_convs(dims: &[ConvDims]) {
    for (i, &d) in dims.iter().enumerate() {
        check_conv(d, false);
        if i % 2 == 0 {
            check_conv(d, true);
        }
    }
}

#[test]
fn conv2d_is_the_fma_chain_of_a_direct_convolution_on_every_instruction_set() {
    let d = |channels, side, out, kernel, stride, padding| ConvDims {
        channels,
        side,
        out,
        kernel,
        stride,
        padding,
    };
    check_convs(&[
        d(3, 9, 4, 4, 2, 1),
        d(2, 8, 3, 3, 1, 0),
        d(2, 7, 3, 3, 3, 2),
        d(1, 5, 2, 5, 1, 4),
        // the shipped models' layers, and output sides around the vector widths
        d(5, 64, 16, 4, 2, 1),
        d(16, 32, 32, 4, 2, 1),
        d(32, 16, 32, 3, 1, 1),
        d(32, 8, 32, 4, 2, 1),
        d(3, 24, 7, 4, 2, 1),
        d(2, 40, 5, 3, 2, 1),
    ]);
}

/// The pixels written into phases that hold the other channels already are, bit for bit, the
/// phases of the whole image in [0, 1]: what a session's first convolution reads.
#[test]
fn pixels_go_where_splitting_their_image_puts_them() {
    let mut rng = Rng::new(21);
    for (channels, extra, side, kernel, stride, padding) in [
        (3, 2, 64, 4, 2, 1),
        (3, 0, 9, 3, 1, 1),
        (1, 2, 7, 3, 3, 2),
        (3, 2, 10, 5, 2, 0),
    ] {
        let dims = ConvDims {
            channels: channels + extra,
            side,
            out: 2,
            kernel,
            stride,
            padding,
        };
        let plane = side * side;
        let pixels: Vec<u8> = (0..plane * channels)
            .map(|_| (rng.uniform() * 256.0) as u8)
            .collect();
        let mut image = random(dims.channels * plane, 22);
        for (i, &v) in pixels.iter().enumerate() {
            let (p, c) = (i / channels, i % channels);
            image[c * plane + p] = f32::from(v) / 255.0;
        }
        for isa in isas() {
            let mut whole = vec![0.0; conv2d_phases(&dims)];
            split_phases(isa, &mut whole, &image, false, &dims);
            // the session's start: the other channels, the pixels' planes blank
            let mut blank = image.clone();
            blank[..channels * plane].fill(f32::NAN);
            let mut phases = vec![0.0; conv2d_phases(&dims)];
            split_phases(isa, &mut phases, &blank, false, &dims);
            pixels_to_phases(&mut phases, &pixels, channels, &dims);
            let differs = (0..whole.len()).find(|&i| whole[i].to_bits() != phases[i].to_bits());
            assert_eq!(differs, None, "{dims:?} on {}", isa.name());
        }
    }
}

#[test]
fn spatial_softmax_finds_a_peak() {
    // One channel, 5x5, a sharp peak at row 1, column 4: expected (x, y) = (1, -0.5).
    let mut map = vec![0.0; 25];
    map[5 + 4] = 50.0;
    let mut out = [0.0; 2];
    spatial_softmax(Isa::detect(), &mut out, &mut map, 1, 5);
    check("spatial_softmax", &out, &[1.0, -0.5]);
}

#[test]
fn positional_encoding_follows_the_formula() {
    let (rows, d) = (100, 6);
    let mut pe = vec![0.0; rows * d];
    positional_encoding(&mut pe, rows, d);
    assert_eq!(&pe[..6], &[0.0, 1.0, 0.0, 1.0, 0.0, 1.0]);
    let t = 73.0f64;
    let expected: Vec<f32> = (0..d)
        .map(|i| {
            let a = t / 10000f64.powf((i - i % 2) as f64 / d as f64);
            if i % 2 == 0 { a.sin() } else { a.cos() }.to_owned() as f32
        })
        .collect();
    check("pe[73]", &pe[73 * d..74 * d], &expected);
}
