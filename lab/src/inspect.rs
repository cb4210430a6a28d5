//! What a dataset holds (statistics and a contact sheet) and what the candle model makes of a
//! dataset's samples: `mmvae data show` and `mmvae infer` print these.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use candle_core::Device;
use mmvae_sim::dataset::Dataset;
use mmvae_sim::language::words;
use mmvae_trainer::data::{trajectory_error, Tensors};
use mmvae_trainer::model::MultimodalVae;

/// Minimum, mean and maximum of some values.
fn spread(v: impl Iterator<Item = f32>) -> (f32, f32, f32) {
    let (mut lo, mut hi, mut sum, mut n) = (f32::INFINITY, f32::NEG_INFINITY, 0.0, 0);
    for x in v {
        (lo, hi, sum, n) = (lo.min(x), hi.max(x), sum + x, n + 1);
    }
    (lo, sum / n.max(1) as f32, hi)
}

/// A dataset described.
pub struct DatasetSummary {
    pub dir: PathBuf,
    pub preset: String,
    pub seed: u64,
    pub count: usize,
    pub discarded: usize,
    pub shards: usize,
    /// Steps per demonstration (min, mean, max) and the storage cap.
    pub steps: (f32, f32, f32),
    pub stored_steps: usize,
    /// The named object's x and y (min, mean, max), metres.
    pub target_xy: [(f32, f32, f32); 2],
    /// Demonstrations per task.
    pub tasks: BTreeMap<String, usize>,
    /// The first instructions.
    pub instructions: Vec<String>,
    /// The contact sheet written.
    pub sheet: PathBuf,
}

/// Describe the dataset in `dir` and draw its first `on_sheet` samples into `sheet` (PNG).
pub fn describe_dataset(
    dir: &Path,
    sheet: &Path,
    on_sheet: usize,
) -> anyhow::Result<DatasetSummary> {
    let ds = Dataset::open(dir)?;
    let m = &ds.meta;
    let samples = ds.load_all()?;
    let target = |k: usize| {
        spread(
            samples
                .iter()
                .map(|s| s.scene.objects[s.scene.target].pose[k]),
        )
    };
    let mut tasks = BTreeMap::new();
    for s in &samples {
        *tasks.entry(format!("{:?}", s.scene.task)).or_insert(0) += 1;
    }
    let instructions = samples
        .iter()
        .take(3)
        .map(|s| Ok(words(&s.tokens).map_err(anyhow::Error::msg)?.join(" ")))
        .collect::<anyhow::Result<_>>()?;
    let n = on_sheet.min(samples.len());
    mmvae_sim::sheet::contact_sheet(&samples[..n], m.image_size, 4, 3)
        .save(sheet)
        .with_context(|| format!("writing {}", sheet.display()))?;
    Ok(DatasetSummary {
        dir: dir.to_path_buf(),
        preset: m.preset.clone(),
        seed: m.seed,
        count: m.count,
        discarded: m.discarded,
        shards: m.shards.len(),
        steps: spread(samples.iter().map(|s| s.trajectory.len() as f32)),
        stored_steps: m.max_traj_len,
        target_xy: [target(0), target(1)],
        tasks,
        instructions,
        sheet: sheet.to_path_buf(),
    })
}

impl fmt::Display for DatasetSummary {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        writeln!(
            f,
            "{}: preset {}, seed {}, {} demonstrations ({} discarded), {} shards",
            self.dir.display(),
            self.preset,
            self.seed,
            self.count,
            self.discarded,
            self.shards
        )?;
        let (lo, mean, hi) = self.steps;
        writeln!(
            f,
            "trajectory steps: min {lo}, mean {mean:.1}, max {hi} (stored as {})",
            self.stored_steps
        )?;
        for (axis, (lo, mean, hi)) in ["x", "y"].iter().zip(self.target_xy) {
            writeln!(
                f,
                "target object {axis}: min {lo:.3}, mean {mean:.3}, max {hi:.3} m"
            )?;
        }
        writeln!(f, "tasks: {:?}", self.tasks)?;
        for i in &self.instructions {
            writeln!(f, "instruction: {i:?}")?;
        }
        write!(f, "contact sheet: {}", self.sheet.display())
    }
}

/// The candle model on some dataset samples.
pub struct Inference {
    pub samples: usize,
    /// Image + instruction -> trajectory: mean x, y, z error against the demonstrations, metres.
    pub trajectory_error_m: f64,
    /// Trajectory + image -> instruction: exact captions, and (wanted, generated) of the first.
    pub captions: Option<(usize, Vec<(String, String)>)>,
}

/// Run the model file `model` on samples `from..from + count` of the dataset in `data`; None
/// when the model lacks the image or the trajectory.
pub fn infer(
    model: &Path,
    data: &Path,
    from: usize,
    count: usize,
) -> anyhow::Result<Option<Inference>> {
    let model = MultimodalVae::load(model)?;
    let all = Dataset::open(data)?.load_all()?;
    let end = (from + count).min(all.len());
    if from >= end {
        bail!(
            "samples {from}..{end} are outside the dataset's {}",
            all.len()
        );
    }
    let data = Tensors::new(&all[from..end], &model, &Device::Cpu)?;
    let b = data.batch(&(0..end - from).collect::<Vec<_>>())?;
    let (Some(images), Some(truth)) = (&b.images, &b.traj_raw) else {
        return Ok(None);
    };
    let pred = model.generate(images, b.tokens.as_ref(), &b.tok_len)?;
    let trajectory_error_m = trajectory_error(&pred, truth, &b.traj_len)?;
    let captions = match (&b.tokens, &model.cfg.language) {
        (Some(tokens), Some(lang)) => {
            let text = |row: &[u32]| {
                row.iter()
                    .take_while(|&&t| t != 0)
                    .map(|&t| lang.vocab[t as usize].as_str())
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            let got = model
                .caption(truth, &b.traj_len, images)?
                .to_vec2::<u32>()?;
            let want = tokens.to_vec2::<u32>()?;
            let pairs: Vec<(String, String)> = want
                .iter()
                .zip(&got)
                .map(|(w, g)| (text(w), text(g)))
                .collect();
            let right = pairs.iter().filter(|(w, g)| w == g).count();
            Some((right, pairs.into_iter().take(8).collect()))
        }
        _ => None,
    };
    Ok(Some(Inference {
        samples: b.len(),
        trajectory_error_m,
        captions,
    }))
}

impl fmt::Display for Inference {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(
            f,
            "image+instruction -> trajectory: mean x,y,z error {:.2} cm over {} samples",
            self.trajectory_error_m * 100.0,
            self.samples
        )?;
        if let Some((right, pairs)) = &self.captions {
            write!(
                f,
                "\ntrajectory+image -> instruction: {right}/{} exact",
                self.samples
            )?;
            for (want, got) in pairs {
                write!(f, "\n  want `{want}` got `{got}`")?;
            }
        }
        Ok(())
    }
}
