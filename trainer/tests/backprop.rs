//! candle's backward pass as the trainer relies on it, with the vendored candle-core's gradient
//! accumulation (third_party/README.md): a node's first gradient is stored as it came, made
//! contiguous, and later ones are added to it.

use candle_core::{Device, Tensor, Var};

fn var(v: &[f32], shape: (usize, usize)) -> Var {
    Var::from_tensor(&Tensor::from_slice(v, shape, &Device::Cpu).unwrap()).unwrap()
}

fn values(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}

#[test]
fn a_node_read_by_several_ops_gets_the_sum_of_their_gradients() {
    let x = var(&[1.0, -2.0, 3.0, 0.5], (2, 2));
    let (a, b) = (
        Tensor::new(&[[2.0f32, 3.0], [4.0, 5.0]], &Device::Cpu).unwrap(),
        Tensor::new(&[[-1.0f32, 0.25], [7.0, -3.0]], &Device::Cpu).unwrap(),
    );
    // loss = sum(x * a) + sum(x * b) + sum(x): d/dx = a + b + 1, three gradients into x.
    let loss = ((x.as_tensor() * &a).unwrap().sum_all().unwrap()
        + (x.as_tensor() * &b).unwrap().sum_all().unwrap())
    .unwrap()
    .add(&x.as_tensor().sum_all().unwrap())
    .unwrap();
    let grads = loss.backward().unwrap();
    let g = grads.get(x.as_tensor()).unwrap();
    assert_eq!(values(g), vec![2.0, 4.25, 12.0, 3.0]);
}

#[test]
fn a_gradient_that_arrives_as_a_view_is_stored_contiguous() {
    // The transpose's backward hands x a transposed view of z's gradient; Adam's in-place
    // pass reads gradients as contiguous slices.
    let x = var(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], (2, 3));
    let c = Tensor::new(&[[1.0f32, 2.0], [3.0, 4.0], [5.0, 6.0]], &Device::Cpu).unwrap();
    let z = x.as_tensor().t().unwrap();
    let grads = (z * &c).unwrap().sum_all().unwrap().backward().unwrap();
    let g = grads.get(x.as_tensor()).unwrap();
    assert!(g.is_contiguous());
    assert_eq!(g.dims(), &[2, 3]);
    assert_eq!(values(g), vec![1.0, 3.0, 5.0, 2.0, 4.0, 6.0]);
}
