//! Generate latency on one thread: the runtime's `Session::generate` beside the candle trainer's
//! `MultimodalVae::generate` (batch 1), on the same model file and the same inputs, for the
//! `reach-fixed` model (the shipped models/reach-fixed.safetensors) and the `paper` config
//! (trainer/configs/paper.toml with random weights from `synth::random_model_bytes`).
//!
//! `RAYON_NUM_THREADS=1 taskset -c 1 cargo bench -p mmvae-bench --bench forward_speed --
//! [runtime calls, default 10000] [candle calls, default 2000] [models, default reach-fixed,paper]`
//!
//! Prints per side p50 / p99 / p99.9 / max latency, the mean on-CPU time per call (all threads),
//! heap allocations and minor page faults during the timed calls, an output checksum, FLOP per call
//! (`mmvae_bench::cost`), GFLOP/s at p50 and its share of this core's peak FP32 rate (derived
//! from /proc/cpuinfo, formula printed), the session's workspace and the load average.
//! Figures and how to read them: docs/performance.md, "Runtime vs candle".

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use candle_core::{Device, Tensor};
use mmvae_bench::cost::generate_flops;
use mmvae_bench::minor_faults;
use mmvae_runtime::{synth, GenerateOptions, Model, Session};
use mmvae_trainer::config::{DatasetFacts, RunConfig};
use mmvae_trainer::model::MultimodalVae;
use mmvae_trainer::synthetic;

#[global_allocator]
static ALLOCATOR: mmvae_testkit::Counting<std::alloc::System> =
    mmvae_testkit::Counting(std::alloc::System);

const INSTRUCTION: &str = "move left the soap";

/// Latencies of `calls` runs of `f` (seconds, sorted) and the allocations they made.
fn time_calls(calls: usize, mut f: impl FnMut() -> anyhow::Result<()>) -> anyhow::Result<Timing> {
    f()?; // warm-up outside the timed calls

    // Filled now, so its pages are not first touched (page faults) inside the timed loop.
    let mut secs = vec![0.0; calls];
    let cpu_start = process_cpu_ns();
    let faults_start = minor_faults();
    let before = mmvae_testkit::totals().0;
    for sec in secs.iter_mut() {
        let start = Instant::now();
        f()?;
        *sec = start.elapsed().as_secs_f64();
    }
    let allocations = mmvae_testkit::totals().0 - before;
    let faults = minor_faults()
        .zip(faults_start)
        .map(|(end, start)| end - start);
    let cpu = process_cpu_ns()
        .zip(cpu_start)
        .map(|(end, start)| (end - start) as f64 / 1e9 / calls as f64);
    secs.sort_by(f64::total_cmp);
    Ok(Timing {
        secs,
        allocations,
        faults,
        cpu,
    })
}

/// Nanoseconds every thread of this process has run on a CPU (Linux schedstat): unlike wall
/// time, it leaves out the time other processes held the core, which a shared machine makes
/// large; summed over threads, as candle may hand work to its rayon thread.
fn process_cpu_ns() -> Option<u64> {
    let mut total = 0;
    for task in std::fs::read_dir("/proc/self/task").ok()? {
        let text = std::fs::read_to_string(task.ok()?.path().join("schedstat")).ok()?;
        total += text.split_whitespace().next()?.parse::<u64>().ok()?;
    }
    Some(total)
}

struct Timing {
    secs: Vec<f64>, // sorted
    allocations: u64,
    faults: Option<u64>, // minor page faults during the timed calls
    cpu: Option<f64>,    // mean seconds on the CPU per call
}

impl Timing {
    fn percentile(&self, p: f64) -> f64 {
        self.secs[((self.secs.len() - 1) as f64 * p).round() as usize]
    }

    fn print(&self, side: &str, flops: u64, peak: f64) {
        let (p50, p99) = (self.percentile(0.5), self.percentile(0.99));
        let (p999, max) = (self.percentile(0.999), self.secs[self.secs.len() - 1]);
        let gflops = flops as f64 / p50 / 1e9;
        println!(
            "  {side:<7} {:>6} calls  p50 {:8.1} us  p99 {:8.1} us  p99.9 {:8.1} us  max {:8.1} us  \
             (max/p50 {:5.2})  {gflops:5.1} GFLOP/s = {:4.1} % of peak  allocations {}  \
             minor faults {}",
            self.secs.len(),
            p50 * 1e6,
            p99 * 1e6,
            p999 * 1e6,
            max * 1e6,
            max / p50,
            100.0 * gflops / peak,
            self.allocations,
            self.faults.map_or("?".into(), |f| f.to_string())
        );
        if let Some(cpu) = self.cpu {
            println!(
                "          on-CPU time per call (mean) {:8.1} us: {:5.1} GFLOP/s = {:4.1} % of peak",
                cpu * 1e6,
                flops as f64 / cpu / 1e9,
                100.0 * flops as f64 / cpu / 1e9 / peak
            );
        }
    }
}

/// The checksum of the f32 bits (`mmvae_testkit::checksum`), and the plain sum, of an output.
fn checksum(out: &[f32]) -> (u64, f64) {
    let fnv = mmvae_testkit::checksum::of_f32(out);
    (fnv, out.iter().map(|&v| f64::from(v)).sum())
}

/// Peak FP32 FLOP/s of one core: clock x SIMD lanes x 2 (a fused multiply-add is 2 FLOP) x 2
/// FMA units, lanes = 16 with avx512f, 8 with avx2, 4 otherwise; FMA units assumed 2 (server
/// cores since Skylake-SP), clock = /proc/cpuinfo's "cpu MHz" (nominal: turbo is not seen).
fn peak_flops() -> anyhow::Result<(f64, String)> {
    let info = std::fs::read_to_string("/proc/cpuinfo").context("reading /proc/cpuinfo")?;
    let field = |key: &str| {
        info.lines()
            .find(|l| l.starts_with(key))
            .and_then(|l| l.split(':').nth(1))
            .map(str::trim)
            .with_context(|| format!("/proc/cpuinfo has no {key}"))
    };
    let mhz: f64 = field("cpu MHz")?.parse()?;
    let flags: Vec<&str> = field("flags")?.split_whitespace().collect();
    let lanes = match (flags.contains(&"avx512f"), flags.contains(&"avx2")) {
        (true, _) => 16.0,
        (false, true) => 8.0,
        _ => 4.0,
    };
    let fma = if flags.contains(&"fma") { 2.0 } else { 1.0 };
    let peak = mhz * 1e6 * lanes * fma * 2.0;
    let how = format!(
        "{} at {mhz} MHz x {lanes} lanes x {fma} (FMA) x 2 FMA units = {:.1} GFLOP/s",
        field("model name")?,
        peak / 1e9
    );
    Ok((peak / 1e9, how))
}

/// The model file of a name: the shipped trained model, or paper.toml with random weights.
fn model_file(name: &str, dir: &Path) -> anyhow::Result<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let shipped = root.join("../models/reach-fixed.safetensors");
    match name {
        "reach-fixed" => Ok(shipped),
        "paper" => {
            // the shipped model's dataset sizes: 64 px images, 100 steps, 4 words
            let shipped = Model::from_path(shipped)?;
            let t = shipped.config().trajectory.as_ref().context("trajectory")?;
            let run = RunConfig::from_file(&root.join("../trainer/configs/paper.toml"))?;
            let meta = synthetic::meta(1, 64, t.max_len);
            let facts = DatasetFacts::of(&meta, t.max_len, &t.mean, &t.std);
            let cfg = run.model.complete(&facts)?;
            let path = dir.join("paper.safetensors");
            std::fs::write(&path, synth::random_model_bytes(&cfg, 1))?;
            Ok(path)
        }
        other => bail!("unknown model {other}: use reach-fixed or paper"),
    }
}

fn bench(name: &str, dir: &Path, calls: (usize, usize), peak: f64) -> anyhow::Result<()> {
    let path = model_file(name, dir)?;
    let model = Model::from_path(&path)?;
    let candle = MultimodalVae::load(&path)?;
    let cfg = model.config();
    let (img, traj) = (
        cfg.image.as_ref().context("image")?,
        cfg.trajectory.as_ref().context("trajectory")?,
    );
    let l = cfg.language.as_ref().context("language")?.max_len;
    // a fixed pseudo-random image and the instruction
    let image: Vec<u8> = (0..img.size * img.size * img.channels)
        .map(|i| (i * 7 % 251) as u8)
        .collect();
    let mut tokens = vec![0u32; l];
    let words = model.tokenize(INSTRUCTION, &mut tokens)?;

    let mut session = Session::new(&model)?;
    let mut out = vec![0f32; traj.max_len * traj.dim];
    let opts = GenerateOptions::default();
    let ours = time_calls(calls.0, || {
        session.generate(&model, &image, &tokens[..words], &mut out, &opts)?;
        Ok(())
    })?;

    let dev = Device::Cpu;
    let images = Tensor::from_slice(&image, (1, img.size, img.size, img.channels), &dev)?;
    let ids = Tensor::from_slice(&tokens, (1, l), &dev)?;
    let mut theirs_out = Vec::new();
    let theirs = time_calls(calls.1, || {
        let y = candle.generate(&images, Some(&ids), &[words])?;
        theirs_out = y.flatten_all()?.to_vec1::<f32>()?;
        Ok(())
    })?;

    let flops = generate_flops(cfg, words);
    let diff = out
        .iter()
        .zip(&theirs_out)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    println!(
        "{name}: {}, {flops} FLOP per call, workspace {} bytes",
        path.display(),
        session.workspace_bytes()
    );
    ours.print("runtime", flops, peak);
    theirs.print("candle", flops, peak);
    let speedup = theirs.percentile(0.5) / ours.percentile(0.5);
    println!("  runtime / candle speed-up at p50: {speedup:.2}x");
    for (side, o) in [("runtime", &out), ("candle", &theirs_out)] {
        let (fnv, sum) = checksum(o);
        println!("  checksum {side:<7} fnv {fnv:016x}  sum {sum:.6}");
    }
    println!("  max |runtime - candle| {diff:.3e}");
    Ok(())
}

fn main() -> anyhow::Result<()> {
    // candle reads its thread count when it first multiplies: one thread, as the runtime
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    // `cargo bench` passes `--bench`: keep the positional arguments only
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let arg = |i: usize, default: usize| -> anyhow::Result<usize> {
        args.get(i).map_or(Ok(default), |s| {
            s.parse().with_context(|| format!("argument {i}: {s}"))
        })
    };
    let calls = (arg(0, 10_000)?, arg(1, 2_000)?);
    let models = args.get(2).map_or("reach-fixed,paper", String::as_str);
    let (peak, how) = peak_flops()?;
    println!("peak FP32: {how}");
    // the machine may be shared: its load beside every figure
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "load average (1, 5, 15 min, /proc/loadavg): {}",
        load.trim()
    );
    println!(
        "RAYON_NUM_THREADS={}",
        std::env::var("RAYON_NUM_THREADS").unwrap_or_default()
    );
    let dir = tempfile::tempdir()?;
    for model in models.split(',') {
        bench(model, dir.path(), calls, peak)?;
    }
    Ok(())
}
