//! Candle's training objective on one fixed batch, written out for a peer to recompute
//! (bench/peers/torch_train.py): per recipe and mixing, the initial model file, the batch, the
//! latent noise `evaluate` draws (in its order), and candle's loss, named parts and gradients.
//!
//! `cargo run -p mmvae-bench --example loss_of_batch -- OUT_DIR [RECIPE,..] [BATCH]`
//! (recipes default "cpu-small,paper", batch 32: the synthetic batch of `train_speed`) writes
//! `OUT_DIR/RECIPE-MIXING.model.safetensors` and `OUT_DIR/RECIPE-MIXING.batch.safetensors`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use candle_core::{DType, Device, Tensor};
use mmvae_runtime::{Mixing, CONFIG_KEY};
use mmvae_trainer::config::RunConfig;
use mmvae_trainer::data::Batch;
use mmvae_trainer::export::{export, write_tensors};
use mmvae_trainer::noise::Noise;
use mmvae_trainer::objective::{evaluate, part_values, MvaeSubsets, ObjectiveConfig};
use mmvae_trainer::synthetic;
use mmvae_trainer::train::{start, Trainer};

/// The seed and stream of the latent noise (those of `train_speed`).
const NOISE: (u64, u64) = (0, 0);

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(out) = args.first().map(PathBuf::from) else {
        bail!("usage: loss_of_batch OUT_DIR [RECIPE,..] [BATCH]");
    };
    let recipes = args.get(1).map_or("cpu-small,paper", String::as_str);
    let batch: usize = match args.get(2) {
        Some(b) => b
            .parse()
            .with_context(|| format!("BATCH `{b}` is not a count"))?,
        None => 32,
    };
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    for recipe in recipes.split(',') {
        for mixing in [Mixing::Mvae, Mixing::Mmvae] {
            write_case(&out, recipe, mixing, batch)?;
        }
    }
    Ok(())
}

/// Build the recipe's model on the synthetic batch, evaluate once and write both files.
fn write_case(out: &Path, recipe: &str, mixing: Mixing, n: usize) -> anyhow::Result<()> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../trainer/configs")
        .join(format!("{recipe}.toml"));
    let mut run = RunConfig::from_file(&path)?;
    run.train.val_fraction = 0.0;
    let name = serde_json::to_string(&mixing)?
        .trim_matches('"')
        .to_string();
    run.model.mixing = mixing;
    let samples = synthetic::samples(n, 64, 100);
    let (t, data, _, _) = start(&run, &synthetic::meta(n, 64, 100), &samples, &Device::Cpu)?;
    let batch = data.batch(&(0..n).collect::<Vec<_>>())?;
    let obj = t.train.objective();
    let e = evaluate(&t.model, &batch, &obj, &mut Noise::new(NOISE.0, NOISE.1))?;
    let grads = e.gradients()?;
    let stem = out.join(format!("{recipe}-{name}"));
    export(
        &t.varmap,
        &t.model.cfg,
        &stem.with_extension("model.safetensors"),
    )?;
    let mut tensors = batch_tensors(&batch)?;
    tensors.extend(replayed_noise(&t, &obj, n)?);
    let loss = e.loss.to_scalar::<f32>()?;
    tensors.push(("candle.loss".into(), Tensor::new(&[loss], &Device::Cpu)?));
    let parts = part_values(&e)?;
    for (part, v) in &parts {
        tensors.push((
            format!("candle.part.{part}"),
            Tensor::new(&[*v], &Device::Cpu)?,
        ));
    }
    let vars = t.varmap.data().lock().expect("VarMap lock").clone();
    for (var_name, var) in vars {
        if let Some(g) = grads.get(var.as_tensor()) {
            tensors.push((format!("candle.grad.{var_name}"), g.clone()));
        }
    }
    let meta = HashMap::from([(CONFIG_KEY.to_string(), t.model.cfg.to_json())]);
    write_tensors(&stem.with_extension("batch.safetensors"), &tensors, meta)?;
    println!("{recipe:>9} {name:>6}: loss {loss:.6} {parts:?}");
    Ok(())
}

/// The batch as F32 tensors (u8 pixels and u32 token ids are exact in F32); the trajectory
/// is the normalised one the encoders see.
fn batch_tensors(b: &Batch) -> anyhow::Result<Vec<(String, Tensor)>> {
    let lengths = |l: &[usize]| {
        let v: Vec<f32> = l.iter().map(|&x| x as f32).collect();
        Tensor::from_vec(v, l.len(), &Device::Cpu)
    };
    let mut out = Vec::with_capacity(5);
    for (key, t) in [
        ("images", &b.images),
        ("traj", &b.traj),
        ("tokens", &b.tokens),
    ] {
        if let Some(t) = t {
            out.push((format!("batch.{key}"), t.to_dtype(DType::F32)?));
        }
    }
    out.push(("batch.traj_len".into(), lengths(&b.traj_len)?));
    out.push(("batch.tok_len".into(), lengths(&b.tok_len)?));
    Ok(out)
}

/// The normal draws `evaluate` made, replayed from the same stream in the same order: MVAE
/// one (b, Z) per subset, MMVAE one (K, b, Z) per expert (objective.rs).
fn replayed_noise(
    t: &Trainer,
    obj: &ObjectiveConfig,
    b: usize,
) -> anyhow::Result<Vec<(String, Tensor)>> {
    let cfg = &t.model.cfg;
    let experts = [
        cfg.image.is_some(),
        cfg.trajectory.is_some(),
        cfg.language.is_some(),
    ]
    .iter()
    .filter(|&&p| p)
    .count();
    let z = cfg.latent_dim;
    let shapes: Vec<Vec<usize>> = match cfg.mixing {
        Mixing::Mvae => {
            let subsets = match obj.mvae_subsets {
                MvaeSubsets::Original => experts + 1,
                MvaeSubsets::All => (1 << experts) - 1,
            };
            vec![vec![b, z]; subsets]
        }
        Mixing::Mmvae => vec![vec![obj.k, b, z]; experts],
        Mixing::Mopoe => bail!("MoPoE draws component indices too: not replayed here"),
    };
    let mut noise = Noise::new(NOISE.0, NOISE.1);
    shapes
        .into_iter()
        .enumerate()
        .map(|(i, s)| Ok((format!("noise.{i}"), noise.normal(s, &Device::Cpu)?)))
        .collect()
}
