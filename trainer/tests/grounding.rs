//! Grounding the named object among distractors: `[train] target_position_weight` adds the
//! squared error of a training-only head that reads the named object's x, y from the image +
//! instruction point estimate, `object_positions_weight` that of a head that reads every
//! object's x, y by kind from the image expert's mean, and `lr_warmup_epochs` ramps the
//! learning rate up from 0. Invariants: each term is that squared error (checked against a
//! hand computation), its gradient reaches the encoders it reads, the heads' variables never
//! enter the model file, a run with the heads resumes bit for bit, and the ramp is linear.

mod common;

use candle_core::{Device, Tensor};
use mmvae_sim::scene::ObjectKind;
use mmvae_trainer::grounding::{HEAD_PREFIX, OBJECTS_PREFIX, OBJECT_VALUES};
use mmvae_trainer::noise::Noise;
use mmvae_trainer::objective::evaluate;
use mmvae_trainer::train::{fit, start, Trainer, CHECKPOINT};

fn grounded_run(weight: f64) -> mmvae_trainer::config::RunConfig {
    let extra = format!(
        "mvae_cross = true\ntarget_position_weight = {weight}\nobject_positions_weight = {weight}"
    );
    mmvae_trainer::config::RunConfig::parse(&common::tiny_toml("mvae", true, "flatten", &extra))
        .unwrap()
}

/// The part `target_position` is mean_rows sum_xy (head(PoE mean of image + instruction) -
/// (pose_xy - traj mean_xy) / traj std_xy)^2, computed here from the samples' scenes; the loss
/// rises by the weight times it.
#[test]
fn target_position_term_is_the_heads_squared_error_against_the_scene() {
    let samples = common::samples(20);
    let meta = common::meta(20, common::SIZE, common::T);
    let (t, data, _, _) = start(&grounded_run(3.0), &meta, &samples, &Device::Cpu).unwrap();
    let rows: Vec<usize> = (0..8).collect();
    let batch = data.batch(&rows).unwrap();
    let (mean, _) = t
        .model
        .encode(
            batch.images.as_ref(),
            None,
            batch
                .tokens
                .as_ref()
                .map(|tk| (tk, batch.tok_len.as_slice())),
        )
        .unwrap();
    let head = t.model.target_head.as_ref().unwrap();
    let pred = head.forward(&mean).unwrap().to_vec2::<f32>().unwrap();
    let traj = t.model.cfg.trajectory.as_ref().unwrap();
    let want: f64 = rows
        .iter()
        .map(|&i| {
            let scene = &samples[i].scene;
            let pose = scene.objects[scene.target].pose;
            (0..2)
                .map(|k| {
                    let target = (pose[k] as f64 - traj.mean[k] as f64) / traj.std[k] as f64;
                    (pred[i][k] as f64 - target).powi(2)
                })
                .sum::<f64>()
        })
        .sum::<f64>()
        / rows.len() as f64;
    common::check_weighted_term(
        &t,
        &batch,
        ("target_position", |o, w| o.target_position_weight = w),
        3.0,
        want,
        "target_position",
    );
}

/// Differentiating the term alone: the image and language encoders and the head get a non-zero
/// gradient, the trajectory's encoder and every decoder none.
#[test]
fn target_position_gradient_reaches_the_image_and_language_encoders() {
    let samples = common::samples(20);
    let meta = common::meta(20, common::SIZE, common::T);
    let (t, data, _, _) = start(&grounded_run(1.0), &meta, &samples, &Device::Cpu).unwrap();
    let batch = data.batch(&(0..8).collect::<Vec<_>>()).unwrap();
    let experts = t.model.experts(&batch.inputs()).unwrap();
    let term = mmvae_trainer::objective::target_position_nll(&t.model, &batch, &experts).unwrap();
    let grads = term.backward().unwrap();
    let norm = |prefix: &str| common::grad_norm(&t, &grads, prefix);
    for prefix in ["img_enc.", "lang_enc.", HEAD_PREFIX] {
        assert!(norm(prefix) > 0.0, "no gradient reaches {prefix}");
    }
    for prefix in [
        "traj_enc.",
        "img_dec.",
        "traj_dec.",
        "lang_dec.",
        OBJECTS_PREFIX,
    ] {
        assert_eq!(norm(prefix), 0.0, "{prefix} gets a gradient");
    }
}

/// The part `object_positions` is mean_rows sum over the kinds present of (head(image mean) -
/// (pose_xy - traj mean_xy) / traj std_xy)^2, by hand from the samples' scenes (one object of
/// kind apple each); its gradient reaches the image encoder and its head, nothing else.
#[test]
fn object_positions_term_is_the_masked_error_of_the_image_experts_reading() {
    let samples = common::samples(20);
    let meta = common::meta(20, common::SIZE, common::T);
    let (t, data, _, _) = start(&grounded_run(3.0), &meta, &samples, &Device::Cpu).unwrap();
    let rows: Vec<usize> = (0..8).collect();
    let batch = data.batch(&rows).unwrap();
    let experts = t.model.experts(&batch.inputs()).unwrap();
    let (_, image) = &experts[0];
    let head = t.model.objects_head.as_ref().unwrap();
    let pred = head.forward(&image.mu).unwrap().to_vec2::<f32>().unwrap();
    assert_eq!(pred[0].len(), OBJECT_VALUES);
    let traj = t.model.cfg.trajectory.as_ref().unwrap();
    let mut want = 0f64;
    for &i in &rows {
        for o in &samples[i].scene.objects {
            let k = ObjectKind::ALL
                .iter()
                .position(|&kind| kind == o.kind)
                .unwrap();
            for a in 0..2 {
                let target = (o.pose[a] as f64 - traj.mean[a] as f64) / traj.std[a] as f64;
                want += (pred[i][2 * k + a] as f64 - target).powi(2);
            }
        }
    }
    want /= rows.len() as f64;
    let term = mmvae_trainer::objective::object_positions_nll(&t.model, &batch, &experts).unwrap();
    let got = term.to_scalar::<f32>().unwrap() as f64;
    assert!(want > 0.0);
    assert!((got - want).abs() < 1e-4 * want, "{got} vs {want}");
    let e = evaluate(
        &t.model,
        &batch,
        &t.train.objective(),
        &mut Noise::new(5, 0),
    )
    .unwrap();
    let part = e
        .parts
        .iter()
        .find(|(k, _)| *k == "object_positions")
        .unwrap();
    assert!((part.1.to_scalar::<f32>().unwrap() as f64 - want).abs() < 1e-4 * want);
    let grads = term.backward().unwrap();
    let reached = |prefix: &str| {
        t.named_vars()
            .iter()
            .filter(|(n, _)| n.starts_with(prefix))
            .any(|(_, v)| grads.get(v.as_tensor()).is_some())
    };
    assert!(reached("img_enc.") && reached(OBJECTS_PREFIX));
    for prefix in [
        "lang_enc.",
        "traj_enc.",
        "img_dec.",
        "traj_dec.",
        HEAD_PREFIX,
    ] {
        assert!(!reached(prefix), "{prefix} gets a gradient");
    }
}

/// lr_warmup_epochs = 1 over tiny_toml's lr 3e-3: 0 at the start, half at 0.5 epochs, the
/// schedule's value from 1 epoch on, times the cosine where that is the schedule.
#[test]
fn the_learning_rate_ramps_linearly_over_the_warmup() {
    let run = |extra: &str| {
        mmvae_trainer::config::RunConfig::parse(&common::tiny_toml("mvae", false, "flatten", extra))
            .unwrap()
    };
    let warm = run("lr_warmup_epochs = 1.0");
    let at = |p: f64| warm.train.lr_at(p);
    assert_eq!(
        (at(0.0), at(0.5), at(1.0), at(1.7)),
        (0.0, 1.5e-3, 3e-3, 3e-3)
    );
    let cosine = run("lr_warmup_epochs = 1.0\nlr_schedule = \"cosine\"");
    assert!(
        (cosine.train.lr_at(0.5) - 0.5 * run("lr_schedule = \"cosine\"").train.lr_at(0.5)).abs()
            < 1e-15
    );
    assert!((cosine.train.lr_at(1.0) - 1.5e-3).abs() < 1e-12);
    let text = common::tiny_toml("mvae", false, "flatten", "lr_warmup_epochs = -1.0");
    let err = mmvae_trainer::config::RunConfig::parse(&text).unwrap_err();
    assert!(err.to_string().contains("lr_warmup_epochs"), "{err}");
}

fn tensor_names(path: &std::path::Path) -> Vec<String> {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut names: Vec<String> = st.names().into_iter().map(String::from).collect();
    names.sort();
    names
}

/// A run with the heads trains them (its weights move), checkpoints it, and exports a model file
/// with exactly the tensor names of a run without it; the file loads as a model.
#[test]
fn the_grounding_head_never_enters_the_model_file() {
    let samples = common::samples(20);
    let meta = common::meta(20, common::SIZE, common::T);
    let dir = tempfile::tempdir().unwrap();
    let mut files = Vec::new();
    for weight in [0.0, 2.0] {
        let mut run = grounded_run(weight);
        run.train.epochs = 1;
        let (mut t, data, tr, va) = start(&run, &meta, &samples, &Device::Cpu).unwrap();
        let is_head = |n: &str| n.starts_with(HEAD_PREFIX) || n.starts_with(OBJECTS_PREFIX);
        let head_vars = t.named_vars().into_iter().filter(|(n, _)| is_head(n));
        let before: Vec<Tensor> = head_vars
            .map(|(_, v)| v.as_tensor().copy().unwrap())
            .collect();
        assert_eq!(before.is_empty(), weight == 0.0, "weight {weight}");
        let out = dir.path().join(format!("run-{weight}"));
        std::fs::create_dir_all(&out).unwrap();
        fit(&mut t, &data, &tr, &va, &out, |_| Ok(())).unwrap();
        let after = t.named_vars().into_iter().filter(|(n, _)| is_head(n));
        for ((name, v), b) in after.zip(&before) {
            let moved = (v.as_tensor() - b)
                .unwrap()
                .abs()
                .unwrap()
                .sum_all()
                .unwrap();
            assert!(
                moved.to_scalar::<f32>().unwrap() > 0.0,
                "{name} did not train"
            );
        }
        let file = dir.path().join(format!("model-{weight}.safetensors"));
        mmvae_trainer::export::export(&t.varmap, &t.model.cfg, &file).unwrap();
        mmvae_trainer::model::MultimodalVae::load(&file).unwrap();
        let checkpoint = tensor_names(&out.join(CHECKPOINT));
        for prefix in [HEAD_PREFIX, OBJECTS_PREFIX] {
            let in_checkpoint = checkpoint.iter().any(|n| n.contains(prefix));
            assert_eq!(in_checkpoint, weight > 0.0, "{prefix}, weight {weight}");
        }
        files.push(file);
    }
    let (off, on) = (tensor_names(&files[0]), tensor_names(&files[1]));
    assert!(!off.is_empty());
    assert_eq!(off, on);
    assert!(on
        .iter()
        .all(|n| !n.contains(HEAD_PREFIX) && !n.contains(OBJECTS_PREFIX)));
}

/// One epoch, a resume from its checkpoint for the second: the model's and the head's weights
/// equal those of two epochs straight.
#[test]
fn a_run_with_the_head_resumes_bit_for_bit() {
    let samples = common::samples(20);
    let meta = common::meta(20, common::SIZE, common::T);
    let weights = |t: &Trainer| -> Vec<Vec<f32>> {
        t.named_vars()
            .iter()
            .map(|(_, v)| v.as_tensor().flatten_all().unwrap().to_vec1().unwrap())
            .collect()
    };
    let mut run = grounded_run(2.0);
    run.train.epochs = 2;
    let (mut a, data, tr, va) = start(&run, &meta, &samples, &Device::Cpu).unwrap();
    let dir_a = tempfile::tempdir().unwrap();
    fit(&mut a, &data, &tr, &va, dir_a.path(), |_| Ok(())).unwrap();
    run.train.epochs = 1;
    let (mut b, data, tr, va) = start(&run, &meta, &samples, &Device::Cpu).unwrap();
    let dir_b = tempfile::tempdir().unwrap();
    fit(&mut b, &data, &tr, &va, dir_b.path(), |_| Ok(())).unwrap();
    let mut b = Trainer::load_checkpoint(&dir_b.path().join(CHECKPOINT), &Device::Cpu).unwrap();
    b.train.epochs = 2;
    fit(&mut b, &data, &tr, &va, dir_b.path(), |_| Ok(())).unwrap();
    assert_eq!(weights(&a), weights(&b));
}

#[test]
fn a_negative_target_position_weight_is_named() {
    let text = common::tiny_toml("mvae", false, "flatten", "target_position_weight = -1.0");
    let err = mmvae_trainer::config::RunConfig::parse(&text).unwrap_err();
    assert!(err.to_string().contains("target_position_weight"), "{err}");
}
