//! The grasp's own term (`[train] grasp_weight`): the squared distance in cm² between the
//! test-time path's grasp point and the demonstration's at the grasp steps, the first
//! `GRIP_STEPS` steps whose gripper command is closed. Invariants: the steps are exactly those
//! (none on a demonstration that never closes), the term is that distance (checked against a
//! hand computation from the samples in metres), absent at weight 0, and its gradient reaches
//! the encoders that generation reads and the trajectory decoder, nothing else.

mod common;

use candle_core::Device;
use mmvae_sim::expert::{CLOSE, GRIP_STEPS, OPEN};
use mmvae_trainer::objective::{grasp_error, test_path_trajectory};
use mmvae_trainer::train::start;

fn grasp_run(weight: f64) -> mmvae_trainer::config::RunConfig {
    let extra = format!("mvae_cross = true\ngrasp_weight = {weight}");
    mmvae_trainer::config::RunConfig::parse(&common::tiny_toml("mvae", true, "flatten", &extra))
        .unwrap()
}

/// Gripper commands per step, for one sample's trajectory of `common::T` steps.
fn with_gripper(sample: &mut mmvae_sim::dataset::Sample, gripper: [f32; common::T]) {
    let last = *sample.trajectory.last().unwrap();
    sample.trajectory.resize(common::T, last);
    for (step, g) in sample.trajectory.iter_mut().zip(gripper) {
        step[3] = g;
    }
}

/// Which steps of each row the batch marks as grasp steps.
fn grasp_steps(samples: &[mmvae_sim::dataset::Sample]) -> Vec<Vec<usize>> {
    let meta = common::meta(samples.len(), common::SIZE, common::T);
    let (_, data, _, _) = start(&grasp_run(1.0), &meta, samples, &Device::Cpu).unwrap();
    let rows: Vec<usize> = (0..samples.len()).collect();
    let mask = data.batch(&rows).unwrap().grasp.unwrap();
    mask.to_vec2::<f32>()
        .unwrap()
        .iter()
        .map(|row| (0..row.len()).filter(|&i| row[i] == 1.0).collect())
        .collect()
}

#[test]
fn the_grasp_steps_are_the_first_closed_ones() {
    assert_eq!(
        GRIP_STEPS, 5,
        "the cases below assume the expert's 5 closing steps"
    );
    let (o, c) = (OPEN, CLOSE);
    let mut samples = common::samples(4);
    // Closed from step 2 to the end: steps 2-6, not 7.
    with_gripper(&mut samples[0], [o, o, c, c, c, c, c, c]);
    // Closed, opened, closed again (a release and a push): the first five closed steps.
    with_gripper(&mut samples[1], [o, c, o, c, c, c, c, c]);
    // Never closed (a reach without a grasp): none.
    with_gripper(&mut samples[2], [o; common::T]);
    // Closed on the last step only.
    with_gripper(&mut samples[3], [o, o, o, o, o, o, o, c]);
    assert_eq!(
        grasp_steps(&samples),
        vec![vec![2, 3, 4, 5, 6], vec![1, 3, 4, 5, 6], vec![], vec![7]]
    );
}

/// The part `grasp` is mean_rows sum over the grasp steps of |100 (denormalised test-time
/// path - demonstration)_xyz|², the demonstration taken in metres from the samples; the loss
/// rises by the weight times it.
#[test]
fn the_grasp_term_is_the_squared_distance_in_cm_at_the_grasp_steps() {
    let samples = common::samples(20);
    let meta = common::meta(20, common::SIZE, common::T);
    let (t, data, _, _) = start(&grasp_run(2.0), &meta, &samples, &Device::Cpu).unwrap();
    let rows: Vec<usize> = (0..8).collect();
    let batch = data.batch(&rows).unwrap();
    let experts = t.model.experts(&batch.inputs()).unwrap();
    let pred = test_path_trajectory(&t.model, &experts).unwrap();
    let metres = t
        .model
        .denormalise(&pred)
        .unwrap()
        .to_vec3::<f32>()
        .unwrap();
    let mut want = 0f64;
    for (r, &i) in rows.iter().enumerate() {
        let closed = samples[i].trajectory.iter().enumerate();
        let closed = closed.filter(|(_, s)| s[3] < 0.0).take(GRIP_STEPS);
        for (step, demo) in closed {
            want += (0..3)
                .map(|a| (100.0 * (metres[r][step][a] as f64 - demo[a] as f64)).powi(2))
                .sum::<f64>();
        }
    }
    want /= rows.len() as f64;
    let got = grasp_error(&t.model, &pred, &batch).unwrap();
    let got = got.to_scalar::<f32>().unwrap() as f64;
    assert!((got - want).abs() < 1e-4 * want, "{got} vs {want}");
    common::check_weighted_term(
        &t,
        &batch,
        ("grasp", |o, w| o.grasp_weight = w),
        2.0,
        want,
        "grasp",
    );
}

/// Differentiating the term alone: what generation reads (the image and language encoders, the
/// trajectory decoder) gets a non-zero gradient; the trajectory's encoder and the other
/// decoders none.
#[test]
fn the_grasp_gradient_reaches_the_generation_path_only() {
    let samples = common::samples(20);
    let meta = common::meta(20, common::SIZE, common::T);
    let (t, data, _, _) = start(&grasp_run(1.0), &meta, &samples, &Device::Cpu).unwrap();
    let batch = data.batch(&(0..8).collect::<Vec<_>>()).unwrap();
    let experts = t.model.experts(&batch.inputs()).unwrap();
    let pred = test_path_trajectory(&t.model, &experts).unwrap();
    let grads = grasp_error(&t.model, &pred, &batch)
        .unwrap()
        .backward()
        .unwrap();
    let norm = |prefix: &str| common::grad_norm(&t, &grads, prefix);
    for prefix in ["img_enc.", "lang_enc.", "traj_dec."] {
        assert!(norm(prefix) > 0.0, "no gradient reaches {prefix}");
    }
    for prefix in ["traj_enc.", "img_dec.", "lang_dec."] {
        assert_eq!(norm(prefix), 0.0, "{prefix} gets a gradient");
    }
}

#[test]
fn a_negative_grasp_weight_is_named() {
    let text = common::tiny_toml("mvae", false, "flatten", "grasp_weight = -1.0");
    let err = mmvae_trainer::config::RunConfig::parse(&text).unwrap_err();
    assert!(err.to_string().contains("grasp_weight"), "{err}");
}
