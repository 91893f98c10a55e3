//! Gradient clipping and finiteness checks; SGD with momentum against a hand computation.

use wary_nn::*;

#[test]
fn clip_global_norm_matches_pytorch_semantics() {
    let mut store = ParamStore::new();
    let a = store.add("a", Tensor::zeros([2]));
    let b = store.add("b", Tensor::zeros([1]));
    let mut g = Grads::zeros_like(&store);
    g.get_mut(a).data_mut().copy_from_slice(&[3.0, 0.0]);
    g.get_mut(b).data_mut().copy_from_slice(&[4.0]);
    let norm = g.clip_global_norm(1.0);
    assert!((norm - 5.0).abs() < 1e-6);
    let c = 1.0 / (5.0 + 1e-6);
    assert!((g.get(a).data()[0] - 3.0 * c).abs() < 1e-6);
    assert!((g.get(b).data()[0] - 4.0 * c).abs() < 1e-6);
    // below the threshold nothing changes
    let before = g.clone();
    g.clip_global_norm(10.0);
    assert_eq!(g.get(a), before.get(a));
}

#[test]
fn finiteness_check_names_the_first_offending_parameter() {
    let mut store = ParamStore::new();
    store.add("encoder.0.weight", Tensor::zeros([3]));
    let bad = store.add("encoder.0.bias", Tensor::zeros([3]));
    let mut g = Grads::zeros_like(&store);
    assert!(g.check_finite(&store).is_ok());
    g.get_mut(bad).data_mut()[2] = f32::NAN;
    let err = g.check_finite(&store).unwrap_err();
    assert!(
        matches!(&err, Error::NonFinite { name, index: 2, .. } if name.contains("encoder.0.bias")),
        "{err}"
    );
}

#[test]
fn sgd_with_momentum() {
    let mut store = ParamStore::new();
    let p = store.add("p", Tensor::from_vec(vec![1.0], [1]));
    let mut g = Grads::zeros_like(&store);
    g.get_mut(p).data_mut()[0] = 0.5;
    let mut sgd = Sgd::new(0.1, 0.9, 0.0, &store);
    sgd.step(&mut store, &g); // buf = 0.5, p = 1 - 0.05
    sgd.step(&mut store, &g); // buf = 0.9·0.5 + 0.5 = 0.95, p = 0.95 - 0.095
    assert!((store.get(p).data()[0] - 0.855).abs() < 1e-6);
}
