//! Deep ensembles (Lakshminarayanan et al. 2017) with stacked weights.
//!
//! The `K` members live in one [`wary_nn::EnsembleMlp`]: every layer's weights are `[K, out, in]`, so a
//! forward of all members is one batched product per layer, and one backward + optimizer step trains
//! all of them at once (their parameters do not interact: the loss is the sum of the members' losses,
//! see [`member_loss_scale`]). Members are initialised independently (each draws its own weights from
//! the seeded stream in turn); optionally each trains on its own bootstrap resample of the data
//! ([`bootstrap_indices`]).

use rand::{Rng, RngExt};
use wary_nn::{Graph, Tensor, Var};

/// For each of `members` members, `n` indices drawn uniformly with replacement from `0..n` (a
/// bootstrap resample of an `n`-point data set).
pub fn bootstrap_indices(
    n: usize,
    members: usize,
    rng: &mut (impl Rng + ?Sized),
) -> Vec<Vec<usize>> {
    (0..members)
        .map(|_| (0..n).map(|_| rng.random_range(0..n)).collect())
        .collect()
}

/// Gather each member's rows of `x: [N, F]` into `[K, n_k, F]` (all members must pick the same number
/// of rows), e.g. the members' bootstrap samples or their own minibatches.
///
/// # Panics
/// If the members pick different numbers of rows, or an index is out of bounds.
#[track_caller]
pub fn member_rows(g: &mut Graph, x: Var, rows: &[Vec<usize>]) -> Var {
    let k = rows.len();
    assert!(k > 0, "member_rows: no members");
    let n = rows[0].len();
    assert!(
        rows.iter().all(|r| r.len() == n),
        "member_rows: members pick {:?} rows, all must pick the same number",
        rows.iter().map(Vec::len).collect::<Vec<_>>()
    );
    let c = g.shape(x).cols();
    let flat: Vec<usize> = rows.iter().flatten().copied().collect();
    let gathered = g.gather_rows(x, &flat);
    g.reshape(gathered, [k, n, c])
}

/// The factor that turns the mean of a loss over all `K·N·O` elements of an ensemble batch into the
/// sum of the members' mean losses: `K`. With it, each member's gradient is exactly the gradient it
/// would get trained alone on its rows.
pub fn member_loss_scale(members: usize) -> f32 {
    members as f32
}

/// Copy member `from`'s parameters into every other member of the stacked tensors `params` (each
/// `[K, ...]`): the ensemble then holds `K` identical members (for tests of the zero-epistemic
/// identity).
///
/// # Panics
/// If a tensor's leading axis is not `K` or `from ≥ K`.
#[track_caller]
pub fn make_members_identical(params: &mut [&mut Tensor], from: usize) {
    for t in params.iter_mut() {
        let k = t.dims()[0];
        assert!(
            from < k,
            "make_members_identical: member {from} of a [{k}, ...] tensor {:?}",
            t.dims()
        );
        let per = t.numel() / k;
        let src = t.data()[from * per..(from + 1) * per].to_vec();
        for m in 0..k {
            t.data_mut()[m * per..(m + 1) * per].copy_from_slice(&src);
        }
    }
}
