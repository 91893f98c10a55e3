//! Contract: GAE bootstraps on truncation (from the final observation's value) but not on
//! termination, and cuts the recursion at both; advantage normalisation is torch's `(x − mean) /
//! (std_unbiased + 1e-8)`.

use wary_rl::gae::{gae, normalize_advantages};

#[test]
fn gae_matches_hand_computation_with_terminated_and_truncated() {
    // N = 2, T = 3, γ = 0.9, λ = 0.8, step-major (t·N + i).
    // env 0: r = [1, 2, 3], V = [0.5, 1.0, 1.5], terminated at t = 1, V(s_T) = 2.0
    //   t=2: δ = 3 + 0.9·2.0 − 1.5 = 3.3                     A = 3.3
    //   t=1: terminated: δ = 2 − 1.0 = 1.0                   A = 1.0
    //   t=0: δ = 1 + 0.9·1.0 − 0.5 = 1.4; A = 1.4 + 0.72·1.0 = 2.12
    // env 1: r = [0.5, −1, 1], V = [0.2, 0.4, 0.6], truncated at t = 0 with V(s_final) = 3.0,
    //   V(s_T) = −1.0
    //   t=2: δ = 1 − 0.9 − 0.6 = −0.5                        A = −0.5
    //   t=1: δ = −1 + 0.9·0.6 − 0.4 = −0.86; A = −0.86 + 0.72·(−0.5) = −1.22
    //   t=0: truncated: δ = 0.5 + 0.9·3.0 − 0.2 = 3.0        A = 3.0
    let rewards = [1.0, 0.5, 2.0, -1.0, 3.0, 1.0];
    let values = [0.5, 0.2, 1.0, 0.4, 1.5, 0.6];
    let terminated = [false, false, true, false, false, false];
    let truncated = [false, true, false, false, false, false];
    let bootstrap = [0.0, 3.0, 0.0, 0.0, 0.0, 0.0];
    let last = [2.0, -1.0];
    let (mut adv, mut ret) = ([0.0f32; 6], [0.0f32; 6]);
    gae(
        2,
        0.9,
        0.8,
        &rewards,
        &values,
        &terminated,
        &truncated,
        &bootstrap,
        &last,
        &mut adv,
        &mut ret,
    );
    let want_adv = [2.12, 3.0, 1.0, -1.22, 3.3, -0.5];
    for k in 0..6 {
        assert!(
            (adv[k] - want_adv[k]).abs() < 1e-5,
            "A[{k}] = {} want {}",
            adv[k],
            want_adv[k]
        );
        assert!(
            (ret[k] - (want_adv[k] + values[k])).abs() < 1e-5,
            "R[{k}] = {}",
            ret[k]
        );
    }
}

#[test]
fn truncation_without_bootstrap_value_differs_from_termination_only_by_the_bootstrap() {
    let (r, v) = ([1.0f32], [0.25f32]);
    let (mut a1, mut r1, mut a2, mut r2) = ([0.0f32], [0.0f32], [0.0f32], [0.0f32]);
    gae(
        1,
        0.99,
        0.95,
        &r,
        &v,
        &[true],
        &[false],
        &[5.0],
        &[7.0],
        &mut a1,
        &mut r1,
    );
    gae(
        1,
        0.99,
        0.95,
        &r,
        &v,
        &[false],
        &[true],
        &[5.0],
        &[7.0],
        &mut a2,
        &mut r2,
    );
    assert!(
        (a1[0] - 0.75).abs() < 1e-6,
        "terminated must ignore both bootstrap and V(s_T)"
    );
    assert!(
        (a2[0] - (0.75 + 0.99 * 5.0)).abs() < 1e-5,
        "truncated must use V(s_final), not V(s_T)"
    );
}

#[test]
fn advantage_normalisation_is_torch_unbiased() {
    // torch: a = torch.tensor([1., 2., 3., 4.]); (a - a.mean()) / (a.std() + 1e-8)
    //   → [-1.1618950, -0.3872983, 0.3872983, 1.1618950]
    let mut a = [1.0f32, 2.0, 3.0, 4.0];
    normalize_advantages(&mut a);
    let want = [-1.161_895, -0.387_298_3, 0.387_298_3, 1.161_895];
    for k in 0..4 {
        assert!((a[k] - want[k]).abs() < 1e-6, "{a:?}");
    }
}
