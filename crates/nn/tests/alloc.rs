//! A warm no-grad forward pass at batch 1 performs no heap allocation (counted by dhat's allocator).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_nn::*;

#[global_allocator]
static ALLOC: dhat::Alloc = dhat::Alloc;

#[test]
fn warm_no_grad_forward_allocates_nothing() {
    let _profiler = dhat::Profiler::builder().testing().build();
    let mut r = ChaCha8Rng::seed_from_u64(0);
    let mut store = ParamStore::new();
    let mlp = Mlp::new(
        &mut store,
        "actor",
        &[405, 256, 160, 128, 16],
        Activation::Elu,
        Init::TorchDefault,
        Init::TorchDefault,
        &mut r,
    );
    let cell = GruCell::new(&mut store, "gru", 16, 32, &mut r);
    let ens = EnsembleMlp::new(
        &mut store,
        "ens",
        5,
        &[32, 64, 8],
        Activation::Elu,
        Init::TorchDefault,
        &mut r,
    );
    let drop = Dropout::new(0.1);
    let obs = vec![0.1f32; 405];
    let h = vec![0.0f32; 32];
    let mut tape = Tape::new();
    let mut out = vec![0.0f32; 5 * 8];
    let run = |tape: &mut Tape, r: &mut ChaCha8Rng, out: &mut [f32]| {
        let mut g = tape.no_grad(&store);
        let x = g.input_slice(&obs, [1, 405]);
        let a = mlp.forward(&mut g, x);
        let hv = g.input_slice(&h, [1, 32]);
        let h2 = cell.forward(&mut g, a, hv);
        let y = ens.forward_with(&mut g, h2, |g, _, v| {
            drop.forward(g, v, DropoutMode::Sample, r)
        });
        let c = g.concat(&[y, y]);
        let s = g.slice(c, 0, 8);
        out.copy_from_slice(g.value(s));
    };
    run(&mut tape, &mut r, &mut out);
    run(&mut tape, &mut r, &mut out);
    let before = dhat::HeapStats::get();
    let grows = tape.grow_count();
    for _ in 0..10 {
        run(&mut tape, &mut r, &mut out);
    }
    let after = dhat::HeapStats::get();
    assert_eq!(
        after.total_blocks, before.total_blocks,
        "a warm forward pass allocated"
    );
    assert_eq!(tape.grow_count(), grows);
    assert!(out.iter().all(|v| v.is_finite()));
}
