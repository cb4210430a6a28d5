//! What the probes share: `CONFIG DATA_DIR STEPS [LR] [..]` from the command line, the run
//! config's trainer on the dataset, and a supervised loop over random batches that prints a
//! validation figure (cm) every 100 steps.

use anyhow::Context;
use candle_core::{Device, Tensor};
use mmvae_sim::dataset::{Dataset, Sample};
use mmvae_trainer::config::RunConfig;
use mmvae_trainer::data::Tensors;
use mmvae_trainer::noise::Noise;
use mmvae_trainer::train::{start, Trainer};

const BATCH: usize = 16;
const VAL_ROWS: usize = 100;

pub struct Probe {
    pub run: RunConfig,
    trainer: Trainer,
    data: Tensors,
    train_idx: Vec<usize>,
    /// The first `VAL_ROWS` validation rows.
    val: Vec<usize>,
    steps: usize,
    /// The arguments after `LR`.
    pub extra: Vec<String>,
}

impl Probe {
    /// Parse `CONFIG DATA_DIR STEPS [LR] [extra..]` (`usage` is printed when they are
    /// missing); the probe and the dataset's samples.
    pub fn from_args(usage: &str) -> anyhow::Result<(Self, Vec<Sample>)> {
        let args: Vec<String> = std::env::args().skip(1).collect();
        let [config, data_dir, steps, rest @ ..] = args.as_slice() else {
            anyhow::bail!("usage: {usage}");
        };
        let mut run = RunConfig::from_file(config.as_ref())?;
        if let Some(lr) = rest.first() {
            run.train.lr = lr.parse().context("LR")?;
        }
        let ds = Dataset::open(data_dir.as_ref())?;
        let samples = ds.load_all()?;
        let (trainer, data, train_idx, val_idx) = start(&run, &ds.meta, &samples, &Device::Cpu)?;
        let probe = Self {
            run,
            trainer,
            data,
            train_idx,
            val: val_idx.into_iter().take(VAL_ROWS).collect(),
            steps: steps.parse().context("STEPS")?,
            extra: rest.iter().skip(1).cloned().collect(),
        };
        Ok((probe, samples))
    }

    /// `STEPS` Adam steps on `loss` of random training batches (their rows), printing
    /// `validation_cm` of the validation rows every 100 steps.
    pub fn fit(
        &mut self,
        loss: impl Fn(&Trainer, &Tensors, &[usize]) -> anyhow::Result<Tensor>,
        validation_cm: impl Fn(&Trainer, &Tensors, &[usize]) -> anyhow::Result<f64>,
    ) -> anyhow::Result<()> {
        let report = |step: usize, t: &Trainer| -> anyhow::Result<()> {
            let cm = validation_cm(t, &self.data, &self.val)?;
            println!("step {step}: validation error {cm:.2} cm");
            Ok(())
        };
        report(0, &self.trainer)?;
        let mut noise = Noise::new(self.run.train.seed, 7);
        for step in 1..=self.steps {
            let idx: Vec<usize> = (0..BATCH)
                .map(|_| self.train_idx[noise.below(self.train_idx.len())])
                .collect();
            let l = loss(&self.trainer, &self.data, &idx)?;
            self.trainer
                .opt
                .step(&[l.backward()?], &self.trainer.pool)?;
            if step % 100 == 0 {
                report(step, &self.trainer)?;
            }
        }
        Ok(())
    }
}
