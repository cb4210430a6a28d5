//! Generate latency of whichever build of the runtime this example links: with
//! `--no-default-features` the `no_std` library (CPU features found by CPUID), without it the
//! `std` one. The example itself uses std only to time the calls; `bench/benches/runtime_latency.rs`
//! is the full bench (allocations, FLOP, profiling), which always links the `std` build.
//!
//! `cargo run --release -p mmvae-runtime --example latency [--no-default-features] -- [paper|reach-fixed] [calls]`

use std::time::Instant;

use mmvae_runtime::kernels::Isa;
use mmvae_runtime::{synth, GenerateOptions, Model, ModelConfig, Session};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map_or("paper", String::as_str);
    let calls: usize = args.get(2).map_or(2_000, |s| s.parse().expect("calls"));
    let json = match name {
        "paper" => include_str!("../../bench/peers/configs/paper.json"),
        "reach-fixed" => include_str!("../../bench/peers/configs/reach-fixed.json"),
        other => panic!("unknown config '{other}': paper or reach-fixed"),
    };
    let cfg = ModelConfig::from_json(json).expect("bench config is valid");
    let model = Model::from_safetensors(&synth::random_model_bytes(&cfg, 1)).expect("model");
    let isa = Isa::detect();
    let mut session = Session::with_isa(&model, isa).expect("session");
    let s = cfg.image.as_ref().map_or(0, |c| c.size);
    let image: Vec<u8> = (0..s * s * 3).map(|i| (i * 7 % 251) as u8).collect();
    let mut tokens = [0u32; 4];
    model
        .tokenize("move left the soap", &mut tokens)
        .expect("tokens");
    let t = cfg.trajectory.as_ref().expect("trajectory");
    let mut out = vec![0.0f32; t.max_len * t.dim];
    let opts = GenerateOptions::default();
    let mut lat: Vec<f64> = (0..calls)
        .map(|_| {
            let start = Instant::now();
            session
                .generate(&model, &image, &tokens, &mut out, &opts)
                .expect("generate");
            start.elapsed().as_secs_f64()
        })
        .collect();
    lat.sort_by(f64::total_cmp);
    let build = if cfg!(feature = "std") {
        "std"
    } else {
        "no_std"
    };
    println!(
        "{name} ({build} build, {}): p50 {:.1} us over {calls} calls, output checksum {:016x}",
        isa.name(),
        lat[lat.len() / 2] * 1e6,
        mmvae_testkit::checksum::of_f32(&out)
    );
}
