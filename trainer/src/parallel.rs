//! Data-parallel training steps: the batch is split over `workers` threads, each builds its own
//! graph on its rows and runs its own backward pass, and the optimiser sums the gradients in
//! worker order inside its pass (`optim::Adam::step`), so a given worker count gives the same
//! bits on every run. The threads are a [`Pool`], started once per training run.
//!
//! The objective is the single batch's: every term is a mean over rows (each worker's loss is
//! scaled by its share of the rows), and the one term that couples rows, the sigma-VAE's shared
//! sigma, reduces its sums over all workers through [`Shard::all_reduce`] (`fused::gaussian_nll`).

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use candle_core::backprop::GradStore;

use crate::data::Tensors;
use crate::model::MultimodalVae;
use crate::noise::Noise;
use crate::objective::{evaluate, part_values, ObjectiveConfig};

/// The threads of the data-parallel workers, one a worker, started once and kept for every
/// step: threads spawned for each step started with empty allocator heaps and faulted fresh
/// (huge) pages in every step, about a tenth of a two-worker step. One worker runs on the
/// caller's thread.
pub struct Pool {
    threads: Option<rayon::ThreadPool>,
}

impl Pool {
    /// A pool of `workers` threads (none for one worker).
    pub fn new(workers: usize) -> anyhow::Result<Pool> {
        if workers <= 1 {
            return Ok(Pool::single());
        }
        let threads = rayon::ThreadPoolBuilder::new()
            .num_threads(workers)
            .thread_name(|i| format!("mmvae-worker-{i}"))
            .build()?;
        Ok(Pool {
            threads: Some(threads),
        })
    }

    /// The one-worker pool: everything on the caller's thread.
    pub fn single() -> Pool {
        Pool { threads: None }
    }

    pub fn workers(&self) -> usize {
        self.threads
            .as_ref()
            .map_or(1, rayon::ThreadPool::current_num_threads)
    }

    /// `f(w)` for every worker w, each on its own thread (rayon's broadcast: no thread runs
    /// another's call, so workers that wait for each other cannot deadlock), in worker order.
    pub fn broadcast<R: Send>(&self, f: impl Fn(usize) -> R + Sync) -> Vec<R> {
        match &self.threads {
            None => vec![f(0)],
            Some(pool) => pool.broadcast(|ctx| f(ctx.index())),
        }
    }
}

/// The workers of one step, meeting at each all-reduce.
struct Group {
    state: Mutex<Exchange>,
    turn: Condvar,
    /// `Exchange::round`, readable without the lock, for the waiters' spin.
    done: AtomicU64,
}

/// How long a worker spins for the others before it sleeps in an all-reduce: they are usually
/// microseconds behind, and waking a sleeping thread on a VM costs about as much.
const SPIN: Duration = Duration::from_micros(50);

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
            done: AtomicU64::new(0),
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
            g.done.store(st.round, Ordering::Release);
            g.turn.notify_all();
            return Ok(st.result.clone());
        }
        drop(st);
        let until = Instant::now() + SPIN;
        while g.done.load(Ordering::Acquire) == round && Instant::now() < until {
            std::hint::spin_loop();
        }
        let mut st = g.state.lock().map_err(|_| fail("a worker panicked"))?;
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
/// (at most one per row), one per worker of `pool` (which has `noises.len()` workers); worker
/// `w` draws its latent noise from `noises[w]`. One worker is the plain single-batch step.
pub fn step(
    pool: &Pool,
    model: &MultimodalVae,
    data: &Tensors,
    rows: &[usize],
    obj: &ObjectiveConfig,
    noises: &mut [Noise],
) -> anyhow::Result<Step> {
    if pool.workers() != noises.len().max(1) {
        anyhow::bail!(
            "data-parallel step: {} noise streams for a pool of {} workers",
            noises.len(),
            pool.workers()
        );
    }
    let workers = noises.len().clamp(1, rows.len().max(1));
    let per = rows.len().div_ceil(workers);
    let chunks: Vec<&[usize]> = rows.chunks(per).collect();
    let shards = Shard::group(chunks.len());
    let total = rows.len() as f64;
    let run = |shard: &Shard, chunk: &[usize], noise: &mut Noise| -> anyhow::Result<Share> {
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
    };
    let noises: Vec<Mutex<&mut Noise>> = noises.iter_mut().map(Mutex::new).collect();
    let shares = pool.broadcast(|w| {
        let (shard, chunk) = (shards.get(w)?, chunks[w]);
        let mut noise = noises[w].lock().unwrap_or_else(|e| e.into_inner());
        let result = catch_unwind(AssertUnwindSafe(|| run(shard, chunk, &mut noise)))
            .unwrap_or_else(|_| Err(anyhow::anyhow!("worker {w} panicked")));
        if result.is_err() {
            // Release the others from any all-reduce they wait in for this worker.
            shard.fail();
        }
        Some(result)
    });
    let shares = shares
        .into_iter()
        .flatten()
        .collect::<anyhow::Result<Vec<_>>>()?;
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
