//! Shape bugs panic with a message naming the op and both shapes.

use wary_nn::*;

fn with_graph(f: impl FnOnce(&mut Graph)) {
    let store = ParamStore::new();
    let mut tape = Tape::new();
    let mut g = tape.no_grad(&store);
    f(&mut g);
}

#[test]
#[should_panic(expected = "matmul: inner dimensions differ: [2, 3] (ta=false) x [4, 5] (tb=false)")]
fn matmul_names_both_shapes() {
    with_graph(|g| {
        let a = g.input(&Tensor::zeros([2, 3]));
        let b = g.input(&Tensor::zeros([4, 5]));
        g.matmul(a, b);
    });
}

#[test]
#[should_panic(expected = "add: shapes [2, 3] and [2, 4] do not broadcast")]
fn broadcast_names_both_shapes() {
    with_graph(|g| {
        let a = g.input(&Tensor::zeros([2, 3]));
        let b = g.input(&Tensor::zeros([2, 4]));
        g.add(a, b);
    });
}

#[test]
#[should_panic(expected = "linear: input [2, 7] does not fit weight [3, 5] ([out, in])")]
fn linear_names_both_shapes() {
    with_graph(|g| {
        let x = g.input(&Tensor::zeros([2, 7]));
        let w = g.input(&Tensor::zeros([3, 5]));
        g.linear(x, w, None);
    });
}

#[test]
#[should_panic(expected = "Tensor::from_vec: 5 values for shape [2, 3]")]
fn from_vec_names_the_shape() {
    let _ = Tensor::from_vec(vec![0.0; 5], [2, 3]);
}
