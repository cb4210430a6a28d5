//! `generate`, `caption` and `encode` make no heap allocation at all, from the first call after
//! `Session::new` on, for every mixing and on error paths too (with and without `std`: CI runs
//! this file under `--no-default-features` as well).

mod common;

use mmvae_runtime::{GenerateOptions, Inputs, Mixing, ScoredDraws, Session};

#[global_allocator]
static ALLOCATOR: mmvae_testkit::Counting<std::alloc::System> =
    mmvae_testkit::Counting(std::alloc::System);

/// Allocations made while running `f` on this thread.
fn allocations(f: impl FnOnce()) -> u64 {
    mmvae_testkit::allocations_in(f).1
}

#[test]
fn generate_caption_and_encode_allocate_nothing() {
    let (img, traj) = (common::image(), common::trajectory());
    let words = [1u32, 2, 6, 9];
    for mixing in [Mixing::Mvae, Mixing::Mmvae, Mixing::Mopoe] {
        let model = common::model(mixing, 21);
        let mut s = Session::new(&model).unwrap();
        let mut out = vec![0.0f32; 12 * 4];
        let mut ids = [0u32; 4];
        let (mut mu, mut var) = (vec![0.0f32; 8], vec![0.0f32; 8]);
        let all = Inputs {
            image: Some(&img),
            trajectory: Some((&traj, 12)),
            tokens: Some(&words),
        };
        let n = allocations(|| {
            let mean = GenerateOptions::default();
            let sample = GenerateOptions {
                sample_seed: Some(3),
                ..GenerateOptions::default()
            };
            let scored = GenerateOptions {
                scored_draws: Some(ScoredDraws { count: 8, seed: 3 }),
                ..GenerateOptions::default()
            };
            assert_eq!(s.generate(&model, &img, &words, &mut out, &mean), Ok(12));
            assert_eq!(s.generate(&model, &img, &words, &mut out, &sample), Ok(12));
            assert_eq!(s.generate(&model, &img, &words, &mut out, &scored), Ok(12));
            assert!(s.caption(&model, &traj, 7, &img, &mut ids).is_ok());
            assert!(s.encode(&model, &all, &mut mu, &mut var).is_ok());
            // Error paths build their errors without allocating too.
            assert!(s
                .generate(&model, &img[1..], &words, &mut out, &mean)
                .is_err());
            assert!(s.caption(&model, &traj, 0, &img, &mut ids).is_err());
            assert!(model.tokenize("move left the banana", &mut ids).is_err());
            assert_eq!(model.tokenize("move left the soap", &mut ids), Ok(4));
        });
        assert_eq!(n, 0, "{mixing:?}: {n} allocations");
    }
}
