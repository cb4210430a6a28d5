//! Training throughput (samples/s) of each mixing method at the `cpu-small` and `paper` sizes,
//! on synthetic 64x64 images (trajectories stored with a 100-step cap; the model trains at its
//! `max_len`, the longest synthetic demonstration: 8 steps). Timed over BENCH_STEPS optimiser steps
//! (default 3) of BENCH_BATCH samples (default 32) after BENCH_WARMUP untimed ones (default 3: the
//! first steps of a process, the second worker's most, run slower); BENCH_RECIPES picks
//! recipes (default "cpu-small,paper"), BENCH_MIXINGS the mixings (default "mvae,mmvae,mopoe"),
//! BENCH_WORKERS the data-parallel workers of a step (default 1; with more, run it with
//! RAYON_NUM_THREADS=1 so that each worker's kernels stay on its own core). Each line also gives
//! the bytes allocated and the page faults per timed step.
//!
//! `cargo bench -p mmvae-bench --bench train_speed`; `bench/train_speed.sh` runs it beside
//! PyTorch (`--profile dev` builds sooner, with debug assertions on).

use std::path::Path;
use std::time::Instant;

use candle_core::Device;
use mmvae_runtime::Mixing;
use mmvae_trainer::config::RunConfig;
use mmvae_trainer::noise::Noise;
use mmvae_trainer::parallel::{self, worker_stream};
use mmvae_trainer::synthetic;

/// The allocator of the `mmvae` binary (so the figures are those of `mmvae train`), counted.
#[global_allocator]
static GLOBAL: mmvae_testkit::Counting<mimalloc::MiMalloc> =
    mmvae_testkit::Counting(mimalloc::MiMalloc);

/// Minor page faults of this process so far (0 where they cannot be read).
fn page_faults() -> u64 {
    mmvae_bench::minor_faults().unwrap_or(0)
}

fn env_or(key: &str, default: usize) -> usize {
    std::env::var(key)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() -> anyhow::Result<()> {
    mmvae_lab::alloc::keep_freed_pages();
    let (steps, batch) = (env_or("BENCH_STEPS", 3), env_or("BENCH_BATCH", 32));
    let warmup = env_or("BENCH_WARMUP", 3);
    let workers = env_or("BENCH_WORKERS", 1);
    let mixings = std::env::var("BENCH_MIXINGS").unwrap_or("mvae,mmvae,mopoe".into());
    let recipes = std::env::var("BENCH_RECIPES").unwrap_or("cpu-small,paper".into());
    let device = if cfg!(feature = "cuda") {
        Device::cuda_if_available(0)?
    } else {
        Device::Cpu
    };
    let samples = synthetic::samples(batch, 64, 100);
    let meta = synthetic::meta(batch, 64, 100);
    let idx: Vec<usize> = (0..batch).collect();
    println!(
        "device {device:?}, batch {batch}, {steps} timed steps after {warmup}, {workers} workers"
    );
    for recipe in recipes.split(',') {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../trainer/configs")
            .join(format!("{recipe}.toml"));
        let mut run = RunConfig::from_file(&path)?;
        run.train.val_fraction = 0.0;
        run.train.workers = workers;
        for name in mixings.split(',') {
            let mixing: Mixing = serde_json::from_str(&format!("\"{name}\""))?;
            run.model.mixing = mixing;
            let (mut t, data, _, _) = mmvae_trainer::train::start(&run, &meta, &samples, &device)?;
            let obj = t.train.objective();
            let mut noises: Vec<Noise> = (0..workers)
                .map(|w| Noise::new(0, worker_stream(0, w)))
                .collect();
            let mut step = |t: &mut mmvae_trainer::train::Trainer| -> anyhow::Result<()> {
                let s = parallel::step(&t.pool, &t.model, &data, &idx, &obj, &mut noises)?;
                t.opt.step(&s.grads, &t.pool)?;
                Ok(())
            };
            for _ in 0..warmup {
                step(&mut t)?;
            }
            let (bytes, faults) = (mmvae_testkit::totals().1, page_faults());
            let start = Instant::now();
            for _ in 0..steps {
                step(&mut t)?;
            }
            let secs = start.elapsed().as_secs_f64();
            let per_step = |v: u64| v as f64 / steps as f64;
            println!(
                "{recipe:>9} {name:>8}: {:8.1} samples/s ({:.0} ms/step, {:.0} MB allocated and \
                 {:.0} page faults a step{})",
                (steps * batch) as f64 / secs,
                secs * 1000.0 / steps as f64,
                per_step(mmvae_testkit::totals().1 - bytes) / 1e6,
                per_step(page_faults() - faults),
                if mixing == Mixing::Mmvae {
                    format!(", K = {}", obj.k)
                } else {
                    String::new()
                }
            );
        }
    }
    Ok(())
}
