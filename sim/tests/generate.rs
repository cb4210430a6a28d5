//! Dataset generation: the same seed gives byte-identical files, an interrupted run resumes to
//! the same bytes, and every recorded demonstration succeeds again when replayed.

use std::fs;
use std::path::Path;

use mmvae_sim::dataset::Dataset;
use mmvae_sim::generate::{generate_with, GenerateOptions};
use mmvae_sim::presets::Preset;
use mmvae_sim::replay::replay_with;
use mmvae_sim::settings::{ArmDrive, SimSettings};

fn opts() -> GenerateOptions {
    GenerateOptions {
        shard_size: Some(3),
        ..GenerateOptions::default()
    }
}

/// Every file of a dataset folder, sorted by name, with its bytes.
fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().into_string().unwrap(),
                fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn same_seed_same_bytes_and_resume_gives_the_same_bytes() {
    let preset = Preset::from_name("right-left-lift-1distractor").unwrap();
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let meta = generate_with(&preset, 7, 42, a.path(), &opts(), |_| {}).unwrap();
    assert_eq!(meta.count, 7);
    assert_eq!(meta.shards.len(), 3);
    // Interrupted after two whole shards, then resumed.
    generate_with(&preset, 6, 42, b.path(), &opts(), |_| {}).unwrap();
    let progress = std::sync::Mutex::new(Vec::new());
    generate_with(&preset, 7, 42, b.path(), &opts(), |k| {
        progress.lock().unwrap().push(k)
    })
    .unwrap();
    assert_eq!(files(a.path()), files(b.path()));
    let seen = progress.into_inner().unwrap();
    assert_eq!((seen[0], *seen.iter().max().unwrap()), (6, 7), "{seen:?}");
    // Another seed gives other bytes.
    let c = tempfile::tempdir().unwrap();
    generate_with(&preset, 7, 43, c.path(), &opts(), |_| {}).unwrap();
    assert_ne!(files(a.path()), files(c.path()));
}

#[test]
fn resuming_with_another_seed_is_refused() {
    let preset = Preset::from_name("reach-fixed").unwrap();
    let d = tempfile::tempdir().unwrap();
    generate_with(&preset, 3, 1, d.path(), &opts(), |_| {}).unwrap();
    let err = generate_with(&preset, 6, 2, d.path(), &opts(), |_| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("seed"), "{err}");
}

#[test]
fn recorded_demonstrations_succeed_when_replayed() {
    for name in ["lift-2distractors", "reach-lift-insert-close-var2"] {
        let preset = Preset::from_name(name).unwrap();
        let d = tempfile::tempdir().unwrap();
        generate_with(&preset, 4, 9, d.path(), &opts(), |_| {}).unwrap();
        let ds = Dataset::open(d.path()).unwrap();
        for s in ds.load_all().unwrap() {
            assert_eq!(s.tokens, mmvae_sim::instruction_tokens(&s.scene));
            assert_eq!(s.image, mmvae_sim::render(&s.scene));
            let v = replay_with(&s.scene, &s.trajectory, s.trajectory.len(), &ds.meta.sim);
            assert!(
                v.paper && v.code,
                "{name}: replay of {:?} failed: {v:?}",
                s.scene.seed
            );
        }
    }
}

/// FNV-1a over the bytes of every file of a dataset folder, in name order.
fn fingerprint(dir: &Path) -> u64 {
    files(dir)
        .iter()
        .flat_map(|(name, bytes)| name.as_bytes().iter().chain(bytes))
        .fold(0xcbf2_9ce4_8422_2325, |h, &b| {
            (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
        })
}

/// The bytes do not depend on how the workspace is built: `cargo test -p mmvae-sim` and
/// `cargo test --workspace` (which unifies other crates' features into rapier's dependencies)
/// must both give these fingerprints, one per arm drive. A deliberate change to what a drive
/// generates updates its fingerprint and bumps GENERATOR_VERSION.
#[test]
fn dataset_bytes_match_the_recorded_fingerprints() {
    let preset = Preset::from_name("lift-1distractor").unwrap();
    for (arm, golden) in GOLDEN {
        let d = tempfile::tempdir().unwrap();
        let opts = GenerateOptions {
            settings: SimSettings {
                arm,
                ..SimSettings::default()
            },
            ..opts()
        };
        generate_with(&preset, 3, 5, d.path(), &opts, |_| {}).unwrap();
        let got = fingerprint(d.path());
        assert_eq!(got, golden, "{arm}: fingerprint {got:#x}");
    }
}

const GOLDEN: [(ArmDrive, u64); 2] = [
    (ArmDrive::Motors, 0x6cd6_8421_2fa6_9cd6),
    (ArmDrive::Kinematic, 0x1810_1c1c_7c76_3a9a),
];

#[test]
fn replaying_garbage_fails_without_panicking() {
    let preset = Preset::from_name("reach-random").unwrap();
    let scene = mmvae_sim::test_scene(&preset, 0, 0);
    let far = [[5.0, -5.0, 3.0, 1.0]; 10];
    let nan = [[f32::NAN, 0.0, f32::INFINITY, f32::NAN]; 10];
    for traj in [&far[..], &nan[..], &[][..]] {
        let v = mmvae_sim::replay::replay(&scene, traj, 10);
        assert!(!v.paper && !v.code, "{traj:?}: {v:?}");
    }
}
