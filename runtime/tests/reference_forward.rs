//! The whole generate pass against an independent, naive f64 reading of docs/model-format.md
//! (image encoder with CoordConv and spatial softmax, language encoder, PoE with the prior,
//! trajectory decoder), on the fixture model with random weights.

mod common;

use std::collections::HashMap;

use mmvae_runtime::synth::{random_tensors, safetensors_bytes};
use mmvae_runtime::{GenerateOptions, Model, Session};
use mmvae_testkit::tolerance::{close_enough, Tolerance};

type W = HashMap<String, Vec<f64>>;
type M = Vec<Vec<f64>>; // rows

fn lin(w: &W, p: &str, x: &M) -> M {
    let (wt, b) = (&w[&format!("{p}.weight")], &w[&format!("{p}.bias")]);
    let out = b.len();
    let inp = wt.len() / out;
    x.iter()
        .map(|r| {
            (0..out)
                .map(|o| b[o] + (0..inp).map(|i| wt[o * inp + i] * r[i]).sum::<f64>())
                .collect()
        })
        .collect()
}

fn norm(w: &W, p: &str, x: &M) -> M {
    let (g, b) = (&w[&format!("{p}.weight")], &w[&format!("{p}.bias")]);
    x.iter()
        .map(|r| {
            let n = r.len() as f64;
            let mean = r.iter().sum::<f64>() / n;
            let var = r.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
            r.iter()
                .enumerate()
                .map(|(i, v)| (v - mean) / (var + 1e-5).sqrt() * g[i] + b[i])
                .collect()
        })
        .collect()
}

fn add(a: &M, b: &M) -> M {
    a.iter()
        .zip(b)
        .map(|(x, y)| x.iter().zip(y).map(|(p, q)| p + q).collect())
        .collect()
}

fn mha(w: &W, p: &str, x: &M, mem: &M, heads: usize) -> M {
    let (q, k, v) = (
        lin(w, &format!("{p}.q_proj"), x),
        lin(w, &format!("{p}.k_proj"), mem),
        lin(w, &format!("{p}.v_proj"), mem),
    );
    let d = q[0].len();
    let dh = d / heads;
    let mut out = vec![vec![0.0; d]; x.len()];
    for h in 0..heads {
        let r = h * dh..(h + 1) * dh;
        for (i, qi) in q.iter().enumerate() {
            let s: Vec<f64> = k
                .iter()
                .map(|kj| r.clone().map(|c| qi[c] * kj[c]).sum::<f64>() / (dh as f64).sqrt())
                .collect();
            let max = s.iter().cloned().fold(f64::MIN, f64::max);
            let e: Vec<f64> = s.iter().map(|x| (x - max).exp()).collect();
            let sum: f64 = e.iter().sum();
            for c in r.clone() {
                out[i][c] = (0..k.len()).map(|j| e[j] / sum * v[j][c]).sum();
            }
        }
    }
    lin(w, &format!("{p}.o_proj"), &out)
}

fn ff(w: &W, p: &str, x: &M) -> M {
    let mut h = lin(w, &format!("{p}.linear1"), x);
    h.iter_mut()
        .flatten()
        .for_each(|v| *v = 0.5 * *v * (1.0 + libm::erf(*v / 2f64.sqrt())));
    lin(w, &format!("{p}.linear2"), &h)
}

fn pe(rows: usize, d: usize) -> M {
    (0..rows)
        .map(|t| {
            (0..d)
                .map(|i| {
                    let a = t as f64 / 10000f64.powf((i - i % 2) as f64 / d as f64);
                    if i % 2 == 0 {
                        a.sin()
                    } else {
                        a.cos()
                    }
                })
                .collect()
        })
        .collect()
}

/// Encoder stack over `x`, mean pooling, then (mu, logvar).
fn encoder(w: &W, p: &str, mut x: M, layers: usize, heads: usize) -> (Vec<f64>, Vec<f64>) {
    for i in 0..layers {
        let l = format!("{p}.layers.{i}");
        x = norm(
            w,
            &format!("{l}.norm1"),
            &add(&x, &mha(w, &format!("{l}.self_attn"), &x, &x, heads)),
        );
        x = norm(w, &format!("{l}.norm2"), &add(&x, &ff(w, &l, &x)));
    }
    let n = x.len() as f64;
    let mean: M = vec![(0..x[0].len())
        .map(|c| x.iter().map(|r| r[c]).sum::<f64>() / n)
        .collect()];
    (
        lin(w, &format!("{p}.mu"), &mean).remove(0),
        lin(w, &format!("{p}.logvar"), &mean).remove(0),
    )
}

fn conv(
    w: &W,
    i: usize,
    x: &[Vec<f64>],
    side: usize,
    k: usize,
    s: usize,
    p: usize,
) -> (Vec<Vec<f64>>, usize) {
    let (wt, b) = (
        &w[&format!("img_enc.convs.{i}.weight")],
        &w[&format!("img_enc.convs.{i}.bias")],
    );
    let (cin, os) = (x.len(), (side + 2 * p - k) / s + 1);
    let out = (0..b.len())
        .map(|o| {
            (0..os * os)
                .map(|px| {
                    let (oy, ox) = (px / os, px % os);
                    let mut acc = b[o];
                    for c in 0..cin {
                        for ki in 0..k {
                            for kj in 0..k {
                                let (y, xx) = (
                                    (oy * s + ki) as i64 - p as i64,
                                    (ox * s + kj) as i64 - p as i64,
                                );
                                if y >= 0 && xx >= 0 && (y as usize) < side && (xx as usize) < side
                                {
                                    acc += wt[((o * cin + c) * k + ki) * k + kj]
                                        * x[c][y as usize * side + xx as usize];
                                }
                            }
                        }
                    }
                    acc.max(0.0)
                })
                .collect()
        })
        .collect();
    (out, os)
}

/// The image expert; `words_mu`, the language expert's mean, FiLMs the hidden layer of a model
/// that has `img_enc.film`.
fn image_encoder(w: &W, img: &[u8], words_mu: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let s = 16;
    let g = |i: usize| -1.0 + 2.0 * i as f64 / (s - 1) as f64;
    let mut x: Vec<Vec<f64>> = (0..3)
        .map(|c| {
            (0..s * s)
                .map(|p| f64::from(img[p * 3 + c]) / 255.0)
                .collect()
        })
        .collect();
    x.push((0..s * s).map(|p| g(p % s)).collect());
    x.push((0..s * s).map(|p| g(p / s)).collect());
    let (x, side) = conv(w, 0, &x, s, 4, 2, 1);
    let (x, side) = conv(w, 1, &x, side, 3, 1, 1);
    let gs = |i: usize| -1.0 + 2.0 * i as f64 / (side - 1) as f64;
    let mut keypoints = Vec::new();
    for map in &x {
        let max = map.iter().cloned().fold(f64::MIN, f64::max);
        let sum: f64 = map.iter().map(|v| (v - max).exp()).sum();
        let p: Vec<f64> = map.iter().map(|v| (v - max).exp() / sum).collect();
        keypoints.push((0..side * side).map(|i| p[i] * gs(i % side)).sum());
        keypoints.push((0..side * side).map(|i| p[i] * gs(i / side)).sum());
    }
    let mut h = lin(w, "img_enc.fc", &vec![keypoints]);
    if w.contains_key("img_enc.film.weight") {
        let st = lin(w, "img_enc.film", &vec![words_mu.to_vec()]).remove(0);
        let (scale, shift) = st.split_at(h[0].len());
        for (j, v) in h[0].iter_mut().enumerate() {
            *v = *v * (1.0 + scale[j]) + shift[j];
        }
    }
    h.iter_mut().flatten().for_each(|v| *v = v.max(0.0));
    (
        lin(w, "img_enc.mu", &h).remove(0),
        lin(w, "img_enc.logvar", &h).remove(0),
    )
}

fn generate_reference(w: &W, img: &[u8], words: &[u32]) -> Vec<f32> {
    let embed = &w["lang_enc.embed.weight"];
    let p = pe(words.len(), 6);
    let x: M = words
        .iter()
        .enumerate()
        .map(|(t, &id)| {
            (0..6)
                .map(|c| embed[id as usize * 6 + c] + p[t][c])
                .collect()
        })
        .collect();
    let (ml, ll) = encoder(w, "lang_enc", x, 1, 2);
    let (mi, li) = image_encoder(w, img, &ml);
    // PoE with the N(0, I) prior
    let z: Vec<f64> = (0..8)
        .map(|j| {
            let (pi, pl) = ((-li[j]).exp(), (-ll[j]).exp());
            (mi[j] * pi + ml[j] * pl) / (1.0 + pi + pl)
        })
        .collect();
    let mem = lin(w, "traj_dec.latent_proj", &vec![z]);
    let mut x = pe(12, 8);
    for i in 0..3 {
        let l = format!("traj_dec.layers.{i}");
        x = norm(
            w,
            &format!("{l}.norm1"),
            &add(&x, &mha(w, &format!("{l}.self_attn"), &x, &x, 2)),
        );
        x = norm(
            w,
            &format!("{l}.norm2"),
            &add(&x, &mha(w, &format!("{l}.cross_attn"), &x, &mem, 2)),
        );
        x = norm(w, &format!("{l}.norm3"), &add(&x, &ff(w, &l, &x)));
    }
    let (mean, std) = ([0.1, 0.0, 0.2, 0.0], [0.1, 0.1, 0.05, 1.0]);
    lin(w, "traj_dec.output", &x)
        .iter()
        .flat_map(|r| (0..4).map(move |i| (r[i] * std[i] + mean[i]) as f32))
        .collect()
}

#[test]
fn generate_matches_a_naive_f64_reading_of_the_format() {
    generate_matches_the_reference(common::small_config());
}

#[test]
fn film_by_the_instruction_matches_a_naive_f64_reading_of_the_format() {
    let mut cfg = common::small_config();
    cfg.image.as_mut().unwrap().film = true;
    generate_matches_the_reference(cfg);
}

fn generate_matches_the_reference(cfg: mmvae_runtime::ModelConfig) {
    let tensors = random_tensors(&cfg, 31);
    let model =
        Model::from_safetensors(&safetensors_bytes(Some(&cfg.to_json()), &tensors)).unwrap();
    let w: W = tensors
        .into_iter()
        .map(|(n, _, d)| (n, d.into_iter().map(f64::from).collect()))
        .collect();
    let img = common::image();
    let words = [1u32, 2, 6, 9];
    let mut out = vec![0.0; 48];
    let mut s = Session::new(&model).unwrap();
    s.generate(&model, &img, &words, &mut out, &GenerateOptions::default())
        .unwrap();
    let reference = generate_reference(&w, &img, &words);
    close_enough("generate", &out, &reference, Tolerance::Close).unwrap();
}
