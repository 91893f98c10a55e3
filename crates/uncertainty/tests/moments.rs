//! The eq. 2–3 combination: property checks with seeded inputs (total ≥ each part, the variance of a
//! constant is zero, permuting the passes changes nothing, the streaming Welford update agrees with the
//! two-pass reduction) and the failure of the naive `E[y²] − E[y]²` on a large mean with a small spread.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wary_uncertainty::{LogVarRange, PassLayout, Welford, combine};

fn layout(passes: usize, batch: usize, outputs: usize, het: bool) -> PassLayout {
    PassLayout {
        passes,
        batch,
        outputs,
        log_var: het.then(LogVarRange::default),
    }
}

fn random_passes(rng: &mut ChaCha8Rng, l: PassLayout) -> Vec<f32> {
    (0..l.len())
        .map(|_| rng.random_range(-3.0f32..3.0))
        .collect()
}

/// The naive one-pass formula of eq. 3 as written, in f32.
fn naive_variance(values: &[f32], passes: usize) -> Vec<f32> {
    let n = values.len() / passes;
    let mut s = vec![0.0f32; n];
    let mut s2 = vec![0.0f32; n];
    for p in values.chunks_exact(n) {
        for ((a, b), &v) in s.iter_mut().zip(&mut s2).zip(p) {
            *a += v;
            *b += v * v;
        }
    }
    let m = passes as f32;
    s.iter()
        .zip(&s2)
        .map(|(&a, &b)| b / m - (a / m) * (a / m))
        .collect()
}

#[test]
fn total_is_at_least_each_part_and_their_sum() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for case in 0..20 {
        let l = layout(1 + case % 7, 1 + case % 5, 1 + case % 3, true);
        let v = random_passes(&mut rng, l);
        let p = combine(&v, l);
        for i in 0..p.total.numel() {
            let (t, e, a) = (
                p.total.data()[i],
                p.epistemic.data()[i],
                p.aleatoric.data()[i],
            );
            assert!(
                e >= 0.0 && a > 0.0,
                "case {case}: negative part e={e} a={a}"
            );
            assert!(
                t >= e && t >= a,
                "case {case}: total {t} < part (e={e}, a={a})"
            );
            assert_eq!(t, e + a);
        }
    }
}

#[test]
fn matches_an_f64_reference() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let l = layout(13, 4, 3, true);
    let v = random_passes(&mut rng, l);
    let p = combine(&v, l);
    let w = l.width();
    for b in 0..4 {
        for o in 0..3 {
            let ys: Vec<f64> = (0..13).map(|m| v[(m * 4 + b) * w + o] as f64).collect();
            let ss: Vec<f64> = (0..13)
                .map(|m| (v[(m * 4 + b) * w + 3 + o] as f64).exp())
                .collect();
            let mu = ys.iter().sum::<f64>() / 13.0;
            let var = ys.iter().map(|y| (y - mu).powi(2)).sum::<f64>() / 13.0;
            let ale = ss.iter().sum::<f64>() / 13.0;
            let i = b * 3 + o;
            assert!((p.mean.data()[i] as f64 - mu).abs() < 1e-5);
            assert!((p.epistemic.data()[i] as f64 - var).abs() < 1e-5 * (1.0 + var));
            assert!((p.aleatoric.data()[i] as f64 - ale).abs() < 1e-5 * (1.0 + ale));
        }
    }
}

#[test]
fn variance_of_a_constant_is_zero() {
    let l = layout(40, 3, 2, false);
    // every pass predicts the same values (large ones, where cancellation would show)
    let one: Vec<f32> = (0..6).map(|i| 1234.567 + 1000.0 * i as f32).collect();
    let v: Vec<f32> = (0..40).flat_map(|_| one.iter().copied()).collect();
    let p = combine(&v, l);
    assert!(
        p.epistemic.data().iter().all(|&e| e == 0.0),
        "{:?}",
        p.epistemic.data()
    );
    assert!(p.aleatoric.data().iter().all(|&a| a == 0.0));
    assert_eq!(p.mean.data(), &one[..]);
}

#[test]
fn permuting_the_passes_changes_nothing() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let l = layout(16, 5, 4, true);
    let v = random_passes(&mut rng, l);
    let p = combine(&v, l);
    let chunk = l.batch * l.width();
    for _ in 0..5 {
        let mut order: Vec<usize> = (0..16).collect();
        for i in (1..16).rev() {
            order.swap(i, rng.random_range(0..=i));
        }
        let permuted: Vec<f32> = order
            .iter()
            .flat_map(|&m| v[m * chunk..(m + 1) * chunk].iter().copied())
            .collect();
        let q = combine(&permuted, l);
        // the same numbers, up to f32 summation order
        for (a, b) in [
            (&p.mean, &q.mean),
            (&p.epistemic, &q.epistemic),
            (&p.aleatoric, &q.aleatoric),
        ] {
            assert!(
                a.max_abs_diff(b) <= 1e-5,
                "permutation changed {a:?} -> {b:?}"
            );
        }
    }
}

#[test]
fn welford_agrees_with_the_two_pass_reduction() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let l = layout(40, 8, 26, false);
    let v: Vec<f32> = (0..l.len())
        .map(|_| 500.0 + rng.random_range(-1.0f32..1.0))
        .collect();
    let p = combine(&v, l);
    let mut w = Welford::new(8 * 26);
    for pass in v.chunks_exact(8 * 26) {
        w.push(pass);
    }
    assert_eq!(w.count(), 40);
    let wv = w.variance();
    for (i, (&a, &b)) in wv.iter().zip(p.epistemic.data()).enumerate() {
        assert!(
            (a - b).abs() <= 1e-3 * b,
            "[{i}] Welford {a} vs two-pass {b}"
        );
    }
    for (&a, &b) in w.mean().iter().zip(p.mean.data()) {
        assert!((a - b).abs() <= 1e-3);
    }
}

#[test]
fn naive_formula_fails_on_a_large_mean_with_a_small_spread_where_ours_does_not() {
    // A terrain height of 1000 m predicted by 40 passes with a spread of 1 cm: true variance 1e-4.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (m, n) = (40, 208);
    let l = layout(m, 1, n, false);
    let v: Vec<f32> = (0..m * n)
        .map(|_| 1000.0 + 0.01 * if rng.random::<bool>() { 1.0 } else { -1.0 })
        .collect();
    let reference: Vec<f64> = (0..n)
        .map(|j| {
            let ys: Vec<f64> = (0..m).map(|p| v[p * n + j] as f64).collect();
            let mu = ys.iter().sum::<f64>() / m as f64;
            ys.iter().map(|y| (y - mu).powi(2)).sum::<f64>() / m as f64
        })
        .collect();
    let ours = combine(&v, l);
    let naive = naive_variance(&v, m);
    let rel = |x: &[f32]| {
        x.iter()
            .zip(&reference)
            .map(|(&a, &r)| (a as f64 - r).abs() / r)
            .fold(0.0f64, f64::max)
    };
    let (ours_err, naive_err) = (rel(ours.epistemic.data()), rel(&naive));
    assert!(ours_err < 1e-3, "two-pass relative error {ours_err}");
    // y² ≈ 1e6 has an f32 spacing of 0.06, far above the variance 1e-4: the naive formula is garbage
    assert!(naive_err > 10.0, "naive relative error only {naive_err}");
    assert!(
        naive.iter().any(|&x| x <= 0.0),
        "expected some negative or zero naive variances"
    );
}

#[test]
#[should_panic(expected = "values for M=4 passes")]
fn wrong_length_panics_naming_the_layout() {
    combine(&[0.0; 10], layout(4, 1, 2, false));
}
