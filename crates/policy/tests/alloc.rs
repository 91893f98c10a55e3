//! A warm batched student control step performs no heap allocation (counted by dhat's allocator, the
//! pattern of wary-nn's `tests/alloc.rs`): K = 5 members × D = 8 dropout passes at batch 4, and the
//! deterministic mode.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_policy::obs::{HEIGHTS_DIM, PROPRIO_DIM};
use wary_policy::{InferenceMode, Student, StudentConfig, StudentInference, StudentState};

#[global_allocator]
static ALLOC: dhat::Alloc = dhat::Alloc;

#[test]
fn warm_student_step_allocates_nothing() {
    let _profiler = dhat::Profiler::builder().testing().build();
    let mut r = ChaCha8Rng::seed_from_u64(0);
    let cfg = StudentConfig {
        gru_hidden: 32,
        belief_hidden: 32,
        decoder_hidden: 32,
        ..StudentConfig::default()
    };
    let student = Student::new(&cfg, &mut r).unwrap();
    let n = 4;
    let mut state = StudentState::new(&student, n);
    let mut inf = StudentInference::new();
    let p = vec![0.1f32; n * PROPRIO_DIM];
    let h = vec![-0.2f32; n * HEIGHTS_DIM];
    for mode in [
        InferenceMode::Stochastic { passes: 8 },
        InferenceMode::Deterministic,
    ] {
        for _ in 0..2 {
            inf.step(&student, &mut state, &p, &h, mode, &mut r)
                .unwrap();
        }
        let before = dhat::HeapStats::get();
        let grows = inf.grow_count();
        for _ in 0..10 {
            let out = inf
                .step(&student, &mut state, &p, &h, mode, &mut r)
                .unwrap();
            assert!(out.actions.iter().all(|v| v.is_finite()));
        }
        let after = dhat::HeapStats::get();
        assert_eq!(
            after.total_blocks, before.total_blocks,
            "a warm {mode:?} step allocated"
        );
        assert_eq!(inf.grow_count(), grows);
    }
}
