//! Generate latency of the runtime on random weights: p50 / p99 / max over many calls, single
//! thread, with workspace bytes, allocations during the timed calls, an output checksum, the
//! FLOP count and the achieved GFLOP/s.
//!
//! `cargo run --release -p mmvae-runtime --example bench -- [paper|cpu-small] [calls] [peak GFLOP/s]`
//! The two configs follow spec §3 (`paper`) and a small CPU-sized variant (`cpu-small`). A quick
//! runtime-only loop for profiling (`perf record` on it); the figures beside candle, on the
//! trainer's own presets, come from `trainer/benches/forward_speed.rs`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use mmvae_runtime::cost::generate_flops;
use mmvae_runtime::{synth, GenerateOptions, Model, ModelConfig, Session};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

const VOCAB: &str =
    r#"["<pad>", "move", "left", "right", "lift", "reach", "the", "lemon", "apple", "soap"]"#;

fn conv(out: usize) -> String {
    format!(r#"{{"out": {out}, "kernel": 4, "stride": 2, "padding": 1}}"#)
}

fn config(name: &str) -> ModelConfig {
    let (convs, head, coord, hidden, dec_hidden, traj, lang) = match name {
        "paper" => (
            [32, 32, 32, 32].map(conv).join(","),
            "flatten",
            false,
            512,
            "[512, 512, 512]",
            (100, 32, 1024, 8, 4),
            (32, 128),
        ),
        "cpu-small" => (
            [16, 32, 32].map(conv).join(","),
            "spatial_softmax",
            true,
            128,
            "[256, 512]",
            (70, 32, 128, 2, 2),
            (32, 64),
        ),
        other => panic!("unknown config {other}: use paper or cpu-small"),
    };
    let json = format!(
        r#"{{"format_version": "1.0", "mixing": "mvae", "latent_dim": 32,
        "image": {{"size": 64, "channels": 3, "coord_conv": {coord}, "enc_convs": [{convs}],
          "enc_head": "{head}", "enc_hidden": {hidden}, "dec_hidden": {dec_hidden},
          "dec_channels": 32, "dec_size": 4, "dec_convs": [{}]}},
        "trajectory": {{"max_len": {}, "dim": 4, "d_model": {}, "heads": 2, "ff": {},
          "enc_layers": {}, "dec_layers": {}, "mean": [0.1, 0.0, 0.1, 0.0], "std": [0.1, 0.1, 0.1, 1.0]}},
        "language": {{"vocab": {VOCAB}, "max_len": 4, "d_model": {}, "heads": 2, "ff": {},
          "enc_layers": 1, "dec_layers": 1}}}}"#,
        [32, 32, 32, 3].map(conv).join(","),
        traj.0,
        traj.1,
        traj.2,
        traj.3,
        traj.4,
        lang.0,
        lang.1
    );
    ModelConfig::from_json(&json).expect("bench config is valid")
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map_or("paper", String::as_str);
    let calls: usize = args.get(2).map_or(10_000, |s| s.parse().expect("calls"));
    let peak: f64 = args
        .get(3)
        .map_or(0.0, |s| s.parse().expect("peak GFLOP/s"));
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
    let opts = GenerateOptions::default();

    let mut lat = Vec::with_capacity(calls);
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for _ in 0..calls {
        let start = Instant::now();
        session
            .generate(&model, &image, &tokens, &mut out, &opts)
            .expect("generate");
        lat.push(start.elapsed().as_secs_f64());
    }
    let allocs = ALLOCATIONS.load(Ordering::Relaxed) - before;
    lat.sort_by(f64::total_cmp);
    let (p50, p99, max) = (
        percentile(&lat, 0.5),
        percentile(&lat, 0.99),
        lat[lat.len() - 1],
    );
    let checksum = out.iter().fold(0u64, |h, v| {
        (h ^ u64::from(v.to_bits())).wrapping_mul(0x100_0000_01b3)
    });
    let sum: f64 = out.iter().map(|&v| f64::from(v)).sum();
    let flops = generate_flops(&cfg, words);
    let gflops = flops as f64 / p50 / 1e9;
    println!("config {name}: {calls} generate calls, single thread");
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
