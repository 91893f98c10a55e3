//! The estimator API: configs reject unknown fields and name bad ones; identical ensemble members give
//! zero epistemic variance; p = 0 dropout gives zero MC variance and equals the deterministic pass; the
//! batched MC-dropout pass over `[D·B]` rows equals `D` separate forwards with the same masks;
//! variational masks stay fixed until reset; one ensemble step trains every member exactly as if it
//! were trained alone.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_nn::{Tape, Tensor};
use wary_uncertainty::ensemble::{bootstrap_indices, make_members_identical};
use wary_uncertainty::{
    Error, Estimator, EstimatorConfig, Method, PassDropout, PassModel, TrainConfig,
    VariationalMasks, tile_passes,
};

fn small(cfg: EstimatorConfig) -> EstimatorConfig {
    EstimatorConfig {
        inputs: 2,
        outputs: 3,
        hidden: vec![16, 16],
        ..cfg
    }
}

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

#[test]
fn config_rejects_unknown_fields_and_names_bad_ones() {
    let e = EstimatorConfig::from_toml_str("memebers = 5").unwrap_err();
    assert!(matches!(e, Error::Parse(_)), "{e}");
    assert!(e.to_string().contains("memebers"), "{e}");
    let e = EstimatorConfig::from_toml_str("[log_var]\nmni = -3.0").unwrap_err();
    assert!(e.to_string().contains("mni"), "{e}");
    let ok = EstimatorConfig::from_toml_str(
        "members = 3\npasses = 4\ndropout = 0.2\nhidden = [32]\n[log_var]\nmin = -6.0\nkind = \"soft\"",
    )
    .unwrap();
    assert_eq!((ok.members, ok.passes, ok.hidden.clone()), (3, 4, vec![32]));
    assert_eq!(ok.log_var.min, -6.0);
    for (toml, field) in [
        ("dropout = 1.0", "dropout"),
        ("members = 0", "members"),
        ("passes = 0", "passes"),
        ("hidden = [8, 0]", "hidden[1]"),
        ("[log_var]\nmin = 3.0\nmax = 2.0", "log_var.max"),
        ("members = 1\nbootstrap = true", "bootstrap"),
        ("inputs = 0", "inputs"),
    ] {
        let e = EstimatorConfig::from_toml_str(toml).unwrap_err();
        match &e {
            Error::Config { field: f, .. } => assert_eq!(f, field, "{toml}: {e}"),
            other => panic!("{toml}: expected a Config error, got {other}"),
        }
    }
    let t = TrainConfig {
        lr: -1.0,
        ..TrainConfig::default()
    };
    assert!(t.validate().unwrap_err().to_string().contains("`lr`"));
}

#[test]
fn methods_follow_members_and_passes() {
    assert_eq!(EstimatorConfig::heteroscedastic().method(), Method::Single);
    assert_eq!(
        EstimatorConfig::mc_dropout(0.1, 50).method(),
        Method::McDropout
    );
    assert_eq!(EstimatorConfig::ensemble(5).method(), Method::Ensemble);
    let d = EstimatorConfig::default();
    assert_eq!(d.method(), Method::EnsembleMcDropout);
    assert_eq!(d.total_passes(), 40);
}

#[test]
fn identical_members_give_zero_epistemic_variance() {
    let mut est = Estimator::new(small(EstimatorConfig::ensemble(5)), &mut rng(0)).unwrap();
    let x = Tensor::uniform([7, 2], -2.0, 2.0, &mut rng(1));
    let before = est.predict(&x, &mut rng(2));
    assert!(
        before.epistemic.data().iter().all(|&e| e > 0.0),
        "independently initialised members should disagree"
    );
    let ids: Vec<_> = est.store.ids().collect();
    let mut tensors: Vec<Tensor> = ids.iter().map(|&id| est.store.get(id).clone()).collect();
    make_members_identical(&mut tensors.iter_mut().collect::<Vec<_>>(), 2);
    for (&id, t) in ids.iter().zip(tensors) {
        *est.store.get_mut(id) = t;
    }
    let after = est.predict(&x, &mut rng(2));
    assert!(
        after.epistemic.data().iter().all(|&e| e == 0.0),
        "{:?}",
        after.epistemic
    );
    assert!(after.aleatoric.data().iter().all(|&a| a > 0.0));
    assert_eq!(after.total, after.aleatoric);
}

#[test]
fn p_zero_dropout_gives_zero_mc_variance_and_the_deterministic_pass() {
    let cfg = small(EstimatorConfig::mc_dropout(0.0, 8));
    let mut est = Estimator::new(cfg.clone(), &mut rng(0)).unwrap();
    let x = Tensor::uniform([5, 2], -2.0, 2.0, &mut rng(1));
    let mc = est.predict(&x, &mut rng(2));
    // zero up to the rounding of the matrix kernels (rows of one product may be computed by different
    // micro-kernels); here it is exactly zero
    assert!(
        mc.epistemic.data().iter().all(|&e| e <= 1e-12),
        "{:?}",
        mc.epistemic
    );
    // the same weights with a single deterministic pass
    let mut det = Estimator::new(
        EstimatorConfig {
            passes: 1,
            ..cfg.clone()
        },
        &mut rng(0),
    )
    .unwrap();
    let d = det.predict(&x, &mut rng(2));
    // the same numbers up to f32 rounding: a [D·B] product and a [B] product may block differently
    assert!(
        mc.mean.max_abs_diff(&d.mean) < 1e-5,
        "{:?} vs {:?}",
        mc.mean,
        d.mean
    );
    assert!(mc.aleatoric.max_abs_diff(&d.aleatoric) < 1e-5);
    // and with p > 0 the passes do differ
    let mut drop = Estimator::new(
        EstimatorConfig {
            dropout: 0.2,
            ..cfg
        },
        &mut rng(0),
    )
    .unwrap();
    let p = drop.predict(&x, &mut rng(2));
    assert!(
        p.epistemic.data().iter().all(|&e| e > 0.0),
        "{:?}",
        p.epistemic
    );
}

#[test]
fn same_seed_same_prediction_other_seed_other_masks() {
    let mut est = Estimator::new(small(EstimatorConfig::default()), &mut rng(0)).unwrap();
    let x = Tensor::uniform([4, 2], -1.0, 1.0, &mut rng(1));
    let a = est.predict(&x, &mut rng(9));
    let b = est.predict(&x, &mut rng(9));
    let c = est.predict(&x, &mut rng(10));
    assert_eq!(a, b);
    assert_ne!(a.epistemic, c.epistemic);
}

#[test]
fn batched_mc_dropout_equals_d_separate_forwards_with_the_same_masks() {
    let cfg = small(EstimatorConfig::ensemble_mc_dropout(3, 4, 0.3));
    let est = Estimator::new(cfg, &mut rng(0)).unwrap();
    let (k, d, b) = (3, 4, 5);
    let x = Tensor::uniform([b, 2], -1.0, 1.0, &mut rng(1));
    let mut tape = Tape::new();
    // one batched pass over [D·B] rows; the variational masks record what was drawn
    let mut masks = VariationalMasks::new(0.3);
    let batched = {
        let mut r = rng(2);
        let mut g = tape.no_grad(&est.store);
        let xv = g.input(&x);
        let xt = tile_passes(&mut g, xv, d);
        let mut drop = PassDropout::variational(&mut masks, &mut r);
        let y = est.net.forward(&mut g, xt, &mut drop);
        assert_eq!(g.shape(y).dims(), &[k, d * b, 6]);
        g.tensor(y)
    };
    // D separate forwards of [B] rows, each with its slice of the same masks
    for pass in 0..d {
        let mut g = tape.no_grad(&est.store);
        let xv = g.input(&x);
        let y = est.net.mlp.forward_with(&mut g, xv, |g, i, h| {
            let m = masks.mask(i).unwrap();
            let c = m.cols();
            // rows of member kk, pass `pass`: ((kk·D + pass)·B + j)
            let mut sel = Vec::with_capacity(k * b * c);
            for kk in 0..k {
                let r0 = (kk * d + pass) * b;
                sel.extend_from_slice(&m.data()[r0 * c..(r0 + b) * c]);
            }
            let mv = g.input_slice(&sel, [k, b, c]);
            g.mul(h, mv)
        });
        let y = g.tensor(y);
        for kk in 0..k {
            for j in 0..b {
                let row = |t: &Tensor, r: usize| t.data()[r * 6..(r + 1) * 6].to_vec();
                let want = row(&y, kk * b + j);
                let got = row(&batched, (kk * d + pass) * b + j);
                for (a, w) in got.iter().zip(&want) {
                    assert!(
                        (a - w).abs() < 1e-5,
                        "member {kk} pass {pass} row {j}: {got:?} vs {want:?}"
                    );
                }
            }
        }
    }
}

#[test]
fn variational_masks_stay_fixed_until_reset() {
    let est = Estimator::new(small(EstimatorConfig::mc_dropout(0.5, 2)), &mut rng(0)).unwrap();
    let x = Tensor::uniform([6, 2], -1.0, 1.0, &mut rng(1));
    let mut tape = Tape::new();
    let mut masks = VariationalMasks::new(0.5);
    let mut r = rng(3);
    let mut run = |masks: &mut VariationalMasks, r: &mut ChaCha8Rng| {
        let mut g = tape.no_grad(&est.store);
        let xv = g.input(&x);
        let mut drop = PassDropout::variational(masks, r);
        let y = est.net.forward(&mut g, xv, &mut drop);
        g.tensor(y)
    };
    let a = run(&mut masks, &mut r);
    let b = run(&mut masks, &mut r);
    assert_eq!(a, b, "the same trajectory masks must give the same outputs");
    let before = masks.mask(0).unwrap().clone();
    masks.reset_trajectory(2, 6, &mut r);
    let after = masks.mask(0).unwrap().clone();
    let c = before.cols();
    for row in 0..6 {
        let same = before.data()[row * c..(row + 1) * c] == after.data()[row * c..(row + 1) * c];
        if row == 2 {
            assert!(!same, "trajectory 2 was not resampled");
        } else {
            assert!(same, "row {row} changed when only trajectory 2 restarted");
        }
    }
    masks.reset();
    assert!(masks.mask(0).is_none());
    let d = run(&mut masks, &mut r);
    assert_ne!(a, d);
}

#[test]
fn one_ensemble_step_trains_each_member_as_if_alone() {
    let (k, n) = (3, 12);
    let cfg = small(EstimatorConfig {
        bootstrap: true,
        ..EstimatorConfig::ensemble(k)
    });
    let mut ens = Estimator::new(cfg.clone(), &mut rng(0)).unwrap();
    let x = Tensor::uniform([n, 2], -1.0, 1.0, &mut rng(1));
    let y = Tensor::uniform([n, 3], -1.0, 1.0, &mut rng(2));
    let rows = bootstrap_indices(n, k, &mut rng(3));
    assert_ne!(rows[0], rows[1], "members should get different resamples");
    assert!(rows.iter().flatten().all(|&i| i < n));
    // K single-member estimators holding member k's initial weights
    let single_cfg = EstimatorConfig {
        members: 1,
        bootstrap: false,
        ..cfg
    };
    let ids: Vec<_> = ens.store.ids().collect();
    let member_slice = |t: &Tensor, m: usize| {
        let per = t.numel() / k;
        let mut dims = t.dims().to_vec();
        dims[0] = 1;
        Tensor::from_vec(t.data()[m * per..(m + 1) * per].to_vec(), dims.as_slice())
    };
    let mut singles: Vec<Estimator> = (0..k)
        .map(|m| {
            let mut s = Estimator::new(single_cfg.clone(), &mut rng(99)).unwrap();
            let sids: Vec<_> = s.store.ids().collect();
            for (&sid, &id) in sids.iter().zip(&ids) {
                *s.store.get_mut(sid) = member_slice(ens.store.get(id), m);
            }
            s
        })
        .collect();
    let train = TrainConfig {
        lr: 1e-2,
        ..TrainConfig::default()
    };
    for _ in 0..5 {
        let l = ens.train_step(&x, &y, &rows, &train, &mut rng(4)).unwrap();
        let mut sum = 0.0;
        for (m, s) in singles.iter_mut().enumerate() {
            sum += s
                .train_step(&x, &y, std::slice::from_ref(&rows[m]), &train, &mut rng(4))
                .unwrap();
        }
        assert!(
            (l - sum).abs() < 1e-4 * sum.abs().max(1.0),
            "ensemble loss {l} vs Σ members {sum}"
        );
    }
    for (m, s) in singles.iter().enumerate() {
        let sids: Vec<_> = s.store.ids().collect();
        for (&sid, &id) in sids.iter().zip(&ids) {
            let want = s.store.get(sid);
            let got = member_slice(ens.store.get(id), m);
            assert!(
                got.max_abs_diff(want) < 1e-5,
                "member {m} {} differs from training alone by {}",
                ens.store.name(id),
                got.max_abs_diff(want)
            );
        }
    }
}

#[test]
fn training_reduces_the_loss_and_is_reproducible() {
    let cfg = small(EstimatorConfig::default());
    let x = Tensor::uniform([32, 2], -1.0, 1.0, &mut rng(1));
    let y = Tensor::from_vec(
        (0..32)
            .flat_map(|i| {
                let (a, b) = (x.data()[2 * i], x.data()[2 * i + 1]);
                [a + b, a * b, (a - b).sin()]
            })
            .collect(),
        [32, 3],
    );
    let train = TrainConfig {
        steps: 150,
        batch_size: 16,
        lr: 3e-3,
        ..TrainConfig::default()
    };
    let run = || {
        let mut est = Estimator::new(cfg.clone(), &mut rng(0)).unwrap();
        let losses = est.fit(&x, &y, &train, &mut rng(5)).unwrap();
        (losses, est.predict(&x, &mut rng(6)))
    };
    let (l1, p1) = run();
    let (l2, p2) = run();
    assert_eq!(l1, l2);
    assert_eq!(p1, p2);
    let first: f32 = l1[..10].iter().sum::<f32>() / 10.0;
    let last: f32 = l1[l1.len() - 10..].iter().sum::<f32>() / 10.0;
    assert!(last < first - 1.0, "loss did not fall: {first} -> {last}");
}

#[test]
#[should_panic(expected = "is not [B, 2]")]
fn wrong_input_width_panics_naming_the_shape() {
    let mut est = Estimator::new(small(EstimatorConfig::ensemble(2)), &mut rng(0)).unwrap();
    est.predict(&Tensor::zeros([4, 3]), &mut rng(1));
}

#[test]
fn per_pass_masks_are_shared_by_the_samples_of_a_pass() {
    let cfg = small(EstimatorConfig::ensemble_mc_dropout(2, 3, 0.5));
    let est = Estimator::new(cfg, &mut rng(0)).unwrap();
    let b = 4;
    // four copies of the same input: within a pass they must agree, across passes they must not
    let x = Tensor::from_vec([0.3f32, -0.7].repeat(b), [b, 2]);
    let mut tape = Tape::new();
    let mut r = rng(1);
    let mut g = tape.no_grad(&est.store);
    let xv = g.input(&x);
    let xt = tile_passes(&mut g, xv, 3);
    let mut drop = PassDropout::per_pass(0.5, b, &mut r);
    let y = est.net.forward(&mut g, xt, &mut drop);
    let v = g.value(y);
    let row = |r: usize| &v[r * 6..(r + 1) * 6];
    for pass in 0..6 {
        for j in 1..b {
            assert_eq!(row(pass * b), row(pass * b + j), "pass {pass} sample {j}");
        }
    }
    assert_ne!(row(0), row(b), "passes 0 and 1 drew the same mask");
}
