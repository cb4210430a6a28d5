//! What third_party/candle-core.patch changes in candle's backward pass, asserted so that these
//! tests fail if the build falls back to the published candle-core 0.11.1, which starts each
//! node's gradient as `zeros_like` and adds every incoming gradient into it.

use candle_core::{Device, Tensor, Var};

#[global_allocator]
static ALLOC: mmvae_testkit::Counting<std::alloc::System> =
    mmvae_testkit::Counting(std::alloc::System);

#[test]
fn a_first_gradient_of_minus_zero_is_stored_with_its_sign() {
    let x = Var::new(&[1.0f32, 2.0], &Device::Cpu).unwrap();
    let c = Tensor::new(&[-0.0f32, 0.0], &Device::Cpu).unwrap();
    // d/dx sum(x * c) = c, x's only gradient: stored as it came it is [-0.0, +0.0]; added to
    // zeros it would be [+0.0, +0.0] (0.0 + -0.0 is +0.0).
    let grads = (x.as_tensor() * &c)
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    let g: Vec<f32> = grads.get(x.as_tensor()).unwrap().to_vec1().unwrap();
    let bits: Vec<u32> = g.iter().map(|v| v.to_bits()).collect();
    assert_eq!(
        bits,
        [(-0.0f32).to_bits(), 0.0f32.to_bits()],
        "x's gradient {g:?}"
    );
}

/// The allocations this thread makes building a chain of `n` affine ops on a small tensor, and
/// then its backward pass.
fn chain_allocations(n: usize) -> (u64, u64) {
    let x = Var::new(&[1.0f32, -2.0, 3.0, 0.5], &Device::Cpu).unwrap();
    let (y, forward) = mmvae_testkit::allocations_in(|| {
        let mut y = x.as_tensor().clone();
        for _ in 0..n {
            y = y.affine(0.5, 1.0).unwrap();
        }
        y.sum_all().unwrap()
    });
    let (grads, backward) = mmvae_testkit::allocations_in(|| y.backward().unwrap());
    // x's gradient is 0.5^n for each element: the chain really ran backward.
    let g: Vec<f32> = grads.get(x.as_tensor()).unwrap().to_vec1().unwrap();
    assert_eq!(g, [0.5f32.powi(n as i32); 4]);
    (forward, backward)
}

#[test]
fn a_node_with_one_consumer_costs_its_backward_no_zero_fill_and_no_add() {
    // Per node, from the difference between two chain lengths (the fixed costs cancel): the
    // backward of an affine op computes one tensor, as its forward does; starting from
    // zeros_like would compute three (the zeros, the gradient and their sum).
    let (forward_short, backward_short) = chain_allocations(32);
    let (forward_long, backward_long) = chain_allocations(64);
    let forward = (forward_long - forward_short) as f64 / 32.0;
    let backward = (backward_long - backward_short) as f64 / 32.0;
    assert!(
        backward < 1.5 * forward,
        "{backward} allocations per node in backward, {forward} in forward"
    );
}
