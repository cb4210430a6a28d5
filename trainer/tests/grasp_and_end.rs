//! The grasp's and the end's own terms (`[train] grasp_weight`, `end_weight`): the squared
//! distance in cm² between the test-time path's positions and the demonstration's, at the grasp
//! steps (the first `GRIP_STEPS` steps whose gripper command is closed) and at the last step.
//! Invariants: the grasp steps are exactly those (none on a demonstration that never closes),
//! each term is that distance (checked against a hand computation from the samples in metres,
//! the end against the demonstration's own last step however long it is), absent at weight 0,
//! and its gradient reaches the encoders that generation reads and the trajectory decoder,
//! nothing else.

mod common;

use candle_core::Device;
use mmvae_sim::dataset::Sample;
use mmvae_sim::expert::{CLOSE, GRIP_STEPS, OPEN};
use mmvae_trainer::data::Batch;
use mmvae_trainer::objective::{end_error, grasp_error, test_path_trajectory};
use mmvae_trainer::train::{start, Trainer};

/// The tiny MVAE run with `key = weight` in its `[train]`.
fn run_with(key: &str, weight: f64) -> mmvae_trainer::config::RunConfig {
    let extra = format!("mvae_cross = true\n{key} = {weight}");
    mmvae_trainer::config::RunConfig::parse(&common::tiny_toml("mvae", true, "flatten", &extra))
        .unwrap()
}

/// mean over `rows` of the sum over each row's `steps` of |100 (denormalised `pred` -
/// demonstration)_xyz|², the demonstration's step taken in metres from `samples`.
fn hand_cm2(
    t: &Trainer,
    pred: &candle_core::Tensor,
    samples: &[Sample],
    rows: &[usize],
    steps: impl Fn(&Sample) -> Vec<(usize, [f32; 4])>,
) -> f64 {
    let metres = t.model.denormalise(pred).unwrap().to_vec3::<f32>().unwrap();
    let mut sum = 0f64;
    for (r, &i) in rows.iter().enumerate() {
        for (step, demo) in steps(&samples[i]) {
            sum += (0..3)
                .map(|a| (100.0 * (metres[r][step][a] as f64 - demo[a] as f64)).powi(2))
                .sum::<f64>();
        }
    }
    sum / rows.len() as f64
}

/// A trained-from-init tiny run with `key = weight` on 20 samples (`edit` may shape them), its
/// first 8 rows as a batch, and that batch's test-time path.
fn first_batch(
    key: &str,
    weight: f64,
    edit: impl Fn(&mut [Sample]),
) -> (Trainer, Vec<Sample>, Batch, candle_core::Tensor) {
    let mut samples = common::samples(20);
    edit(&mut samples);
    let meta = common::meta(20, common::SIZE, common::T);
    let (t, data, _, _) = start(&run_with(key, weight), &meta, &samples, &Device::Cpu).unwrap();
    let batch = data.batch(&(0..8).collect::<Vec<_>>()).unwrap();
    let experts = t.model.experts(&batch.inputs()).unwrap();
    let pred = test_path_trajectory(&t.model, &experts).unwrap();
    (t, samples, batch, pred)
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
    let (_, data, _, _) =
        start(&run_with("grasp_weight", 1.0), &meta, samples, &Device::Cpu).unwrap();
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
/// path - demonstration)_xyz|² (the part `evaluate` reports); the loss rises by the weight
/// times it.
#[test]
fn the_grasp_term_is_the_squared_distance_in_cm_at_the_grasp_steps() {
    let (t, samples, batch, pred) = first_batch("grasp_weight", 2.0, |_| ());
    let rows: Vec<usize> = (0..8).collect();
    let want = hand_cm2(&t, &pred, &samples, &rows, |s| {
        let closed = s.trajectory.iter().copied().enumerate();
        closed
            .filter(|(_, s)| s[3] < 0.0)
            .take(GRIP_STEPS)
            .collect()
    });
    common::check_weighted_term(
        &t,
        &batch,
        ("grasp", |o, w| o.grasp_weight = w),
        2.0,
        want,
        "grasp",
    );
}

/// The part `end` is mean_rows |100 (denormalised test-time path at its last step -
/// demonstration's last step)_xyz|²: a demonstration shorter than the decoder's steps is
/// compared at its own end, where the padding holds it; the loss rises by the weight times it.
#[test]
fn the_end_term_is_the_squared_distance_in_cm_at_the_last_step() {
    let shorten = |s: &mut [Sample]| {
        for (i, sample) in s.iter_mut().enumerate() {
            sample.trajectory.truncate(common::T - i % 3);
        }
    };
    let (t, samples, batch, pred) = first_batch("end_weight", 3.0, shorten);
    assert!(samples[..8].iter().any(|s| s.trajectory.len() < common::T));
    let rows: Vec<usize> = (0..8).collect();
    let want = hand_cm2(&t, &pred, &samples, &rows, |s| {
        vec![(common::T - 1, *s.trajectory.last().unwrap())]
    });
    common::check_weighted_term(
        &t,
        &batch,
        ("end", |o, w| o.end_weight = w),
        3.0,
        want,
        "end",
    );
}

/// Differentiating either term alone: what generation reads (the image and language encoders,
/// the trajectory decoder) gets a non-zero gradient; the trajectory's encoder and the other
/// decoders none.
#[test]
fn the_grasp_and_end_gradients_reach_the_generation_path_only() {
    type Term = fn(
        &mmvae_trainer::model::MultimodalVae,
        &candle_core::Tensor,
        &Batch,
    ) -> anyhow::Result<candle_core::Tensor>;
    let terms: [(&str, Term); 2] = [("grasp_weight", grasp_error), ("end_weight", end_error)];
    for (key, term) in terms {
        let (t, _, batch, pred) = first_batch(key, 1.0, |_| ());
        let grads = term(&t.model, &pred, &batch).unwrap().backward().unwrap();
        let norm = |prefix: &str| common::grad_norm(&t, &grads, prefix);
        for prefix in ["img_enc.", "lang_enc.", "traj_dec."] {
            assert!(norm(prefix) > 0.0, "{key}: no gradient reaches {prefix}");
        }
        for prefix in ["traj_enc.", "img_dec.", "lang_dec."] {
            assert_eq!(norm(prefix), 0.0, "{key}: {prefix} gets a gradient");
        }
    }
}

#[test]
fn negative_grasp_and_end_weights_are_named() {
    for key in ["grasp_weight", "end_weight"] {
        let text = common::tiny_toml("mvae", false, "flatten", &format!("{key} = -1.0"));
        let err = mmvae_trainer::config::RunConfig::parse(&text).unwrap_err();
        assert!(err.to_string().contains(key), "{key}: {err}");
    }
}
