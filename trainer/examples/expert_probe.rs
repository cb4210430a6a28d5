//! What each expert contributes to the image + instruction point estimate of a trained run:
//! per expert and latent dimension, the mean log-variance, the PoE weight
//! `exp(-logvar_i - log T)` (prior included) and the spread of its mean across samples.
//! Says whether a collapsed run (test path at the mean trajectory) has an image expert that
//! carries the scene but is outweighed in the product.
//!
//! `cargo run --release -p mmvae-trainer --example expert_probe -- RUN_DIR DATA_DIR [ROWS]`

use anyhow::{bail, Context};
use candle_core::{Device, Tensor};
use mmvae_sim::dataset::Dataset;
use mmvae_trainer::train::{Trainer, CHECKPOINT};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(run), Some(data)) = (args.first(), args.get(1)) else {
        bail!("usage: expert_probe RUN_DIR DATA_DIR [ROWS]");
    };
    let rows: usize = args.get(2).map_or(Ok(256), |r| r.parse()).context("ROWS")?;
    let dev = Device::Cpu;
    let t = Trainer::load_checkpoint(&std::path::Path::new(run).join(CHECKPOINT), &dev)?;
    let samples = Dataset::open(std::path::Path::new(data))?.load_all()?;
    let tensors = mmvae_trainer::data::Tensors::new(&samples, &t.model, &dev)?;
    let idx: Vec<usize> = (0..rows.min(samples.len())).collect();
    let batch = tensors.batch(&idx)?;
    let experts = t.model.experts(&batch.inputs())?;
    println!("epochs trained: {}", t.history.len());
    image_layers(&t, batch.images.as_ref().context("no images")?)?;
    if let Some(xy) = &batch.target_xy {
        let xy = xy.to_vec2::<f32>()?;
        let traj = batch
            .traj
            .as_ref()
            .context("no trajectories")?
            .to_vec3::<f32>()?;
        for i in 0..3 {
            let last = &traj[i][batch.traj_len[i] - 1];
            println!("target x, y {:?} vs last step {:?}", xy[i], &last[..2]);
        }
    }
    part_gradients(&t, &tensors)?;
    // log T = logsumexp(0, -logvar_i) over image and language (the test-time product).
    let given: Vec<_> = experts
        .iter()
        .filter(|(m, _)| *m != mmvae_runtime::Modality::Trajectory)
        .collect();
    let mut neg = vec![given[0].1.logvar.zeros_like()?];
    neg.extend(given.iter().map(|(_, q)| q.logvar.neg().unwrap()));
    let log_t = Tensor::stack(&neg, 0)?.log_sum_exp(0)?; // (b, Z)
    for (m, q) in &experts {
        let lv = q.logvar.mean(0)?.to_vec1::<f32>()?;
        let spread = q.mu.var_keepdim(0)?.sqrt()?.squeeze(0)?.to_vec1::<f32>()?;
        let weight = (q.logvar.neg()? - &log_t)?
            .exp()?
            .mean(0)?
            .to_vec1::<f32>()?;
        let fmt = |v: &[f32]| v.iter().map(|x| format!("{x:7.2}")).collect::<String>();
        let rms = (spread.iter().map(|s| s * s).sum::<f32>() / spread.len() as f32).sqrt();
        println!(
            "{m:?}\n  logvar {}\n  mu sd  {} (rms {rms:.2e})",
            fmt(&lv),
            fmt(&spread)
        );
        if *m != mmvae_runtime::Modality::Trajectory {
            println!("  poe w  {}", fmt(&weight));
        }
    }
    let (mean, _) = t
        .model
        .joint(&given.iter().map(|(_, q)| q.clone()).collect::<Vec<_>>())?;
    let sd = mean.var_keepdim(0)?.sqrt()?.squeeze(0)?.to_vec1::<f32>()?;
    let rms = (sd.iter().map(|s| s * s).sum::<f32>() / sd.len() as f32).sqrt();
    println!(
        "point estimate mu sd {} (rms {rms:.2e})",
        sd.iter().map(|x| format!("{x:7.2}")).collect::<String>()
    );
    Ok(())
}

/// Per layer of the image encoder: the fraction of ReLU units positive for some sample, and
/// the RMS over units of their standard deviation across samples (how much the layer says
/// about the image).
fn image_layers(t: &Trainer, images: &Tensor) -> anyhow::Result<()> {
    use candle_nn::VarBuilder;
    use mmvae_trainer::conv::{Activation, Conv};
    let c = t.model.cfg.image.as_ref().context("no image modality")?;
    let vb = VarBuilder::from_varmap(&t.varmap, candle_core::DType::F32, images.device());
    let vb = vb.pp("img_enc");
    let mut x = mmvae_trainer::image::to_chw_unit(images)?;
    let (b, s) = (x.dim(0)?, c.size);
    if c.coord_conv {
        let l: Vec<f32> = (0..s)
            .map(|j| -1.0 + 2.0 * j as f32 / (s - 1) as f32)
            .collect();
        let xs: Vec<f32> = (0..s * s).map(|i| l[i % s]).collect();
        let ys: Vec<f32> = (0..s * s).map(|i| l[i / s]).collect();
        let coord = Tensor::cat(
            &[
                Tensor::from_vec(xs, (1, 1, s, s), images.device())?,
                Tensor::from_vec(ys, (1, 1, s, s), images.device())?,
            ],
            1,
        )?;
        x = Tensor::cat(&[&x, &coord.broadcast_as((b, 2, s, s))?], 1)?;
    }
    let report = |name: &str, a: &Tensor| -> anyhow::Result<()> {
        let flat = a.flatten_from(1)?;
        let alive = flat
            .max(0)?
            .gt(0f32)?
            .to_dtype(candle_core::DType::F32)?
            .mean_all()?;
        let sd = flat.var_keepdim(0)?.mean_all()?.sqrt()?;
        println!(
            "  {name}: alive {:.3}, sd across samples {:.2e}",
            alive.to_scalar::<f32>()?,
            sd.to_scalar::<f32>()?
        );
        Ok(())
    };
    let mut inp = c.in_channels();
    for (i, spec) in c.enc_convs.iter().enumerate() {
        let conv = Conv::load(inp, spec, vb.pp(format!("convs.{i}")))?;
        x = conv.forward(&x, Activation::Relu)?;
        report(&format!("conv {i}"), &x)?;
        inp = spec.out;
    }
    let fc = mmvae_trainer::nn::linear(c.head_features(), c.enc_hidden, vb.pp("fc"))?;
    let h = fc.forward_act(&x.flatten_from(1)?, Activation::Relu)?;
    report("fc", &h)
}

/// The gradient norm each part of the objective sends into the image encoder (and its `fc`
/// layer), on the first 16 rows, each part times its weight in the loss.
fn part_gradients(t: &Trainer, data: &mmvae_trainer::data::Tensors) -> anyhow::Result<()> {
    let batch = data.batch(&(0..16).collect::<Vec<_>>())?;
    let mut obj = t.train.objective();
    if obj.target_position_weight == 0.0 && t.model.target_head.is_some() {
        obj.target_position_weight = 1.0;
    }
    let e = mmvae_trainer::objective::evaluate(
        &t.model,
        &batch,
        &obj,
        &mut mmvae_trainer::noise::Noise::new(5, 0),
    )?;
    let vars = t.named_vars();
    for (name, part) in &e.parts {
        let w = match *name {
            "test_path" => obj.test_path_weight,
            "caption_path" => obj.caption_path_weight,
            "target_position" => obj.target_position_weight,
            _ => 1.0,
        };
        let g = (part * w)?.backward()?;
        let norm = |prefix: &str| -> anyhow::Result<f64> {
            let mut s = 0f64;
            for (n, v) in &vars {
                if n.starts_with(prefix) {
                    if let Some(g) = g.get(v.as_tensor()) {
                        s += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
                    }
                }
            }
            Ok(s.sqrt())
        };
        println!(
            "  grad of {name} (x{w}): img_enc {:.3e}, img_enc.fc {:.3e}, img_enc.convs {:.3e}",
            norm("img_enc.")?,
            norm("img_enc.fc.")?,
            norm("img_enc.convs.")?
        );
    }
    Ok(())
}
