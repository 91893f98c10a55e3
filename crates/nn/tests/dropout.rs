//! Dropout: p = 0 is the deterministic pass, the same seed gives the same mask, the empirical drop rate
//! matches p, and the surviving units are scaled by 1/(1-p).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_nn::*;

#[test]
fn p_zero_equals_the_deterministic_pass() {
    let mut store = ParamStore::new();
    let mut r = ChaCha8Rng::seed_from_u64(0);
    let mlp = Mlp::new(
        &mut store,
        "m",
        &[4, 16, 2],
        Activation::Relu,
        Init::TorchDefault,
        Init::TorchDefault,
        &mut r,
    );
    let x = Tensor::uniform([8, 4], -1.0, 1.0, &mut r);
    let mut tape = Tape::new();
    let det = {
        let mut g = tape.no_grad(&store);
        let xv = g.input(&x);
        let y = mlp.forward(&mut g, xv);
        g.tensor(y)
    };
    let d = Dropout::new(0.0);
    let mut g = tape.no_grad(&store);
    let xv = g.input(&x);
    let y = mlp.forward_with(&mut g, xv, |g, _, h| {
        d.forward(g, h, DropoutMode::Sample, &mut r)
    });
    assert_eq!(g.tensor(y), det);
    let d = Dropout::new(0.5);
    let mut g = tape.no_grad(&store);
    let xv = g.input(&x);
    let y = mlp.forward_with(&mut g, xv, |g, _, h| {
        d.forward(g, h, DropoutMode::Off, &mut r)
    });
    assert_eq!(g.tensor(y), det);
}

#[test]
fn same_seed_same_mask_and_rate_matches_p() {
    let d = Dropout::new(0.3);
    let a = d.sample_mask([100, 100], &mut ChaCha8Rng::seed_from_u64(5));
    let b = d.sample_mask([100, 100], &mut ChaCha8Rng::seed_from_u64(5));
    let c = d.sample_mask([100, 100], &mut ChaCha8Rng::seed_from_u64(6));
    assert_eq!(a, b);
    assert_ne!(a, c);
    let dropped = a.data().iter().filter(|&&m| m == 0.0).count() as f64 / 1e4;
    // binomial std of the rate: sqrt(0.3·0.7/1e4) ≈ 0.0046
    assert!((dropped - 0.3).abs() < 0.02, "drop rate {dropped}");
    assert!(
        a.data()
            .iter()
            .all(|&m| m == 0.0 || (m - 1.0 / 0.7).abs() < 1e-4)
    );
}

#[test]
fn masks_keep_the_mean_at_one_for_any_length() {
    // 16-bit lanes, four per draw: lengths that are not a multiple of 4 use part of a last draw.
    let d = Dropout::new(0.1);
    let mut r = ChaCha8Rng::seed_from_u64(9);
    for len in [1usize, 3, 5, 4099] {
        let m = d.sample_mask([len], &mut r);
        assert!(
            m.data()
                .iter()
                .all(|&v| v == 0.0 || (v - 1.0 / 0.9).abs() < 1e-4)
        );
    }
    let m = d.sample_mask([200_000], &mut r);
    let mean = m.data().iter().map(|&v| v as f64).sum::<f64>() / 2e5;
    // std of the mean: sqrt(p/(1-p)/n) ≈ 7.5e-4
    assert!((mean - 1.0).abs() < 4e-3, "mask mean {mean}");
    let dropped = m.data().iter().filter(|&&v| v == 0.0).count() as f64 / 2e5;
    assert!((dropped - 0.1).abs() < 3e-3, "drop rate {dropped}");
    assert!(
        Dropout::new(0.0)
            .sample_mask([7], &mut r)
            .data()
            .iter()
            .all(|&v| v == 1.0)
    );
}

#[test]
fn value_stability_of_seeded_masks() {
    // Freezes the mask stream: a change of RNG or of the sampling code must show up here.
    let d = Dropout::new(0.5);
    let m = d.sample_mask([16], &mut ChaCha8Rng::seed_from_u64(42));
    let bits: String = m
        .data()
        .iter()
        .map(|&v| if v == 0.0 { '0' } else { '1' })
        .collect();
    assert_eq!(bits, "0011100101100011");
}
