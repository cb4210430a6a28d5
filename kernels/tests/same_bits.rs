//! Every instruction set this CPU has gives the scalar path's bits, kernel by kernel, and the
//! scalar path holds to exact references (the fused-multiply-add chain of the product, f64
//! values of exp, erf and GELU).

use mmvae_kernels::activations::{
    bias_gelu_in_place, gelu_backward, layer_norm, relu_in_place, softmax_rows,
};
use mmvae_kernels::gemm::{gemm, gemm_gathered, pack_lhs, Accum, Gathered, Packed, Strided};
use mmvae_kernels::math::{erf, exp, gelu, gelu_grad};
use mmvae_kernels::reduce::{max, sum, sum_of_f64};
use mmvae_kernels::Isa;

/// Values over every branch-free range of the kernels: both clamps of erf and exp, signs, a few
/// exact zeros; a fixed sequence (no seed to pass).
fn varied(n: usize, phase: f32) -> Vec<f32> {
    (0..n)
        .map(|i| ((i as f32 + phase) * 0.731).sin() * 12.0 * (i % 7) as f32 / 6.0)
        .collect()
}

fn same_bits(what: &str, isa: Isa, got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len(), "{what} on {}", isa.name());
    if let Some(i) = (0..got.len()).find(|&i| got[i].to_bits() != want[i].to_bits()) {
        panic!(
            "{what} on {}: index {i}: {} against scalar {}",
            isa.name(),
            got[i],
            want[i]
        );
    }
}

/// The instruction sets to compare with scalar; prints which ones this CPU tested.
fn wide() -> Vec<Isa> {
    let isas: Vec<Isa> = Isa::available().into_iter().flatten().skip(1).collect();
    eprintln!(
        "instruction sets compared with scalar: {:?}",
        isas.iter().map(|i| i.name()).collect::<Vec<_>>()
    );
    isas
}

/// `f` run on a fresh copy of `input` for each instruction set, held to the scalar result.
fn check_in_place(what: &str, input: &[f32], f: impl Fn(Isa, &mut [f32])) {
    let mut want = input.to_vec();
    f(Isa::Scalar, &mut want);
    for isa in wide() {
        let mut got = input.to_vec();
        f(isa, &mut got);
        same_bits(what, isa, &got, &want);
    }
}

#[test]
fn activations_give_the_scalar_bits_on_every_instruction_set() {
    // lengths around every vector width: 1, partial vectors, several whole ones and a tail
    for n in [1, 3, 7, 8, 15, 16, 17, 37, 101] {
        let x = varied(n * 3, n as f32);
        check_in_place("relu", &x, relu_in_place);
        check_in_place("gelu", &x, |isa, v| bias_gelu_in_place(isa, v, &[]));
        let bias = varied(n, 0.5);
        check_in_place("bias_gelu", &x, |isa, v| bias_gelu_in_place(isa, v, &bias));
        check_in_place("softmax", &x[..n], |isa, v| softmax_rows(isa, v, n, 1.0));
        check_in_place("scaled softmax rows", &x, |isa, v| {
            softmax_rows(isa, v, n, 0.3)
        });
        let dy = varied(n * 3, 2.0);
        check_in_place("gelu_backward", &x, |isa, dx| {
            gelu_backward(isa, dx, &x, &dy)
        });
        let (w, b) = (varied(n, 3.0), varied(n, 4.0));
        check_in_place("layer_norm", &x, |isa, out| {
            layer_norm(isa, out, &x, &w, &b, 3, n)
        });
    }
}

#[test]
fn the_row_kernels_give_each_row_the_bits_it_has_alone() {
    // 1 to 9 rows: whole groups of rows, a group and some rows, rows alone; widths with tails
    for (rows, d) in [(1, 32), (3, 7), (4, 32), (5, 100), (8, 17), (9, 64)] {
        let x = varied(rows * d, d as f32);
        let (w, b) = (varied(d, 1.5), varied(d, 2.5));
        for isa in Isa::available().into_iter().flatten() {
            let mut out = vec![0.0; rows * d];
            layer_norm(isa, &mut out, &x, &w, &b, rows, d);
            for scale in [1.0, 0.25, -0.5] {
                let mut soft = x.clone();
                softmax_rows(isa, &mut soft, d, scale);
                for r in 0..rows {
                    let row = &x[r * d..][..d];
                    let mut alone = vec![0.0; d];
                    layer_norm(isa, &mut alone, row, &w, &b, 1, d);
                    same_bits("layer_norm row", isa, &out[r * d..][..d], &alone);
                    let mut alone = row.to_vec();
                    softmax_rows(isa, &mut alone, d, scale);
                    same_bits("softmax row", isa, &soft[r * d..][..d], &alone);
                }
            }
        }
    }
}

#[test]
fn the_slice_kernels_give_the_scalar_functions_bits() {
    let x = varied(203, 0.0);
    let mut y = x.clone();
    bias_gelu_in_place(Isa::detect(), &mut y, &[]);
    let scalar: Vec<f32> = x.iter().map(|&u| gelu(u)).collect();
    same_bits("gelu", Isa::detect(), &y, &scalar);
    let dy = varied(203, 1.0);
    let mut dx = vec![0.0; 203];
    gelu_backward(Isa::detect(), &mut dx, &x, &dy);
    let scalar: Vec<f32> = x.iter().zip(&dy).map(|(&u, &g)| g * gelu_grad(u)).collect();
    same_bits("gelu_backward", Isa::detect(), &dx, &scalar);
}

/// `out (m, n) [+]= a (m, k) @ b (k, n)` as the documented chain: `fma(a, b, acc)` over p in
/// order, from 0 or from `out`.
fn fma_chain(
    out: &mut [f32],
    ld_out: usize,
    a: (&[f32], usize),
    b: (&[f32], usize),
    add: bool,
    (m, k, n): (usize, usize, usize),
) {
    for i in 0..m {
        for j in 0..n {
            let mut acc = if add { out[i * ld_out + j] } else { 0.0 };
            for p in 0..k {
                acc = a.0[i * a.1 + p].mul_add(b.0[p * b.1 + j], acc);
            }
            out[i * ld_out + j] = acc;
        }
    }
}

#[test]
fn gemm_is_the_fma_chain_in_order_on_every_instruction_set() {
    for &(m, k, n) in &[
        (1, 1, 1),
        (3, 5, 2),
        (5, 7, 9),
        (17, 33, 25),
        (4, 64, 48),
        (64, 32, 100),
        (9, 48, 257),
        (7, 600, 20),
        (3, 0, 5),
        // one and two rows: their wide blocks, then the narrower ones
        (1, 40, 200),
        (2, 300, 130),
        (13, 520, 70),
        // the last 7 or 8 rows in two blocks
        (32, 40, 36),
        (14, 9, 17),
    ] {
        let (ld_a, ld_b, ld_o) = (k + 3, n + 2, n + 5);
        let a = varied(m * ld_a, 1.0);
        let b = varied(k * ld_b, 2.0);
        let start = varied(m * ld_o, 3.0);
        let mut packed = vec![0.0; m * k];
        pack_lhs(&mut packed, Strided { data: &a, ld: ld_a }, (m, k));
        for add in [false, true] {
            let mut want = start.clone();
            fma_chain(&mut want, ld_o, (&a, ld_a), (&b, ld_b), add, (m, k, n));
            let accum = if add { Accum::Add } else { Accum::Replace };
            for isa in Isa::available().into_iter().flatten() {
                let mut got = start.clone();
                let (sa, sb) = (
                    Strided { data: &a, ld: ld_a },
                    Strided { data: &b, ld: ld_b },
                );
                gemm(isa, &mut got, ld_o, sa, sb, accum, (m, k, n));
                same_bits(&format!("gemm {m}x{k}x{n} add={add}"), isa, &got, &want);
                let mut got = start.clone();
                let pa = Packed::new(&packed, k);
                gemm(isa, &mut got, ld_o, pa, sb, accum, (m, k, n));
                same_bits(
                    &format!("gemm packed {m}x{k}x{n} add={add}"),
                    isa,
                    &got,
                    &want,
                );
            }
        }
    }
}

#[test]
fn a_gathered_product_is_the_fma_chain_of_the_matrix_it_stands_for() {
    // output rows of 3 to 40 columns: padded, overlapping and whole vectors, several panels
    for &(m, k, row_len, rows) in &[
        (7, 9, 3, 4),
        (6, 20, 5, 3),
        (13, 17, 12, 2),
        (8, 30, 20, 3),
        (3, 50, 32, 2),
        (9, 4, 40, 1),
        (32, 20, 16, 2),
    ] {
        let (pitch, n) = (row_len + 3, row_len * rows);
        // taps out of order and overlapping, as a convolution's are
        let taps: Vec<u32> = (0..k)
            .map(|p| ((p * 37) % (2 * k) + p % 3) as u32)
            .collect();
        let reach = *taps.iter().max().unwrap() as usize;
        let data = varied(reach + rows * pitch, 4.0);
        // the matrix b stands for, written out
        let mut b = vec![0.0f32; k * n];
        for p in 0..k {
            for j in 0..n {
                b[p * n + j] = data[taps[p] as usize + (j / row_len) * pitch + j % row_len];
            }
        }
        let a = varied(m * k, 5.0);
        let mut packed = vec![0.0; m * k];
        pack_lhs(&mut packed, Strided { data: &a, ld: k }, (m, k));
        let start = varied(m * n, 6.0);
        for add in [false, true] {
            let mut want = start.clone();
            fma_chain(&mut want, n, (&a, k), (&b, n), add, (m, k, n));
            let accum = if add { Accum::Add } else { Accum::Replace };
            for isa in Isa::available().into_iter().flatten() {
                let mut got = start.clone();
                let g = Gathered {
                    data: &data,
                    taps: &taps,
                    row_len,
                    pitch,
                };
                let sa = Strided { data: &a, ld: k };
                gemm_gathered(isa, &mut got, n, sa, g, accum, (m, k, n));
                let what = format!("gemm_gathered {m}x{k}x{row_len}x{rows} add={add}");
                same_bits(&what, isa, &got, &want);
                let mut got = start.clone();
                let pa = Packed::new(&packed, k);
                gemm_gathered(isa, &mut got, n, pa, g, accum, (m, k, n));
                same_bits(&format!("{what}, a packed"), isa, &got, &want);
            }
        }
    }
}

#[test]
fn exp_is_within_3e_7_relative_of_the_exact_value_and_keeps_nan() {
    assert_eq!(exp(0.0), 1.0);
    let mut worst = 0.0f64;
    for i in -86_990..=87_990 {
        let x = i as f32 * 1e-3;
        let exact = f64::from(x).exp();
        worst = worst.max((f64::from(exp(x)) - exact).abs() / exact);
    }
    assert!(worst < 3e-7, "max relative error {worst:e}");
    assert_eq!(exp(-1e30), exp(-87.0));
    assert_eq!(exp(1e30), exp(88.0));
    assert!(exp(f32::NAN).is_nan());
}

#[test]
fn erf_is_within_5e_7_of_the_exact_value() {
    let mut worst = 0.0f64;
    for i in -60_000..=60_000 {
        let x = i as f32 * 1e-4;
        worst = worst.max((f64::from(erf(x)) - libm::erf(f64::from(x))).abs());
    }
    assert!(worst < 5e-7, "max |error| {worst:e}");
    assert_eq!(erf(100.0), erf(4.0));
    assert!(erf(f32::NAN).is_nan());
}

#[test]
fn gelu_and_its_derivative_follow_the_normal_cdf() {
    let mut worst = (0.0f64, 0.0f64);
    for i in -8_000..=8_000 {
        let u = i as f32 * 1e-3;
        let v = f64::from(u);
        let cdf = 0.5 * (1.0 + libm::erf(v / 2f64.sqrt()));
        let pdf = (-0.5 * v * v).exp() / (2.0 * std::f64::consts::PI).sqrt();
        worst.0 = worst.0.max((f64::from(gelu(u)) - v * cdf).abs());
        worst.1 = worst
            .1
            .max((f64::from(gelu_grad(u)) - (cdf + v * pdf)).abs());
    }
    assert!(worst.0 < 4e-6 && worst.1 < 2e-6, "{worst:?}");
}

#[test]
fn a_scaled_softmax_is_the_softmax_of_the_rounded_products() {
    let x = varied(7 * 37, 1.5);
    for scale in [0.25f32, 0.3, 1.0, 3.7, -0.5, 0.0] {
        let mut want: Vec<f32> = x.iter().map(|&v| v * scale).collect();
        softmax_rows(Isa::Scalar, &mut want, 37, 1.0);
        for isa in Isa::available().into_iter().flatten() {
            let mut got = x.clone();
            softmax_rows(isa, &mut got, 37, scale);
            same_bits(&format!("softmax_rows scale {scale}"), isa, &got, &want);
        }
    }
}

#[test]
fn softmax_of_one_value_is_exactly_one() {
    let mut x = [123.0f32];
    softmax_rows(Isa::detect(), &mut x, 1, 1.0);
    assert_eq!(x, [1.0]);
    let mut y = [1.0f32, 2.0, 3.0];
    softmax_rows(Isa::detect(), &mut y, 3, 1.0);
    let total: f64 = [1.0f64, 2.0, 3.0].iter().map(|v| v.exp()).sum();
    for (got, v) in y.iter().zip([1.0f64, 2.0, 3.0]) {
        assert!((f64::from(*got) - v.exp() / total).abs() < 1e-7);
    }
}

#[test]
fn sums_add_lanes_pairwise_then_the_tail() {
    // 2^24 + 1 is not an f32: added one at a time, the two ones would both be lost; lanes 1
    // and 9 hold them, and they meet (as 2) before lane 0's 2^24.
    let mut x = [0.0f32; 18];
    x[0] = 16_777_216.0;
    x[1] = 1.0;
    x[9] = 1.0;
    assert_eq!(sum(&x), 16_777_218.0);
    assert_eq!(x.iter().sum::<f32>(), 16_777_216.0);
    let y: [f32; 37] = core::array::from_fn(|i| i as f32);
    assert_eq!(sum(&y), 666.0);
    assert_eq!(sum(&[]), 0.0);
    assert_eq!(sum_of_f64(&y, &y, |v, _| f64::from(v)), 666.0);
    let mut z: [f32; 37] = core::array::from_fn(|i| -(i as f32));
    assert_eq!(max(&z), 0.0);
    z[36] = 6.0;
    assert_eq!(max(&z), 6.0);
    assert_eq!(max(&[]), f32::NEG_INFINITY);
}
