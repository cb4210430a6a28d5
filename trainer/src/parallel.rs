//! Data-parallel training steps: the batch is split over `workers` threads, each builds its own
//! graph on its rows and runs its own backward pass, and the optimiser sums the gradients in
//! worker order inside its pass (`optim::Adam::step`), so a given worker count gives the same
//! bits on every run.
//!
//! The objective is the single batch's: every term is a mean over rows (each worker's loss is
//! scaled by its share of the rows), and the one term that couples rows, the sigma-VAE's shared
//! sigma, reduces its sums over all workers through [`Shard::all_reduce`] (`fused::gaussian_nll`).

use std::sync::{Arc, Condvar, Mutex};

use candle_core::backprop::GradStore;

use crate::data::Tensors;
use crate::model::MultimodalVae;
use crate::noise::Noise;
use crate::objective::{evaluate, part_values, ObjectiveConfig};

/// The workers of one step, meeting at each all-reduce.
struct Group {
    state: Mutex<Exchange>,
    turn: Condvar,
}

#[derive(Default)]
struct Exchange {
    /// Completed reductions; a waiter leaves when this moves past the one it joined.
    round: u64,
    slots: Vec<Option<Vec<f64>>>,
    result: Vec<f64>,
    /// A worker failed: every reduction now fails instead of waiting for it.
    failed: bool,
}

/// One worker's handle on its group.
#[derive(Clone)]
pub struct Shard {
    group: Arc<Group>,
    index: usize,
}

impl Shard {
    /// Handles for `workers` workers of one step.
    pub(crate) fn group(workers: usize) -> Vec<Shard> {
        let group = Arc::new(Group {
            state: Mutex::new(Exchange {
                slots: vec![None; workers],
                ..Exchange::default()
            }),
            turn: Condvar::new(),
        });
        (0..workers)
            .map(|index| Shard {
                group: group.clone(),
                index,
            })
            .collect()
    }

    /// The element-wise sum of every worker's `local` (summed in worker order). Every worker
    /// must call it the same number of times with vectors of one length.
    pub fn all_reduce(&self, local: &[f64]) -> candle_core::Result<Vec<f64>> {
        let g = &self.group;
        let mut st = g.state.lock().map_err(|_| fail("a worker panicked"))?;
        if st.failed {
            return Err(fail("another worker failed"));
        }
        let round = st.round;
        st.slots[self.index] = Some(local.to_vec());
        if st.slots.iter().all(Option::is_some) {
            let mut sum = vec![0f64; local.len()];
            for slot in st.slots.iter_mut() {
                let v = slot.take().unwrap_or_default();
                if v.len() != sum.len() {
                    st.failed = true;
                    g.turn.notify_all();
                    return Err(fail("workers reduced vectors of different lengths"));
                }
                sum.iter_mut().zip(&v).for_each(|(s, x)| *s += x);
            }
            st.result = sum;
            st.round += 1;
            g.turn.notify_all();
            return Ok(st.result.clone());
        }
        while st.round == round && !st.failed {
            st = g.turn.wait(st).map_err(|_| fail("a worker panicked"))?;
        }
        if st.round == round {
            return Err(fail("another worker failed"));
        }
        Ok(st.result.clone())
    }

    /// Releases the other workers from any reduction they wait in (this one has failed).
    fn fail(&self) {
        if let Ok(mut st) = self.group.state.lock() {
            st.failed = true;
        }
        self.group.turn.notify_all();
    }
}

fn fail(why: &str) -> candle_core::Error {
    candle_core::Error::Msg(format!("data-parallel step: {why}"))
}

/// The noise stream of worker `w` > 0 in an epoch whose worker 0 draws from stream `stream`.
pub fn worker_stream(stream: u64, w: usize) -> u64 {
    stream | (w as u64) << 48
}

/// What one step computed: each worker's gradients (in worker order), the loss and its named
/// parts.
pub struct Step {
    pub grads: Vec<GradStore>,
    pub loss: f64,
    pub parts: Vec<(&'static str, f32)>,
}

/// One worker's share of a step.
struct Share {
    grads: GradStore,
    loss: f64,
    parts: Vec<(&'static str, f32)>,
}

/// The objective's gradients on `rows` of `data`, split into `noises.len()` consecutive shards
/// (at most one per row); worker `w` draws its latent noise from `noises[w]`. One worker is the
/// plain single-batch step.
pub fn step(
    model: &MultimodalVae,
    data: &Tensors,
    rows: &[usize],
    obj: &ObjectiveConfig,
    noises: &mut [Noise],
) -> anyhow::Result<Step> {
    let workers = noises.len().clamp(1, rows.len().max(1));
    let per = rows.len().div_ceil(workers);
    let chunks: Vec<&[usize]> = rows.chunks(per).collect();
    let shards = Shard::group(chunks.len());
    let total = rows.len() as f64;
    let run = |shard: &Shard, chunk: &[usize], noise: &mut Noise| -> anyhow::Result<Share> {
        let result = (|| {
            let mut batch = data.batch(chunk)?;
            if chunks.len() > 1 {
                batch.shard = Some(shard.clone());
            }
            let share = chunk.len() as f64 / total;
            let mut e = evaluate(model, &batch, obj, noise)?;
            e.loss = (&e.loss * share)?;
            let grads = e.gradients()?;
            let loss = e.loss.to_scalar::<f32>()? as f64;
            let parts = part_values(&e)?
                .into_iter()
                .map(|(n, v)| (n, v * share as f32))
                .collect();
            Ok(Share { grads, loss, parts })
        })();
        if result.is_err() {
            shard.fail();
        }
        result
    };
    let (first, rest) = noises.split_at_mut(1);
    let shares = std::thread::scope(|s| {
        let handles: Vec<_> = (1..chunks.len())
            .zip(rest.iter_mut())
            .map(|(w, noise)| {
                let (shard, chunk) = (&shards[w], chunks[w]);
                s.spawn(move || run(shard, chunk, noise))
            })
            .collect();
        let mut out = vec![run(&shards[0], chunks[0], &mut first[0])];
        for h in handles {
            out.push(
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a worker panicked"))),
            );
        }
        out.into_iter().collect::<anyhow::Result<Vec<_>>>()
    })?;
    let mut sum = Step {
        grads: Vec::with_capacity(shares.len()),
        loss: 0.0,
        parts: shares[0].parts.iter().map(|&(n, _)| (n, 0.0)).collect(),
    };
    for share in shares {
        sum.grads.push(share.grads);
        sum.loss += share.loss;
        for ((_, a), (_, b)) in sum.parts.iter_mut().zip(&share.parts) {
            *a += b;
        }
    }
    Ok(sum)
}
