//! Weight initialisers with PyTorch's definitions (`torch.nn.init`).
//!
//! Fans follow PyTorch for a weight stored `[out, in]`: `fan_in = in`, `fan_out = out`.

use faer::Mat;
use rand::Rng;

use crate::Tensor;

/// How a layer's weight (and bias) are initialised.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    /// PyTorch's `nn.Linear` default: `kaiming_uniform_(a = √5)` for the weight, i.e.
    /// `U(±1/√fan_in)`, and `U(±1/√fan_in)` for the bias.
    TorchDefault,
    /// `orthogonal_(gain)` for the weight, zero bias (rsl_rl / SB3 style).
    Orthogonal(f32),
    /// `xavier_uniform_(gain)` for the weight, zero bias.
    XavierUniform(f32),
    /// `kaiming_uniform_(a, mode = fan_in, nonlinearity = leaky_relu)` for the weight, zero bias.
    KaimingUniform(f32),
}

impl Init {
    /// A weight `[out, in]` and its bias `[out]`.
    pub fn weight_and_bias(
        self,
        out: usize,
        inp: usize,
        rng: &mut (impl Rng + ?Sized),
    ) -> (Tensor, Tensor) {
        match self {
            Init::TorchDefault => {
                let bound = 1.0 / (inp.max(1) as f32).sqrt();
                (
                    Tensor::uniform([out, inp], -bound, bound, rng),
                    Tensor::uniform([out], -bound, bound, rng),
                )
            }
            Init::Orthogonal(gain) => (orthogonal(out, inp, gain, rng), Tensor::zeros([out])),
            Init::XavierUniform(gain) => {
                (xavier_uniform(out, inp, gain, rng), Tensor::zeros([out]))
            }
            Init::KaimingUniform(a) => (kaiming_uniform(out, inp, a, rng), Tensor::zeros([out])),
        }
    }
}

/// `torch.nn.init.calculate_gain` for the activations we use.
pub fn gain_relu() -> f32 {
    std::f32::consts::SQRT_2
}

/// `kaiming_uniform_(w, a, mode='fan_in', nonlinearity='leaky_relu')`: `U(±gain·√(3/fan_in))` with
/// `gain = √(2 / (1 + a²))`.
pub fn kaiming_uniform(out: usize, inp: usize, a: f32, rng: &mut (impl Rng + ?Sized)) -> Tensor {
    let gain = (2.0 / (1.0 + a * a)).sqrt();
    let bound = gain * (3.0 / inp.max(1) as f32).sqrt();
    Tensor::uniform([out, inp], -bound, bound, rng)
}

/// `xavier_uniform_(w, gain)`: `U(±gain·√(6/(fan_in + fan_out)))`.
pub fn xavier_uniform(out: usize, inp: usize, gain: f32, rng: &mut (impl Rng + ?Sized)) -> Tensor {
    let bound = gain * (6.0 / (inp + out).max(1) as f32).sqrt();
    Tensor::uniform([out, inp], -bound, bound, rng)
}

/// `orthogonal_(w, gain)`: the Q factor of a standard-normal matrix with the signs of R's diagonal,
/// transposed when `out < in`, times `gain`. Rows (or columns, whichever are fewer) are orthonormal.
pub fn orthogonal(out: usize, inp: usize, gain: f32, rng: &mut (impl Rng + ?Sized)) -> Tensor {
    let (r, c) = if out < inp { (inp, out) } else { (out, inp) };
    let a = Tensor::randn([r, c], rng);
    let m = Mat::<f64>::from_fn(r, c, |i, j| a.data()[i * c + j] as f64);
    let qr = m.qr();
    let q = qr.compute_thin_Q();
    let rr = qr.thin_R();
    let mut w = vec![0.0f32; out * inp];
    for i in 0..r {
        for j in 0..c {
            let d = rr[(j, j)];
            let s = if d < 0.0 { -1.0 } else { 1.0 };
            let v = (q[(i, j)] * s) as f32 * gain;
            if out < inp {
                w[j * inp + i] = v; // transpose back to [out, in]
            } else {
                w[i * inp + j] = v;
            }
        }
    }
    Tensor::from_vec(w, [out, inp])
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn orthogonal_rows_or_columns_are_orthonormal_times_gain() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for &(o, i) in &[(8, 5), (5, 8), (6, 6)] {
            let w = orthogonal(o, i, 2.0, &mut rng);
            let (n, by_rows) = if o < i { (o, true) } else { (i, false) };
            for a in 0..n {
                for b in 0..n {
                    let mut s = 0.0f32;
                    for k in 0..(if by_rows { i } else { o }) {
                        let (x, y) = if by_rows {
                            (w.data()[a * i + k], w.data()[b * i + k])
                        } else {
                            (w.data()[k * i + a], w.data()[k * i + b])
                        };
                        s += x * y;
                    }
                    let want = if a == b { 4.0 } else { 0.0 };
                    assert!((s - want).abs() < 1e-4, "{o}x{i}: <{a},{b}> = {s}");
                }
            }
        }
    }

    #[test]
    fn uniform_initialisers_respect_their_bounds() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let w = kaiming_uniform(64, 100, 5f32.sqrt(), &mut rng);
        let bound = 1.0 / 10.0;
        assert!(w.data().iter().all(|x| x.abs() <= bound));
        assert!(w.data().iter().any(|x| x.abs() > 0.9 * bound));
        let w = xavier_uniform(30, 70, 1.0, &mut rng);
        let bound = (6.0f32 / 100.0).sqrt();
        assert!(w.data().iter().all(|x| x.abs() <= bound));
        assert!(w.data().iter().any(|x| x.abs() > 0.9 * bound));
    }
}
