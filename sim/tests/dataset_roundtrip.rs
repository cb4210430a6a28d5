//! A dataset round-trips through write and read byte for byte; a malformed `dataset.json`
//! names the field that is wrong.

use mmvae_sim::dataset::{
    load_together, shard_file_name, write_shard, Dataset, DatasetError, DatasetMeta, Sample,
    ShardInfo, GENERATOR_VERSION,
};
use mmvae_sim::scene::{ObjectKind, Placement, Scene, Task};
use mmvae_sim::settings::SimSettings;

const SIZE: usize = 8;

fn meta(count: usize) -> DatasetMeta {
    DatasetMeta {
        generator_version: GENERATOR_VERSION,
        preset: "lift-2distractors".into(),
        seed: 11,
        count,
        discarded: 1,
        shard_size: 2,
        shards: Vec::new(),
        vocab: [
            "<pad>", "move", "left", "right", "lift", "reach", "the", "lemon", "apple", "soap",
        ]
        .map(String::from)
        .to_vec(),
        image_size: SIZE,
        max_traj_len: 5,
        max_sentence_len: 4,
        sim: SimSettings::default(),
    }
}

/// Three distinct samples: varied lengths, object counts, with and without a drawer.
fn samples() -> Vec<Sample> {
    (0..3u8)
        .map(|i| Sample {
            image: (0..SIZE * SIZE * 3)
                .map(|p| (p as u8).wrapping_mul(7).wrapping_add(i))
                .collect(),
            trajectory: (0..(2 + i as usize))
                .map(|s| {
                    [
                        s as f32 * 0.01,
                        -0.1 * i as f32,
                        0.25,
                        if s > 0 { -1.0 } else { 1.0 },
                    ]
                })
                .collect(),
            tokens: vec![4, 6, 7 + i as u32 % 3][..1 + i as usize].to_vec(),
            scene: Scene {
                seed: 1000 + i as u64,
                task: [Task::Lift, Task::MoveLeft, Task::ReachLiftInsert][i as usize],
                objects: (0..=i as usize)
                    .map(|k| Placement {
                        kind: ObjectKind::ALL[(k + i as usize) % 3],
                        pose: [0.1 * k as f32, 0.05, 0.03, 0.0, 0.0, 0.0, 1.0],
                    })
                    .collect(),
                target: i as usize / 2,
                drawer: (i == 2).then_some([0.27, 0.0, 0.0, 0.13]),
                robot_base: [-0.6, 0.02 * i as f32, 0.0],
            },
        })
        .collect()
}

fn write_dataset(dir: &std::path::Path, samples: &[Sample]) -> DatasetMeta {
    write_described(dir, samples, meta(samples.len()))
}

/// `samples` as a dataset folder under `m` (its shards and count filled in).
fn write_described(dir: &std::path::Path, samples: &[Sample], mut m: DatasetMeta) -> DatasetMeta {
    m.count = samples.len();
    for (k, chunk) in samples.chunks(m.shard_size).enumerate() {
        let file = shard_file_name(k);
        write_shard(&dir.join(&file), chunk, &m).unwrap();
        m.shards.push(ShardInfo {
            file,
            count: chunk.len(),
        });
    }
    m.write(dir).unwrap();
    m
}

#[test]
fn folders_load_together_in_order_and_must_agree_on_the_model_facts() {
    let dirs: Vec<tempfile::TempDir> = (0..3).map(|_| tempfile::tempdir().unwrap()).collect();
    let path = |i: usize| dirs[i].path().to_path_buf();
    let all = samples();
    write_dataset(&path(0), &all[..2]);
    let mut other = meta(0);
    other.preset = "reach-random".into();
    other.max_traj_len = 9;
    other.max_sentence_len = 3;
    write_described(&path(1), &all[2..], other);
    let (m, read) = load_together(&[path(0), path(1)]).unwrap();
    assert_eq!(read, all);
    assert_eq!(
        (
            m.preset.as_str(),
            m.count,
            m.discarded,
            m.max_traj_len,
            m.max_sentence_len
        ),
        ("lift-2distractors+reach-random", 3, 2, 9, 4)
    );
    assert!(m.shards.is_empty());

    let mut words = meta(0);
    words.vocab.push("cup".into());
    write_described(&path(2), &all[..1], words);
    let err = load_together(&[path(0), path(2)]).unwrap_err().to_string();
    assert!(err.contains("`vocab`"), "{err}");
    assert!(err.contains(&path(2).display().to_string()), "{err}");
    let err = load_together(&[]).unwrap_err().to_string();
    assert!(err.contains("no dataset folder"), "{err}");
}

#[test]
fn three_samples_round_trip_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let written = samples();
    let m = write_dataset(dir.path(), &written);
    let ds = Dataset::open(dir.path()).unwrap();
    assert_eq!(ds.meta, m);
    let read = ds.load_all().unwrap();
    assert_eq!(read, written);
    // Writing what was read gives the very same bytes.
    let again = tempfile::tempdir().unwrap();
    write_dataset(again.path(), &read);
    for f in [
        "dataset.json",
        "shard-00000.safetensors",
        "shard-00001.safetensors",
    ] {
        let a = std::fs::read(dir.path().join(f)).unwrap();
        let b = std::fs::read(again.path().join(f)).unwrap();
        assert_eq!(a, b, "{f} differs");
    }
}

#[test]
fn padding_holds_the_last_step() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path(), &samples());
    let bytes = std::fs::read(dir.path().join("shard-00000.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let t = st.tensor("trajectories").unwrap();
    let v: Vec<f32> = t
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    // Sample 0 has 2 steps; steps 2..5 repeat step 1.
    for s in 2..5 {
        assert_eq!(v[s * 4..s * 4 + 4], v[4..8]);
    }
}

fn meta_error(json: &str) -> (String, String) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("dataset.json"), json).unwrap();
    match DatasetMeta::read(dir.path()) {
        Err(DatasetError::Meta { field, message, .. }) => (field, message),
        other => panic!("expected a field error, got {other:?}"),
    }
}

#[test]
fn malformed_dataset_json_names_the_field() {
    let good = serde_json::to_value(meta(0)).unwrap();

    let mut wrong_type = good.clone();
    wrong_type["seed"] = "eleven".into();
    assert_eq!(meta_error(&wrong_type.to_string()).0, "seed");

    let mut nested = good.clone();
    nested["sim"]["substeps"] = (-3).into();
    assert_eq!(meta_error(&nested.to_string()).0, "sim.substeps");

    let mut missing = good.clone();
    missing.as_object_mut().unwrap().remove("vocab");
    let (_, message) = meta_error(&missing.to_string());
    assert!(message.contains("vocab"), "{message}");

    let mut count = good.clone();
    count["count"] = 5.into();
    assert_eq!(meta_error(&count.to_string()).0, "count");

    let mut hostile = good;
    hostile["shards"] = serde_json::json!([{"file": "../../etc/passwd", "count": 0}]);
    assert_eq!(meta_error(&hostile.to_string()).0, "shards");
}

#[test]
fn truncated_shard_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path(), &samples());
    let path = dir.path().join("shard-00001.safetensors");
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let err = Dataset::open(dir.path()).unwrap().load_all().unwrap_err();
    assert!(err.to_string().contains("shard-00001"), "{err}");
}
