//! Generate latency of the runtime on random weights: p50 / p99 / max over many calls, single
//! thread, with workspace bytes, allocations during the timed calls, an output checksum, the
//! FLOP count and the achieved GFLOP/s.
//!
//! `cargo bench -p mmvae-bench --bench runtime_latency -- [paper|reach-fixed] [calls] [peak GFLOP/s] [scored draws]`
//! The two configs are those of bench/peers/configs/: the paper recipe and the shipped
//! reach-fixed model. A quick runtime-only loop for profiling (`perf record` on it); the figures
//! beside candle come from `forward_speed`.

use std::time::Instant;

use mmvae_bench::cost::generate_flops;
use mmvae_runtime::{synth, GenerateOptions, Model, ModelConfig, ScoredDraws, Session};

#[global_allocator]
static ALLOCATOR: mmvae_testkit::Counting<std::alloc::System> =
    mmvae_testkit::Counting(std::alloc::System);

/// The model of `bench/peers/configs/NAME.json` (a test in trainer/tests/format.rs holds each
/// to the run config it comes from).
fn config(name: &str) -> ModelConfig {
    let path = format!(
        "{}/../bench/peers/configs/{name}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let json = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{path}: {e} (the configs are paper and reach-fixed)"));
    ModelConfig::from_json(&json).expect("bench config is valid")
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    // `cargo bench` passes `--bench`: keep the positional arguments only
    let args: Vec<String> = std::env::args().filter(|a| !a.starts_with("--")).collect();
    let name = args.get(1).map_or("paper", String::as_str);
    let calls: usize = args.get(2).map_or(10_000, |s| s.parse().expect("calls"));
    let peak: f64 = args
        .get(3)
        .map_or(0.0, |s| s.parse().expect("peak GFLOP/s"));
    let draws: u32 = args.get(4).map_or(0, |s| s.parse().expect("scored draws"));
    let cfg = config(name);
    let model = Model::from_safetensors(&synth::random_model_bytes(&cfg, 1)).expect("model");
    let mut session = Session::new(&model).expect("session");
    let s = cfg.image.as_ref().map_or(0, |c| c.size);
    let image: Vec<u8> = (0..s * s * 3).map(|i| (i * 7 % 251) as u8).collect();
    let mut tokens = [0u32; 4];
    let words = model
        .tokenize("move left the soap", &mut tokens)
        .expect("tokens");
    let t = cfg.trajectory.as_ref().expect("trajectory");
    let mut out = vec![0.0f32; t.max_len * t.dim];
    let opts = GenerateOptions {
        scored_draws: ScoredDraws::of(draws, 1),
        ..GenerateOptions::default()
    };

    let mut lat = Vec::with_capacity(calls);
    let before = mmvae_testkit::totals().0;
    for _ in 0..calls {
        let start = Instant::now();
        session
            .generate(&model, &image, &tokens, &mut out, &opts)
            .expect("generate");
        lat.push(start.elapsed().as_secs_f64());
    }
    let allocs = mmvae_testkit::totals().0 - before;
    lat.sort_by(f64::total_cmp);
    let (p50, p99, max) = (
        percentile(&lat, 0.5),
        percentile(&lat, 0.99),
        lat[lat.len() - 1],
    );
    let checksum = mmvae_testkit::checksum::of_f32(&out);
    let sum: f64 = out.iter().map(|&v| f64::from(v)).sum();
    let flops = generate_flops(&cfg, words);
    let gflops = flops as f64 / p50 / 1e9;
    println!("config {name}: {calls} generate calls, single thread, {draws} scored draws");
    println!(
        "latency p50 {:.1} us  p99 {:.1} us  max {:.1} us  (max/p50 {:.2})",
        p50 * 1e6,
        p99 * 1e6,
        max * 1e6,
        max / p50
    );
    println!(
        "workspace {} bytes; allocations during the timed calls: {allocs}",
        session.workspace_bytes()
    );
    println!("output checksum fnv {checksum:016x}, sum {sum:.6}");
    println!("FLOPs per call {flops} (matrix products); {gflops:.1} GFLOP/s at p50");
    if peak > 0.0 {
        println!(
            "assumed peak {peak:.0} GFLOP/s: {:.0} % of peak",
            100.0 * gflops / peak
        );
    }
}
