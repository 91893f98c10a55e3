//! Contract of the student network: config validation names the field; the batched `M`-pass control
//! step equals the naive loop of `M` forwards given the same masks (within 1e-5), for the
//! uncertainty-aware student and the baseline, over several recurrent steps; episode resets zero
//! only the flagged envs; checkpoints round-trip and reject other shapes naming the tensor and both
//! shapes; finite-difference gradients through the gated belief head and one GRU step of the batched
//! ensemble.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_nn::gradcheck::{GradCheck, assert_gradients};
use wary_nn::{Tensor, Var};
use wary_policy::inference::MaskBuffers;
use wary_policy::obs::{HEIGHTS_DIM, PROPRIO_DIM};
use wary_policy::student::{Dropout, PassMasks, tile_indices};
use wary_policy::{
    InferenceMode, Student, StudentConfig, StudentInference, StudentState, VarianceEncoding,
    naive_step,
};

fn tiny() -> StudentConfig {
    StudentConfig {
        extero_hidden: vec![8],
        extero_out: 3,
        members: 2,
        dropout_passes: 3,
        gru_hidden: 6,
        belief_hidden: 5,
        decoder_hidden: 7,
        action_hidden: vec![9],
        ..StudentConfig::default()
    }
}

fn inputs(n: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
    inputs_for(&tiny(), n, seed)
}

/// Random proprio and heights; with `missing_input` a 0/1 mask after the heights (missing points
/// filled with 0, as the sim fills them).
fn inputs_for(cfg: &StudentConfig, n: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let p = Tensor::randn([n, PROPRIO_DIM], &mut r).into_vec();
    let mut h = Tensor::randn([n, HEIGHTS_DIM], &mut r).into_vec();
    if cfg.missing_input {
        let m: Vec<f32> = (0..n * HEIGHTS_DIM)
            .map(|_| {
                if rand::RngExt::random::<f32>(&mut r) < 0.3 {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        let mut both = Vec::with_capacity(n * 2 * HEIGHTS_DIM);
        for e in 0..n {
            let row = e * HEIGHTS_DIM..(e + 1) * HEIGHTS_DIM;
            both.extend(
                h[row.clone()]
                    .iter()
                    .zip(&m[row.clone()])
                    .map(|(z, k)| z * (1.0 - k)),
            );
            both.extend_from_slice(&m[row]);
        }
        h = both;
    }
    (p, h)
}

/// A directory for one test's files under the system's temp dir, created.
fn scratch_dir(tag: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("wary-student-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn config_validation_names_the_field() {
    assert!(StudentConfig::default().validate().is_ok());
    let e = StudentConfig {
        dropout: 1.0,
        ..StudentConfig::default()
    }
    .validate()
    .unwrap_err()
    .to_string();
    assert!(e.contains("student.dropout"), "{e}");
    let e = StudentConfig {
        members: 0,
        ..StudentConfig::default()
    }
    .validate()
    .unwrap_err()
    .to_string();
    assert!(e.contains("student.members"), "{e}");
    let e = StudentConfig::from_toml_str("members = 3\nbogus = 1\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("bogus"), "{e}");
    let c =
        StudentConfig::from_toml_str("members = 3\n[log_var]\nmin = -4.0\nmax = 4.0\n").unwrap();
    assert_eq!((c.members, c.log_var.min), (3, -4.0));
    let e = StudentConfig::from_toml_str("[log_var]\nmin = 5.0\nmax = 4.0\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("student.log_var.max"), "{e}");
}

#[test]
fn reference_sizes_and_the_baseline_drops_the_variance_input() {
    let mut r = ChaCha8Rng::seed_from_u64(0);
    let s = Student::new(&StudentConfig::default(), &mut r).unwrap();
    let p = s.params();
    let dims = |n: &str| p.get(p.id(n).unwrap()).dims().to_vec();
    assert_eq!(dims("extero.0.weight"), [80, 52]);
    assert_eq!(dims("belief.gru.weight_ih"), [5, 768, 373]);
    assert_eq!(dims("belief.gru.weight_hh"), [5, 768, 256]);
    assert_eq!(dims("belief.gate.weight"), [5, 240, 256]);
    assert_eq!(dims("belief.head.2.weight"), [5, 240, 256]);
    assert_eq!(dims("decoder.heights.2.weight"), [5, 416, 256]);
    assert_eq!(dims("decoder.privileged.2.weight"), [5, 100, 256]);
    assert_eq!(dims("action.0.weight"), [256, 133 + 240 + 208]);
    assert_eq!(dims("action.6.weight"), [16, 128]);
    let b = Student::new(&StudentConfig::baseline(), &mut r).unwrap();
    let p = b.params();
    assert_eq!(
        p.get(p.id("action.0.weight").unwrap()).dims(),
        [256, 133 + 240]
    );
}

fn batched_equals_naive(cfg: StudentConfig) {
    let mut r = ChaCha8Rng::seed_from_u64(1);
    let s = Student::new(&cfg, &mut r).unwrap();
    let (n, d) = (3, cfg.dropout_passes);
    let mut st_a = StudentState::new(&s, n);
    let mut st_b = StudentState::new(&s, n);
    let mut inf = StudentInference::new();
    let mut masks = MaskBuffers::default();
    for step in 0..3 {
        let (p, h) = inputs_for(&cfg, n, 10 + step);
        masks.sample(&s, d, n, &mut r);
        let a = inf
            .step_with_masks(&s, &mut st_a, &p, &h, d, masks.as_masks())
            .unwrap()
            .clone();
        let b = naive_step(&s, &mut st_b, &p, &h, d, Some(masks.as_masks()));
        for (what, x, y) in [
            ("actions", &a.actions, &b.actions),
            ("belief", &a.belief_mean, &b.belief_mean),
            ("heights", &a.heights_mean, &b.heights_mean),
            ("variance", &a.total_variance, &b.total_variance),
            (
                "hidden",
                &st_a.hidden().data().to_vec(),
                &st_b.hidden().data().to_vec(),
            ),
        ] {
            let e = max_diff(x, y);
            assert!(e <= 1e-5, "step {step}: {what} differs by {e}");
        }
        assert!(a.total_variance.iter().all(|v| *v > 0.0));
    }
    // deterministic: dropout off, one pass per member
    let (p, h) = inputs_for(&cfg, n, 99);
    let a = inf
        .step(&s, &mut st_a, &p, &h, InferenceMode::Deterministic, &mut r)
        .unwrap()
        .clone();
    let b = naive_step(&s, &mut st_b, &p, &h, 1, None);
    assert!(max_diff(&a.actions, &b.actions) <= 1e-5);
    assert!(max_diff(&a.total_variance, &b.total_variance) <= 1e-5);
}

#[test]
fn batched_step_equals_the_naive_loop() {
    batched_equals_naive(StudentConfig {
        members: 3,
        dropout_passes: 4,
        ..StudentConfig::default()
    });
}

#[test]
fn batched_step_equals_the_naive_loop_when_reading_the_missing_mask() {
    batched_equals_naive(StudentConfig {
        missing_input: true,
        ..tiny()
    });
}

#[test]
fn the_missing_mask_widens_the_encoder_and_changes_the_belief() {
    let cfg = StudentConfig {
        missing_input: true,
        ..tiny()
    };
    assert_eq!((cfg.height_input(), cfg.extero_input()), (416, 104));
    let mut r = ChaCha8Rng::seed_from_u64(4);
    let s = Student::new(&cfg, &mut r).unwrap();
    let p = s.params();
    assert_eq!(p.get(p.id("extero.0.weight").unwrap()).dims(), [8, 104]);
    // the same heights (a missing point reads 0 m), with and without the mask saying so
    let n = 2;
    let (pr, h) = inputs_for(&cfg, n, 5);
    let mut cleared = h.clone();
    for e in 0..n {
        cleared[e * 416 + 208..(e + 1) * 416].fill(0.0);
    }
    assert_ne!(h, cleared, "the draw has missing points");
    let step = |x: &[f32]| {
        let mut st = StudentState::new(&s, n);
        StudentInference::new()
            .step(
                &s,
                &mut st,
                &pr,
                x,
                InferenceMode::Deterministic,
                &mut ChaCha8Rng::seed_from_u64(0),
            )
            .unwrap()
            .belief_mean
            .clone()
    };
    assert!(max_diff(&step(&h), &step(&cleared)) > 1e-4);
    // a student built without it takes 208 values per env and rejects 416
    let plain = Student::new(&tiny(), &mut r).unwrap();
    let mut st = StudentState::new(&plain, n);
    let wrong = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let _ = StudentInference::new().step(
            &plain,
            &mut st,
            &pr,
            &h,
            InferenceMode::Deterministic,
            &mut ChaCha8Rng::seed_from_u64(0),
        );
    }));
    assert!(wrong.is_err());
}

#[test]
fn batched_step_equals_the_naive_loop_for_the_baseline() {
    batched_equals_naive(StudentConfig {
        variance_input: false,
        ..tiny()
    });
}

#[test]
fn stochastic_mode_is_seeded_and_its_variance_exceeds_the_deterministic_one() {
    let mut r = ChaCha8Rng::seed_from_u64(2);
    let s = Student::new(&tiny(), &mut r).unwrap();
    let (p, h) = inputs(4, 3);
    let run = |mode, seed| {
        let mut st = StudentState::new(&s, 4);
        let mut inf = StudentInference::new();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        inf.step(&s, &mut st, &p, &h, mode, &mut rng)
            .unwrap()
            .clone()
    };
    let m = InferenceMode::configured(&s);
    assert_eq!(m, InferenceMode::Stochastic { passes: 3 });
    assert_eq!(run(m, 5), run(m, 5));
    assert_ne!(run(m, 5).actions, run(m, 6).actions);
    // the model part of eq. 3 grows with the dropout passes on average
    let sum = |v: &[f32]| v.iter().map(|x| *x as f64).sum::<f64>();
    let det = sum(&run(InferenceMode::Deterministic, 0).total_variance);
    let sto = sum(&run(InferenceMode::Stochastic { passes: 8 }, 0).total_variance);
    assert!(sto > det, "stochastic {sto} vs deterministic {det}");
}

#[test]
fn reset_zeroes_only_the_flagged_envs() {
    let mut r = ChaCha8Rng::seed_from_u64(3);
    let s = Student::new(&tiny(), &mut r).unwrap();
    let mut st = StudentState::new(&s, 3);
    let mut inf = StudentInference::new();
    let (p, h) = inputs(3, 4);
    inf.step(&s, &mut st, &p, &h, InferenceMode::Deterministic, &mut r)
        .unwrap();
    let before = st.hidden().clone();
    st.reset(&[false, true, false]);
    let (k, n, hs) = (2, 3, 6);
    for m in 0..k {
        for e in 0..n {
            let row = |t: &Tensor| t.data()[(m * n + e) * hs..(m * n + e + 1) * hs].to_vec();
            if e == 1 {
                assert!(row(st.hidden()).iter().all(|v| *v == 0.0));
            } else {
                assert_eq!(row(st.hidden()), row(&before));
                assert!(row(&before).iter().any(|v| *v != 0.0));
            }
        }
    }
    // a NaN observation is an error naming the group and env, and changes nothing
    let mut bad = h.clone();
    bad[HEIGHTS_DIM + 5] = f32::NAN;
    let snapshot = st.clone();
    let e = inf
        .step(&s, &mut st, &p, &bad, InferenceMode::Deterministic, &mut r)
        .unwrap_err()
        .to_string();
    assert!(e.contains("heights") && e.contains("env 1"), "{e}");
    assert_eq!(st, snapshot);
}

#[test]
fn checkpoints_round_trip_and_reject_other_shapes() {
    let dir = scratch_dir("ckpt");
    let path = dir.join("student.safetensors");
    let mut r = ChaCha8Rng::seed_from_u64(4);
    let s = Student::new(&tiny(), &mut r).unwrap();
    s.save(&path).unwrap();
    let modified = std::fs::metadata(&path).unwrap().modified().unwrap();
    let l = Student::load(&path).unwrap();
    assert_eq!(l.config(), s.config());
    for ((_, n1, t1), (_, n2, t2)) in s.params().iter().zip(l.params().iter()) {
        assert_eq!((n1, t1), (n2, t2));
    }
    // loading for evaluation never writes
    assert_eq!(
        std::fs::metadata(&path).unwrap().modified().unwrap(),
        modified
    );
    let mut other = Student::new(
        &StudentConfig {
            gru_hidden: 7,
            ..tiny()
        },
        &mut r,
    )
    .unwrap();
    let before: Vec<Tensor> = other.params().iter().map(|(_, _, t)| t.clone()).collect();
    let e = other.load_weights(&path).unwrap_err().to_string();
    assert!(
        e.contains("belief.gru.weight_ih")
            && e.contains("[2, 18, 145]")
            && e.contains("[2, 21, 145]"),
        "{e}"
    );
    let after: Vec<Tensor> = other.params().iter().map(|(_, _, t)| t.clone()).collect();
    assert_eq!(before, after, "a failed load changed the network");
    // reduced storage for shipping: smaller files that load back close to the f32 weights
    let f32_len = std::fs::metadata(&path).unwrap().len();
    for (storage, rel, max_len) in [
        (wary_nn::Storage::F16, 1e-3f32, f32_len * 6 / 10),
        (wary_nn::Storage::I8Rows, 1e-2, f32_len * 4 / 10),
    ] {
        let p = dir.join(format!("{storage:?}.safetensors"));
        s.save_as(&p, storage).unwrap();
        assert!(
            std::fs::metadata(&p).unwrap().len() < max_len,
            "{storage:?}"
        );
        let l = Student::load(&p).unwrap();
        for ((_, n, a), (_, _, b)) in s.params().iter().zip(l.params().iter()) {
            let scale = a
                .data()
                .iter()
                .fold(0.0f32, |m, x| m.max(x.abs()))
                .max(1e-6);
            let err = a
                .data()
                .iter()
                .zip(b.data())
                .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
            assert!(
                err <= rel * scale,
                "{storage:?} {n}: max error {err} of scale {scale}"
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn an_overlay_stores_the_trained_tensors_and_takes_the_rest_from_its_parent() {
    let dir = scratch_dir("overlay");
    let (pdir, cdir) = (dir.join("distill"), dir.join("finetune"));
    std::fs::create_dir_all(&pdir).unwrap();
    std::fs::create_dir_all(&cdir).unwrap();
    let mut r = ChaCha8Rng::seed_from_u64(6);
    let s = Student::new(&tiny(), &mut r).unwrap();
    let parent = pdir.join("student.safetensors");
    s.save_as(&parent, wary_nn::Storage::I8Rows).unwrap();
    // stage 3: only the action net changes
    let mut tuned = s.clone();
    let ids = tuned.params().ids_with_prefix("action.");
    assert!(!ids.is_empty());
    for id in ids {
        for x in tuned.params_mut().get_mut(id).data_mut() {
            *x += 0.25;
        }
    }
    let child = cdir.join("student.safetensors");
    tuned
        .save_overlay(&child, wary_nn::Storage::F32, &parent, &["action."])
        .unwrap();
    let full = dir.join("full.safetensors");
    tuned.save(&full).unwrap();
    assert!(
        std::fs::metadata(&child).unwrap().len() * 2 < std::fs::metadata(&full).unwrap().len(),
        "the overlay holds the action net only"
    );
    let back = Student::load(&child).unwrap();
    let from_parent = Student::load(&parent).unwrap();
    for (((_, n, a), (_, _, b)), (_, _, p)) in back
        .params()
        .iter()
        .zip(tuned.params().iter())
        .zip(from_parent.params().iter())
    {
        if n.starts_with("action.") {
            assert_eq!(a, b, "{n}: the overlay's own tensor");
        } else {
            assert_eq!(a, p, "{n}: the parent's tensor");
        }
    }
    // a network that does not share its belief with the parent is refused, naming the tensor
    let other = Student::new(&tiny(), &mut r).unwrap();
    let e = other
        .save_overlay(
            dir.join("bad.safetensors"),
            wary_nn::Storage::F32,
            &parent,
            &["action."],
        )
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("differs from the parent") && e.contains("tensor `"),
        "{e}"
    );
    // a changed parent is refused by name
    other.save_as(&parent, wary_nn::Storage::I8Rows).unwrap();
    let e = Student::load(&child).unwrap_err().to_string();
    assert!(e.contains("has changed") && e.contains("distill"), "{e}");
    std::fs::remove_file(&parent).unwrap();
    let e = Student::load(&child).unwrap_err().to_string();
    assert!(
        e.contains("cannot be read") && e.contains("../distill/student.safetensors"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Gradients of a scalar of every output of one batched step (two passes per member, given masks)
/// with respect to the inputs, the carried GRU states and every parameter touched.
#[test]
fn gradients_through_the_gated_belief_head_and_one_gru_step() {
    let cfg = StudentConfig {
        extero_hidden: vec![4],
        extero_out: 2,
        members: 2,
        gru_hidden: 3,
        belief_hidden: 3,
        decoder_hidden: 3,
        action_hidden: vec![4],
        ..StudentConfig::default()
    };
    let mut r = ChaCha8Rng::seed_from_u64(5);
    let s = Student::new(&cfg, &mut r).unwrap();
    let (b, d, k) = (2, 2, 2);
    let mut masks = MaskBuffers::default();
    masks.sample(&s, d, b, &mut r);
    let mut pm = vec![0.0; k * d * b * 3];
    wary_nn::layers::fill_mask(&mut pm, 0.1, &mut r);
    let mut tile = Vec::new();
    tile_indices(k, d, b, &mut tile);
    let (p, h) = inputs(b, 6);
    let h0 = Tensor::randn([k, b, 3], &mut r);
    let proj = Tensor::randn([1, 2 * 4], &mut r);
    let mut store = s.params().clone();
    assert_gradients(
        &mut store,
        &[
            Tensor::from_vec(p, [b, PROPRIO_DIM]),
            Tensor::from_vec(h, [b, HEIGHTS_DIM]),
            h0,
        ],
        GradCheck::default(),
        |g, x: &[Var]| {
            let masks = PassMasks {
                belief: &masks.belief,
                heights: &masks.heights,
                privileged: Some(pm.as_slice()),
            };
            let bv = s.belief_step(
                g,
                x[0],
                x[1],
                x[2],
                d,
                &mut Dropout::Given(masks),
                &tile,
                true,
            );
            let pr = g.input(&proj);
            let bm = g.mul(bv.belief_mean, pr);
            let l1 = g.sum(bm);
            let l2 = g.square(bv.heights);
            let l2 = g.mean(l2);
            let l3 = g.square(bv.privileged.unwrap());
            let l3 = g.mean(l3);
            let l4 = g.sum(bv.hidden);
            let l = g.add(l1, l2);
            let l = g.add(l, l3);
            g.add(l, l4)
        },
    );
}

#[test]
fn the_log_encoding_reads_zero_at_the_reference_and_ln_4_where_the_variance_quadruples() {
    use wary_policy::student::VARIANCE_REFERENCE;
    let log = VarianceEncoding::Log;
    assert_eq!(log.encode(VARIANCE_REFERENCE), 0.0);
    assert!((log.encode(4.0 * VARIANCE_REFERENCE) - 4f32.ln()).abs() < 1e-6);
    assert!(
        log.encode(0.0).is_finite(),
        "a zero variance must not reach the net as -inf"
    );
    assert_eq!(VarianceEncoding::Raw.encode(0.007), 0.007);
    let v = [0.0007f32, 0.0025, 0.01, 0.3];
    let mut s = v;
    log.encode_slice(&mut s);
    let params = wary_nn::ParamStore::new();
    let mut tape = wary_nn::Tape::new();
    let mut g = tape.no_grad(&params);
    let x = g.input_slice(&v, [1, v.len()]);
    let y = log.encode_var(&mut g, x);
    assert!(max_diff(g.value(y), &s) < 1e-6, "{:?} vs {s:?}", g.value(y));
}

/// The action net reads `encode(Var)`: a log-encoding student's actions on a variance `v` are the
/// same network's actions, read raw, on `ln(v / σ_ref²)`; and they move when only the variance does.
#[test]
fn the_action_net_reads_the_encoded_variance() {
    let mut r = ChaCha8Rng::seed_from_u64(8);
    let s = Student::new(&tiny(), &mut r).unwrap();
    assert_eq!(s.config().variance_encoding, VarianceEncoding::Log);
    let mut raw_cfg = tiny();
    raw_cfg.variance_encoding = VarianceEncoding::Raw;
    let mut raw = Student::new(&raw_cfg, &mut r).unwrap();
    *raw.params_mut() = s.params().clone();
    let n = 3;
    let (p, _) = inputs(n, 9);
    let b = Tensor::randn([n, s.config().belief_dim()], &mut r).into_vec();
    let var: Vec<f32> = (0..n * HEIGHTS_DIM)
        .map(|i| 0.001 * (1 + i % 17) as f32)
        .collect();
    let act = |st: &Student, v: &[f32]| {
        let mut tape = wary_nn::Tape::new();
        let mut g = tape.no_grad(st.params());
        let op = g.input_slice(&p, [n, PROPRIO_DIM]);
        let bm = g.input_slice(&b, [n, st.config().belief_dim()]);
        let vv = g.input_slice(v, [n, HEIGHTS_DIM]);
        let a = st.act(&mut g, op, bm, Some(vv));
        g.value(a).to_vec()
    };
    let mut enc = var.clone();
    VarianceEncoding::Log.encode_slice(&mut enc);
    let (a_log, a_raw) = (act(&s, &var), act(&raw, &enc));
    assert!(max_diff(&a_log, &a_raw) < 1e-5);
    let quadrupled: Vec<f32> = var.iter().map(|v| 4.0 * v).collect();
    assert!(max_diff(&act(&s, &quadrupled), &a_log) > 1e-3);
}

#[test]
fn a_student_saved_before_the_variance_encoding_existed_loads_raw() {
    let dir = scratch_dir("enc");
    let path = dir.join("student.safetensors");
    let mut r = ChaCha8Rng::seed_from_u64(10);
    let s = Student::new(&tiny(), &mut r).unwrap();
    s.save(&path).unwrap();
    assert_eq!(
        Student::load(&path).unwrap().config().variance_encoding,
        VarianceEncoding::Log
    );
    // the config as a student of session 11 stored it: no `variance_encoding`
    let mut ckpt = wary_nn::Checkpoint::load(&path).unwrap();
    let mut json: serde_json::Value = serde_json::from_str(ckpt.meta("config").unwrap()).unwrap();
    json.as_object_mut().unwrap().remove("variance_encoding");
    ckpt.set_meta("config", json.to_string());
    ckpt.save(&path).unwrap();
    let old = Student::load(&path).unwrap();
    assert_eq!(old.config().variance_encoding, VarianceEncoding::Raw);
    assert_eq!(old.params().iter().count(), s.params().iter().count());
    // a bad value is named
    json["variance_encoding"] = "sqrt".into();
    ckpt.set_meta("config", json.to_string());
    ckpt.save(&path).unwrap();
    let e = Student::load(&path).unwrap_err().to_string();
    assert!(
        e.contains("student.safetensors") && e.contains("sqrt"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// A variance scale `c` set with `set_variance_scale` multiplies the reported total variance by `c`
/// on both inference paths and leaves the actions as they were (the first layer absorbs it), for
/// the log and the raw encodings and for the baseline; it survives a save and load.
#[test]
fn a_variance_scale_rescales_the_variance_and_keeps_the_actions() {
    for cfg in [
        tiny(),
        StudentConfig {
            variance_encoding: VarianceEncoding::Raw,
            ..tiny()
        },
        StudentConfig {
            variance_input: false,
            ..tiny()
        },
    ] {
        let mut r = ChaCha8Rng::seed_from_u64(21);
        let s = Student::new(&cfg, &mut r).unwrap();
        let mut scaled = s.clone();
        scaled.set_variance_scale(0.37).unwrap();
        assert_eq!(scaled.config().variance_scale, 0.37);
        let (n, d) = (3, cfg.dropout_passes);
        let (mut st_a, mut st_b, mut st_c) = (
            StudentState::new(&s, n),
            StudentState::new(&s, n),
            StudentState::new(&s, n),
        );
        let (mut inf_a, mut inf_b) = (StudentInference::new(), StudentInference::new());
        let mut masks = MaskBuffers::default();
        for step in 0..3 {
            let (p, h) = inputs_for(&cfg, n, 30 + step);
            masks.sample(&s, d, n, &mut r);
            let a = inf_a
                .step_with_masks(&s, &mut st_a, &p, &h, d, masks.as_masks())
                .unwrap()
                .clone();
            let b = inf_b
                .step_with_masks(&scaled, &mut st_b, &p, &h, d, masks.as_masks())
                .unwrap()
                .clone();
            let c = naive_step(&scaled, &mut st_c, &p, &h, d, Some(masks.as_masks()));
            let e = max_diff(&a.actions, &b.actions);
            assert!(e < 1e-4, "{cfg:?} step {step}: actions moved by {e}");
            let want: Vec<f32> = a.total_variance.iter().map(|v| v * 0.37).collect();
            for (x, y) in want.iter().zip(&b.total_variance) {
                assert!((x - y).abs() <= 1e-6 * x.abs().max(1e-3), "{x} vs {y}");
            }
            assert!(max_diff(&b.total_variance, &c.total_variance) <= 1e-5);
            assert!(max_diff(&b.actions, &c.actions) <= 1e-5);
        }
        // the actions do read the variance: the same scale with the first layer left as it was
        // moves them
        if cfg.variance_input {
            let told = StudentConfig {
                variance_scale: 0.37,
                ..cfg.clone()
            };
            let mut untold = Student::new(&told, &mut r).unwrap();
            *untold.params_mut() = s.params().clone();
            let (p, h) = inputs_for(&cfg, n, 40);
            let a = naive_step(&s, &mut StudentState::new(&s, n), &p, &h, 1, None);
            let b = naive_step(&untold, &mut StudentState::new(&s, n), &p, &h, 1, None);
            assert!(max_diff(&a.actions, &b.actions) > 1e-4);
        }
        let dir = scratch_dir("vscale");
        let path = dir.join("s.safetensors");
        scaled.save(&path).unwrap();
        let back = Student::load(&path).unwrap();
        assert_eq!(back.config().variance_scale, 0.37);
        let mut undone = back.clone();
        undone.set_variance_scale(1.0).unwrap();
        for ((_, name, x), (_, _, y)) in undone.params().iter().zip(s.params().iter()) {
            assert!(max_diff(x.data(), y.data()) < 1e-5, "{name}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
    let mut s = Student::new(&tiny(), &mut ChaCha8Rng::seed_from_u64(2)).unwrap();
    let err = s.set_variance_scale(0.0).unwrap_err().to_string();
    assert!(err.contains("student.variance_scale"), "{err}");
}
