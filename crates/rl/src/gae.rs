//! Generalised advantage estimation (Schulman et al. 2016) with separate termination and truncation.

/// GAE(γ, λ) over a rollout of `T` steps × `N` envs, all arrays step-major (`t·N + i`).
///
/// - `rewards, values, terminated, truncated, bootstrap: [T·N]`; `last_values: [N]` = V(s_T) of the
///   observation after the last step.
/// - A **terminated** step does not bootstrap: `δ = r − V(s_t)`.
/// - A **truncated** step (time-out) bootstraps from the value of the observation the episode ended in,
///   `bootstrap[t·N + i] = V(s_final)`: `δ = r + γ V(s_final) − V(s_t)`.
/// - Either flag cuts the advantage recursion at the episode boundary; otherwise
///   `δ = r + γ V(s_{t+1}) − V(s_t)` and `A_t = δ_t + γλ A_{t+1}`.
///
/// Writes `advantages` and `returns = advantages + values` (both `[T·N]`).
///
/// # Panics
/// If the lengths do not match `T·N`.
#[track_caller]
pub fn gae(
    num_envs: usize,
    gamma: f32,
    lambda: f32,
    rewards: &[f32],
    values: &[f32],
    terminated: &[bool],
    truncated: &[bool],
    bootstrap: &[f32],
    last_values: &[f32],
    advantages: &mut [f32],
    returns: &mut [f32],
) {
    let n = num_envs;
    let len = rewards.len();
    assert!(
        n > 0 && len.is_multiple_of(n),
        "gae: {len} rewards for {n} envs is not T·N"
    );
    for (name, l) in [
        ("values", values.len()),
        ("terminated", terminated.len()),
        ("truncated", truncated.len()),
        ("bootstrap", bootstrap.len()),
        ("advantages", advantages.len()),
        ("returns", returns.len()),
    ] {
        assert_eq!(l, len, "gae: `{name}` has {l} entries, rewards {len}");
    }
    assert_eq!(
        last_values.len(),
        n,
        "gae: last_values has {} entries for {n} envs",
        last_values.len()
    );
    let steps = len / n;
    for i in 0..n {
        let mut next_adv = 0.0f32;
        let mut next_value = last_values[i];
        for t in (0..steps).rev() {
            let k = t * n + i;
            let adv = if terminated[k] {
                rewards[k] - values[k]
            } else if truncated[k] {
                rewards[k] + gamma * bootstrap[k] - values[k]
            } else {
                rewards[k] + gamma * next_value - values[k] + gamma * lambda * next_adv
            };
            advantages[k] = adv;
            returns[k] = adv + values[k];
            next_adv = adv;
            next_value = values[k];
        }
    }
}

/// Normalise in place to zero mean and unit (unbiased, as `torch.std`) standard deviation:
/// `(x − mean) / (std + 1e-8)`, as rsl_rl does over the whole rollout.
pub fn normalize_advantages(adv: &mut [f32]) {
    let n = adv.len();
    if n == 0 {
        return;
    }
    let mean = adv.iter().map(|&x| x as f64).sum::<f64>() / n as f64;
    let var = if n > 1 {
        adv.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / (n - 1) as f64
    } else {
        0.0
    };
    let (mean, std) = (mean as f32, var.sqrt() as f32);
    for x in adv {
        *x = (*x - mean) / (std + 1e-8);
    }
}
