//! The training loop's files and determinism: a resumed run equals an uninterrupted one, the
//! metrics CSV is written and the after-epoch hook sees every epoch.

mod common;

use candle_core::{Device, Tensor};
use mmvae_trainer::config::{from_toml, TrainConfig, TrainOverrides};
use mmvae_trainer::model::Inputs;
use mmvae_trainer::progress::Progress;
use mmvae_trainer::train::{fit, start, Trainer, BEST, CHECKPOINT, METRICS};

fn weights(t: &Trainer) -> Vec<Vec<f32>> {
    mmvae_trainer::export::model_tensors(&t.varmap, &t.model.cfg)
        .unwrap()
        .into_iter()
        .map(|(_, v)| v.flatten_all().unwrap().to_vec1().unwrap())
        .collect()
}

/// Two epochs straight, and one epoch then a resume from its checkpoint for the second, with
/// `workers` data-parallel workers: the weights and histories are equal. Returns the straight
/// run and the resumed run's folder.
fn resumed_equals_uninterrupted(workers: usize) -> (Trainer, tempfile::TempDir) {
    let samples = common::samples(20);
    let meta = common::meta(20, common::SIZE, common::T);
    let mut run = common::tiny_run("mvae");
    run.train.epochs = 2;
    run.train.workers = workers;
    let (mut a, data, tr, va) = start(&run, &meta, &samples, &Device::Cpu).unwrap();
    let dir_a = tempfile::tempdir().unwrap();
    let mut seen = Vec::new();
    fit(&mut a, &data, &tr, &va, dir_a.path(), |h| {
        seen.push(h.len());
        Ok(())
    })
    .unwrap();
    assert_eq!(
        seen,
        [1, 2],
        "the hook runs after every epoch with the history so far"
    );

    run.train.epochs = 1;
    let (mut b, data, tr, va) = start(&run, &meta, &samples, &Device::Cpu).unwrap();
    let dir_b = tempfile::tempdir().unwrap();
    fit(&mut b, &data, &tr, &va, dir_b.path(), |_| Ok(())).unwrap();
    let mut b = Trainer::load_checkpoint(&dir_b.path().join(CHECKPOINT), &Device::Cpu).unwrap();
    assert_eq!(b.history.len(), 1);
    assert_eq!(b.train.workers, workers);
    b.train.epochs = 2;
    fit(&mut b, &data, &tr, &va, dir_b.path(), |_| Ok(())).unwrap();

    assert_eq!(weights(&a), weights(&b), "{workers} workers");
    // The history passes through JSON in the checkpoint: compare at f32 precision.
    let strip = |t: &Trainer| {
        t.history
            .iter()
            .map(|h| {
                (
                    h.train_loss as f32,
                    h.val_loss as f32,
                    h.val_traj_err_m.map(|e| e as f32),
                )
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(strip(&a), strip(&b), "{workers} workers");
    (a, dir_b)
}

#[test]
fn resumed_training_equals_uninterrupted_training() {
    let (_, dir_b) = resumed_equals_uninterrupted(1);
    let csv = std::fs::read_to_string(dir_b.path().join(METRICS)).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 3, "{csv}");
    assert!(
        lines[0].starts_with("epoch,train_loss,val_loss,val_traj_err_m,samples_per_s,train_image"),
        "{csv}"
    );
}

#[test]
fn two_workers_repeat_bit_for_bit_and_resume_as_one_run() {
    let (first, _) = resumed_equals_uninterrupted(2);
    let (second, _) = resumed_equals_uninterrupted(2);
    assert_eq!(weights(&first), weights(&second));
    // The workers draw their own noise streams: not the one-worker run's bits.
    let (one, _) = resumed_equals_uninterrupted(1);
    assert_ne!(weights(&first), weights(&one));
}

#[test]
fn the_best_model_file_is_the_epoch_with_the_lowest_validation_trajectory_error() {
    let samples = common::samples(20);
    let meta = common::meta(20, common::SIZE, common::T);
    let mut run = common::tiny_run("mvae");
    run.train.epochs = 1;
    let (mut t, data, tr, va) = start(&run, &meta, &samples, &Device::Cpu).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut exports = Vec::new();
    for epochs in 1..=5 {
        t.train.epochs = epochs;
        fit(&mut t, &data, &tr, &va, dir.path(), |_| Ok(())).unwrap();
        let path = dir.path().join(format!("epoch-{epochs}.safetensors"));
        mmvae_trainer::export::export(&t.varmap, &t.model.cfg, &path).unwrap();
        exports.push(std::fs::read(path).unwrap());
    }
    let errs: Vec<f64> = t
        .history
        .iter()
        .map(|h| h.val_traj_err_m.unwrap())
        .collect();
    let argmin = (0..errs.len())
        .min_by(|&a, &b| errs[a].total_cmp(&errs[b]))
        .unwrap();
    let best = std::fs::read(dir.path().join(BEST)).unwrap();
    assert!(
        best == exports[argmin],
        "best is not epoch {argmin} of {errs:?}"
    );
}

#[test]
fn a_missing_checkpoint_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let err = Trainer::load_checkpoint(&dir.path().join(CHECKPOINT), &Device::Cpu)
        .err()
        .unwrap();
    assert!(
        format!("{err:#}").contains("checkpoint.safetensors"),
        "{err:#}"
    );
}

#[test]
fn bad_train_options_are_named() {
    let text = common::tiny_toml("mvae", false, "flatten", "")
        .replace("batch_size = 16", "batch_size = 0");
    let err = mmvae_trainer::config::RunConfig::parse(&text).unwrap_err();
    assert!(err.to_string().contains("batch_size"), "{err}");
    let text = common::tiny_toml("mvae", false, "flatten", "")
        .replace("recon = \"sigma\"", "recon = \"l1\"");
    assert!(mmvae_trainer::config::RunConfig::parse(&text).is_err());
    let text = common::tiny_toml("mvae", false, "flatten", "kl_warmup_epochs = -1.0");
    let err = mmvae_trainer::config::RunConfig::parse(&text).unwrap_err();
    assert!(err.to_string().contains("kl_warmup_epochs"), "{err}");
    let text = common::tiny_toml("mvae", false, "flatten", "test_path_weight = -1.0");
    let err = mmvae_trainer::config::RunConfig::parse(&text).unwrap_err();
    assert!(err.to_string().contains("test_path_weight"), "{err}");
    let text = common::tiny_toml("mvae", false, "flatten", "caption_path_weight = -1.0");
    let err = mmvae_trainer::config::RunConfig::parse(&text).unwrap_err();
    assert!(err.to_string().contains("caption_path_weight"), "{err}");
    let text = common::tiny_toml("mvae", false, "flatten", "film_dropout = 1.5");
    let err = mmvae_trainer::config::RunConfig::parse(&text).unwrap_err();
    assert!(err.to_string().contains("train.film_dropout"), "{err}");
    let text = common::tiny_toml("mvae", false, "flatten", "workers = 0");
    let err = mmvae_trainer::config::RunConfig::parse(&text).unwrap_err();
    assert!(err.to_string().contains("train.workers"), "{err}");
}

#[test]
fn every_committed_run_config_parses() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut checked = 0;
    for dir in [root.join("configs"), root.join("../models")] {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            if name.ends_with(".toml") && !name.starts_with("grid-") {
                mmvae_trainer::config::RunConfig::from_file(&path)
                    .unwrap_or_else(|e| panic!("{e:#}"));
                checked += 1;
            }
        }
    }
    assert!(checked >= 4, "{checked} configs");
}

#[test]
fn every_shipped_mse_twin_is_its_models_recipe_with_the_squared_error_alone() {
    // models/NAME-mse.train.toml is NAME.train.toml with recon = "mse" and nothing else, so the
    // loss comparison (docs/training.md) compares the loss alone.
    use mmvae_trainer::config::RunConfig;
    use mmvae_trainer::loss::Recon;
    let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    let mut twins = 0;
    for entry in std::fs::read_dir(&models).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let Some(base) = name.strip_suffix("-mse.train.toml") else {
            continue;
        };
        let twin = RunConfig::from_file(&path).unwrap();
        let mut want = RunConfig::from_file(&models.join(format!("{base}.train.toml"))).unwrap();
        assert_eq!(want.train.recon, Recon::Sigma, "{base}.train.toml");
        want.train.recon = Recon::Mse;
        assert_eq!(
            twin, want,
            "{name} differs from {base}.train.toml beyond recon"
        );
        twins += 1;
    }
    assert!(twins >= 5, "{twins} twins");
}

#[test]
fn misspelt_model_keys_are_named_with_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.toml");
    let good = common::tiny_toml("mvae", false, "flatten", "");
    for (from, to, key) in [
        (
            "[model.trajectory]\n",
            "[model.trajectory]\nmemory_token = 4\n",
            "`model.trajectory.memory_token`",
        ),
        (
            "latent_dim = 8",
            "latent_dim = 8\nlatent_dims = 8",
            "`model.latent_dims`",
        ),
        (
            "enc_hidden = 32",
            "enc_hidden = 32\nenc_hiden = 32",
            "`model.image.enc_hiden`",
        ),
        (
            "[model.language]\n",
            "[model.language]\nhead = 2\n",
            "`model.language.head`",
        ),
        (
            "enc_convs = [{ out = 8,",
            "enc_convs = [{ strides = 2, out = 8,",
            "`model.image.enc_convs[0].strides`",
        ),
    ] {
        std::fs::write(&path, good.replacen(from, to, 1)).unwrap();
        let err = format!(
            "{:#}",
            mmvae_trainer::config::RunConfig::from_file(&path).unwrap_err()
        );
        assert!(err.contains(key) && err.contains("run.toml"), "{err}");
    }
    // What the dataset decides is not a recipe's to write.
    for (from, to, key) in [
        (
            "latent_dim = 8",
            "latent_dim = 8\nformat_version = \"1.2\"",
            "format_version",
        ),
        ("enc_hidden = 32", "enc_hidden = 32\nsize = 64", "size"),
        (
            "[model.trajectory]\n",
            "[model.trajectory]\nmax_len = 8\n",
            "max_len",
        ),
        (
            "[model.language]\n",
            "[model.language]\nvocab = [\"<pad>\"]\n",
            "vocab",
        ),
    ] {
        let err = mmvae_trainer::config::RunConfig::parse(&good.replacen(from, to, 1));
        let err = format!("{:#}", err.unwrap_err());
        assert!(err.contains(&format!("unknown field `{key}`")), "{err}");
    }
    // The spelling the config knows trains with 4 memory tokens.
    let text = good.replacen(
        "[model.trajectory]\n",
        "[model.trajectory]\nmemory_tokens = 4\n",
        1,
    );
    let run = mmvae_trainer::config::RunConfig::parse(&text).unwrap();
    assert_eq!(run.model.trajectory.unwrap().memory_tokens, 4);
}

#[test]
fn train_overrides_replace_the_named_keys_and_bad_ones_are_named() {
    let run = common::tiny_run("mvae");
    let overrides = TrainOverrides {
        test_path_weight: Some(4.0),
        logvar_ceiling: Some(-1.0),
        ..TrainOverrides::default()
    };
    let changed = run.with_train(&overrides).unwrap();
    assert_eq!(changed.train.test_path_weight, 4.0);
    assert_eq!(changed.train.logvar_ceiling, Some(-1.0));
    let mut rest = changed.train.clone();
    (rest.test_path_weight, rest.logvar_ceiling) =
        (run.train.test_path_weight, run.train.logvar_ceiling);
    assert_eq!(rest, run.train, "only the named keys change");
    let bad = |text: &str| {
        let e = from_toml::<TrainOverrides>(text).and_then(|o| run.with_train(&o));
        format!("{:#}", e.unwrap_err())
    };
    let e = bad("test_path_wieght = 4.0");
    assert!(e.contains("unknown field `test_path_wieght`"), "{e}");
    let e = bad("test_path_weight = -4.0");
    assert!(e.contains("test_path_weight"), "{e}");
    let e = bad("epochs = \"many\"");
    assert!(e.contains("`epochs`"), "{e}");
}

/// Every `[train]` key is an override under its own name that replaces that key alone: each
/// value below differs from tiny_toml's, so a key that moved nothing or moved another shows.
#[test]
fn every_train_key_overrides_itself_alone() {
    let every_key = "seed = 9\nepochs = 7\nbatch_size = 5\nlr = 0.5\nlr_schedule = \"cosine\"\n\
        lr_warmup_epochs = 1.5\nweight_decay = 0.25\namsgrad = false\nval_fraction = 0.3\n\
        recon = \"mse\"\nbeta = 0.75\nkl_warmup_epochs = 2.5\nmvae_subsets = \"all\"\n\
        mvae_cross = true\nrescale_image = true\nlogvar_ceiling = 1.5\ntest_path_weight = 2.0\n\
        caption_path_weight = 3.0\ntarget_position_weight = 4.0\nobject_positions_weight = 5.0\n\
        grasp_weight = 6.0\nend_weight = 7.0\nfilm_dropout = 0.25\nmmvae_objective = \"iwae\"\nk = 3\n\
        workers = 2\n";
    let want: TrainConfig = from_toml(every_key).unwrap();
    let base = common::tiny_run("mvae").train;
    let table = |t: &TrainConfig| toml::Table::try_from(t).unwrap();
    let (want_keys, base_keys) = (table(&want), table(&base));
    assert_eq!(
        want_keys.len(),
        every_key.lines().count(),
        "a key is missing here"
    );
    for (key, value) in &want_keys {
        assert_ne!(base_keys.get(key), Some(value), "{key} would not show");
        let one: TrainOverrides = from_toml(&format!("{key} = {value}")).unwrap();
        let mut expected = base_keys.clone();
        expected.insert(key.clone(), value.clone());
        assert_eq!(table(&one.apply(&base).unwrap()), expected, "{key}");
    }
    let all: TrainOverrides = from_toml(every_key).unwrap();
    assert_eq!(all.apply(&base).unwrap(), want);
    assert_eq!(TrainOverrides::default().apply(&want).unwrap(), want);
}

#[test]
fn the_kl_weight_ramps_from_zero_to_beta_over_the_warmup() {
    let text = common::tiny_toml(
        "mvae",
        false,
        "flatten",
        "beta = 0.5\nkl_warmup_epochs = 2.0",
    );
    let run = mmvae_trainer::config::RunConfig::parse(&text).unwrap();
    let at = |p: f64| run.train.beta_at(p);
    assert_eq!((at(0.0), at(1.0), at(2.0), at(7.5)), (0.0, 0.25, 0.5, 0.5));
    let plain =
        mmvae_trainer::config::RunConfig::parse(&common::tiny_toml("mvae", false, "flatten", ""));
    assert_eq!(plain.unwrap().train.beta_at(0.0), 1.0);
}

#[test]
fn the_cosine_schedule_anneals_the_learning_rate_to_zero_over_the_run() {
    let text = common::tiny_toml("mvae", false, "flatten", "lr_schedule = \"cosine\"");
    let run = mmvae_trainer::config::RunConfig::parse(&text).unwrap();
    let at = |p: f64| run.train.lr_at(p);
    // tiny_toml: lr 3e-3 over 2 epochs.
    let half_way = 3e-3 * 0.5 * (1.0 + std::f64::consts::FRAC_1_SQRT_2);
    assert_eq!((at(0.0), at(2.0), at(5.0)), (3e-3, 0.0, 0.0));
    assert!((at(1.0) - 1.5e-3).abs() < 1e-12 && (at(0.5) - half_way).abs() < 1e-12);
    let plain =
        mmvae_trainer::config::RunConfig::parse(&common::tiny_toml("mvae", false, "flatten", ""));
    assert_eq!(plain.unwrap().train.lr_at(1.5), 3e-3);
    // The trainer steps with it: 18 training rows in batches of 16, so an epoch's last step
    // is taken at progress 0.5.
    let samples = common::samples(20);
    let meta = common::meta(20, common::SIZE, common::T);
    let (mut t, data, tr, _) = start(&run, &meta, &samples, &Device::Cpu).unwrap();
    assert_eq!((tr.len(), run.train.batch_size), (18, 16));
    t.train_epoch(&data, &tr, &Progress::quiet()).unwrap();
    assert_eq!(t.opt.lr, at(0.5));
    let bad = common::tiny_toml("mvae", false, "flatten", "lr_schedule = \"linear\"");
    let err = mmvae_trainer::config::RunConfig::parse(&bad).unwrap_err();
    assert!(format!("{err:#}").contains("lr_schedule"), "{err:#}");
}

#[test]
fn a_sample_that_does_not_fit_the_model_is_named() {
    let meta = common::meta(6, common::SIZE, common::T);
    let mut samples = common::samples(6);
    samples[3].tokens.clear();
    let err = start(&common::tiny_run("mvae"), &meta, &samples, &Device::Cpu)
        .err()
        .unwrap();
    assert!(err.to_string().contains("sample 3"), "{err}");
    let mut samples = common::samples(6);
    samples[4].tokens = vec![42];
    let err = start(&common::tiny_run("mvae"), &meta, &samples, &Device::Cpu)
        .err()
        .unwrap();
    assert!(err.to_string().contains("sample 4"), "{err}");
}

#[test]
fn mvae_cross_reconstructs_every_modality_from_every_subset() {
    // Same weights, batch and noise: the subsets, their samples and the KL are the same; with
    // `mvae_cross` the image and trajectory terms add the subsets that lack those modalities.
    use mmvae_trainer::noise::Noise;
    use mmvae_trainer::objective::evaluate;
    let samples = common::samples(8);
    let meta = common::meta(8, common::SIZE, common::T);
    let mut run = common::tiny_run("mvae");
    run.train.recon = mmvae_trainer::loss::Recon::Mse;
    let (t, data, _, _) = start(&run, &meta, &samples, &Device::Cpu).unwrap();
    let batch = data.batch(&(0..8).collect::<Vec<_>>()).unwrap();
    let parts = |cross: bool| {
        let mut obj = t.train.objective();
        obj.mvae_cross = cross;
        let e = evaluate(&t.model, &batch, &obj, &mut Noise::new(5, 0)).unwrap();
        e.parts
            .iter()
            .map(|(k, v)| (*k, v.to_scalar::<f32>().unwrap()))
            .collect::<std::collections::HashMap<_, _>>()
    };
    let (own, cross) = (parts(false), parts(true));
    assert_eq!(own["kl"], cross["kl"]);
    for m in ["image", "trajectory", "language"] {
        assert!(cross[m] > own[m], "{m}: {} vs {}", cross[m], own[m]);
    }
}

/// A fresh tiny `mixing` model with the `recon` loss, and the whole batch of its 8 samples.
fn eight_sample_batch(
    mixing: &str,
    recon: mmvae_trainer::loss::Recon,
) -> (mmvae_trainer::train::Trainer, mmvae_trainer::data::Batch) {
    let mut run = common::tiny_run(mixing);
    run.train.recon = recon;
    let meta = common::meta(8, common::SIZE, common::T);
    let (t, data, _, _) = start(&run, &meta, &common::samples(8), &Device::Cpu).unwrap();
    let batch = data.batch(&(0..8).collect::<Vec<_>>()).unwrap();
    (t, batch)
}

#[test]
fn the_test_path_term_is_the_error_of_the_trajectory_that_generation_decodes() {
    // The term, computed here from `encode` (image + instruction, the posterior mean) and the
    // normalised targets, and the loss raised by exactly weight x term, for both PoE mixings.
    for mixing in ["mvae", "mopoe"] {
        let (t, batch) = eight_sample_batch(mixing, mmvae_trainer::loss::Recon::Mse);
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
        let want = generation_error(&t, &batch, &mean);
        common::check_weighted_term(
            &t,
            &batch,
            ("test_path", |o, w| o.test_path_weight = w),
            2.0,
            want,
            mixing,
        );
    }
}

#[test]
fn film_dropout_decides_whether_the_image_expert_reads_the_words() {
    // The test-path term at film_dropout 0 is the error of what generation decodes (the image
    // expert FiLMed by the words); at 1, that of the plain image expert beside the words'.
    let mut run = common::tiny_run("mvae");
    run.train.recon = mmvae_trainer::loss::Recon::Mse;
    run.model.image.as_mut().unwrap().film = true;
    let meta = common::meta(8, common::SIZE, common::T);
    let (t, data, _, _) = start(&run, &meta, &common::samples(8), &Device::Cpu).unwrap();
    let batch = data.batch(&(0..8).collect::<Vec<_>>()).unwrap();
    let tokens = batch
        .tokens
        .as_ref()
        .map(|tk| (tk, batch.tok_len.as_slice()));
    let error = |mean: &candle_core::Tensor| generation_error(&t, &batch, mean);
    let (filmed, _) = t.model.encode(batch.images.as_ref(), None, tokens).unwrap();
    let expert = |inputs: Inputs| t.model.experts(&inputs).unwrap().remove(0).1;
    let image = expert(Inputs {
        images: batch.images.as_ref(),
        ..Inputs::default()
    });
    let words = expert(Inputs {
        tokens,
        ..Inputs::default()
    });
    let (plain, _) = t.model.joint(&[image, words]).unwrap();
    let (filmed, plain) = (error(&filmed), error(&plain));
    // apart by more than twice check_weighted_term's tolerance (1e-4 relative)
    assert!((filmed - plain).abs() > 2e-4 * plain, "{filmed} vs {plain}");
    type Set = fn(&mut mmvae_trainer::objective::ObjectiveConfig, f64);
    let cases: [(Set, f64, &str); 2] = [
        (
            |o, w| {
                o.test_path_weight = w;
                o.film_dropout = 0.0;
            },
            filmed,
            "film_dropout 0",
        ),
        (
            |o, w| {
                o.test_path_weight = w;
                o.film_dropout = 1.0;
            },
            plain,
            "film_dropout 1",
        ),
    ];
    for (set, want, label) in cases {
        common::check_weighted_term(&t, &batch, ("test_path", set), 2.0, want, label);
    }
}

#[test]
fn the_caption_path_term_is_the_cross_entropy_of_the_words_captioning_decodes() {
    // The term, computed here from `encode` (image + trajectory in metres, the posterior mean), a
    // log-softmax by hand and the counted positions (the words and the end token), and the
    // loss raised by exactly weight x term, for both PoE mixings.
    for mixing in ["mvae", "mopoe"] {
        let (t, batch) = eight_sample_batch(mixing, mmvae_trainer::loss::Recon::Sigma);
        let (mean, _) = t
            .model
            .encode(
                batch.images.as_ref(),
                batch
                    .traj_raw
                    .as_ref()
                    .map(|x| (x, batch.traj_len.as_slice())),
                None,
            )
            .unwrap();
        let total: f64 = caption_ce_rows(&t, &batch, &mean).iter().sum();
        common::check_weighted_term(
            &t,
            &batch,
            ("caption_path", |o, w| o.caption_path_weight = w),
            2.0,
            total / 8.0,
            mixing,
        );
    }
}

/// The squared error of the trajectory decoded from `mean` against the batch's normalised
/// targets, summed over steps and coordinates, averaged over the rows.
fn generation_error(t: &Trainer, batch: &mmvae_trainer::data::Batch, mean: &Tensor) -> f64 {
    let pred = t.model.decode_trajectory(mean).unwrap();
    let sq = (pred - batch.traj.as_ref().unwrap())
        .unwrap()
        .sqr()
        .unwrap();
    let rows = sq.dim(0).unwrap() as f64;
    sq.sum_all().unwrap().to_scalar::<f32>().unwrap() as f64 / rows
}

/// Per row, the cross-entropy of the batch's words (and the end token) decoded from `mean`:
/// a log-softmax by hand over the counted positions.
fn caption_ce_rows(t: &Trainer, batch: &mmvae_trainer::data::Batch, mean: &Tensor) -> Vec<f64> {
    let logits: Vec<Vec<Vec<f32>>> = t.model.decode_language(mean).unwrap().to_vec3().unwrap();
    let tokens: Vec<Vec<u32>> = batch.tokens.as_ref().unwrap().to_vec2().unwrap();
    let rows = logits.iter().zip(&tokens).zip(&batch.tok_len);
    rows.map(|((row, words), &n)| {
        let ce = row.iter().enumerate().take(n + 1).map(|(j, scores)| {
            let max = scores.iter().fold(f32::MIN, |m, &v| m.max(v)) as f64;
            let log_z = max
                + scores
                    .iter()
                    .map(|&v| (v as f64 - max).exp())
                    .sum::<f64>()
                    .ln();
            log_z - scores[words[j] as usize] as f64
        });
        ce.sum()
    })
    .collect()
}

#[test]
fn with_film_by_the_trajectory_the_caption_path_decodes_the_captioning_expert() {
    // film_dropout 0: every row's image expert reads the words, so the test path is generation's
    // squared error (`encode` of image + instruction), as without the option; the caption path
    // is the cross-entropy of what captioning decodes on every row (`encode` of image +
    // trajectory: the image FiLMed by the trajectory, alone for the mixtures).
    for mixing in ["mmvae", "mopoe", "mvae"] {
        let mut run = common::tiny_run(mixing);
        run.train.recon = mmvae_trainer::loss::Recon::Mse;
        let image = run.model.image.as_mut().unwrap();
        (image.film, image.film_trajectory) = (true, true);
        let meta = common::meta(8, common::SIZE, common::T);
        let (t, data, _, _) = start(&run, &meta, &common::samples(8), &Device::Cpu).unwrap();
        let batch = data.batch(&(0..8).collect::<Vec<_>>()).unwrap();
        let tokens = batch
            .tokens
            .as_ref()
            .map(|tk| (tk, batch.tok_len.as_slice()));
        let (generated, _) = t.model.encode(batch.images.as_ref(), None, tokens).unwrap();
        let sq = generation_error(&t, &batch, &generated);
        let traj_in = batch
            .traj_raw
            .as_ref()
            .map(|x| (x, batch.traj_len.as_slice()));
        let (captioned, _) = t
            .model
            .encode(batch.images.as_ref(), traj_in, None)
            .unwrap();
        let ce = caption_ce_rows(&t, &batch, &captioned).iter().sum::<f64>() / 8.0;
        type Set = fn(&mut mmvae_trainer::objective::ObjectiveConfig, f64);
        let cases: [(&str, Set, f64); 2] = [
            (
                "test_path",
                |o, w| (o.test_path_weight, o.film_dropout) = (w, 0.0),
                sq,
            ),
            (
                "caption_path",
                |o, w| (o.caption_path_weight, o.film_dropout) = (w, 0.0),
                ce,
            ),
        ];
        for (name, set, want) in cases {
            let label = format!("{mixing} {name}");
            common::check_weighted_term(&t, &batch, (name, set), 2.0, want, &label);
        }
    }
}

#[test]
fn rescale_image_weighs_the_image_term_by_trajectory_over_image_values() {
    use mmvae_runtime::Modality;
    use mmvae_trainer::noise::Noise;
    use mmvae_trainer::objective::{evaluate, recon_weight};
    let samples = common::samples(8);
    let meta = common::meta(8, common::SIZE, common::T);
    for mixing in ["mvae", "mopoe"] {
        let (t, data, _, _) =
            start(&common::tiny_run(mixing), &meta, &samples, &Device::Cpu).unwrap();
        let batch = data.batch(&(0..8).collect::<Vec<_>>()).unwrap();
        let mut obj = t.train.objective();
        let run = |obj: &mmvae_trainer::objective::ObjectiveConfig| {
            let e = evaluate(&t.model, &batch, obj, &mut Noise::new(5, 0)).unwrap();
            let image = e
                .parts
                .iter()
                .find(|(k, _)| *k == "image")
                .unwrap()
                .1
                .clone();
            (
                e.loss.to_scalar::<f32>().unwrap() as f64,
                image.to_scalar::<f32>().unwrap() as f64,
            )
        };
        let (plain, image) = run(&obj);
        obj.rescale_image = true;
        let w = recon_weight(&t.model, Modality::Image, &obj);
        // 8 steps x 4 values over 3 x 16 x 16 pixels.
        assert_eq!(w, 32.0 / 768.0);
        assert_eq!(recon_weight(&t.model, Modality::Trajectory, &obj), 1.0);
        let (scaled, _) = run(&obj);
        let want = plain - (1.0 - w) * image;
        assert!(
            (scaled - want).abs() < 1e-3 * want.abs().max(1.0),
            "{mixing}: {scaled} vs {want}"
        );
    }
}
