//! Fixed-size dense layers and MLPs for inference (microflow-style: shapes are const generics
//! and a chain of layers only type-checks when each layer's `IN` is the previous `OUT`).
//!
//! Parameters are laid out, for serialisation and for the host trainer, layer by layer as the
//! weight matrix in row-major order (`OUT` rows of `IN`) followed by the bias.

use nalgebra::{ArrayStorage, SMatrix, SVector};

/// Elementwise activation of a layer's output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Activation {
    /// `y = x`.
    Identity = 0,
    /// `y = max(x, 0)`.
    Relu = 1,
    /// `y = tanh(x)`: [`crate::tanh::tanh`], fdlibm's bits on every target (gene-host's too).
    Tanh = 2,
}

impl Activation {
    /// Apply to one value.
    #[inline]
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Activation::Identity => x,
            Activation::Relu => x.max(0.0),
            Activation::Tanh => crate::tanh::tanh(x),
        }
    }
}

/// A dense layer `y = act(W x + b)` with `W ∈ R^{OUT×IN}`.
#[derive(Debug, Clone, PartialEq)]
pub struct Dense<const IN: usize, const OUT: usize> {
    /// Weights, `OUT × IN`.
    pub weight: SMatrix<f32, OUT, IN>,
    /// Bias, length `OUT`.
    pub bias: SVector<f32, OUT>,
}

impl<const IN: usize, const OUT: usize> Default for Dense<IN, OUT> {
    fn default() -> Self {
        Self::zeros()
    }
}

impl<const IN: usize, const OUT: usize> Dense<IN, OUT> {
    /// Number of parameters (`OUT·IN + OUT`).
    pub const PARAMS: usize = OUT * IN + OUT;

    /// A layer with all parameters zero (`const`, so a model can live in a `static`).
    pub const fn zeros() -> Self {
        Self {
            weight: SMatrix::from_array_storage(ArrayStorage([[0.0; OUT]; IN])),
            bias: SVector::from_array_storage(ArrayStorage([[0.0; OUT]; 1])),
        }
    }

    /// A layer from row-major weights (`weight[o][i]`) and a bias.
    pub fn from_rows(weight: &[[f32; IN]; OUT], bias: &[f32; OUT]) -> Self {
        Self {
            weight: SMatrix::from_fn(|o, i| weight[o][i]),
            bias: SVector::from_column_slice(bias),
        }
    }

    /// `act(W x + b)`.
    #[inline]
    pub fn forward(&self, x: &SVector<f32, IN>, act: Activation) -> SVector<f32, OUT> {
        let mut y = self.bias;
        y.gemv(1.0, &self.weight, x, 1.0);
        y.apply(|v| *v = act.apply(*v));
        y
    }

    /// Visit every parameter in the documented order.
    pub fn for_each_param(&self, f: &mut impl FnMut(f32)) {
        self.for_each_param_embedded(IN, OUT, f);
    }

    /// Visit the parameters of the `real_out × real_in` layer embedded in the top-left corner
    /// of this one (a smaller layer padded with zeros), in the documented order.
    pub fn for_each_param_embedded(
        &self,
        real_in: usize,
        real_out: usize,
        f: &mut impl FnMut(f32),
    ) {
        for o in 0..OUT.min(real_out) {
            for i in 0..IN.min(real_in) {
                f(self.weight[(o, i)]);
            }
        }
        self.bias.iter().take(real_out).for_each(|&b| f(b));
    }

    /// Overwrite every parameter, in the documented order, with values from `next`.
    /// Returns `false` (leaving the layer partly written) when `next` runs dry.
    pub fn set_params(&mut self, next: &mut impl FnMut() -> Option<f32>) -> bool {
        self.set_params_embedded(IN, OUT, next)
    }

    /// Embed a smaller `real_out × real_in` layer, read from `next` in the documented order, in
    /// the top-left corner of this one and zero the rest: the padded layer computes the same
    /// first `real_out` outputs from inputs padded with anything, and zeros after them.
    /// `false` when `next` runs dry or the real layer is larger than this one.
    pub fn set_params_embedded(
        &mut self,
        real_in: usize,
        real_out: usize,
        next: &mut impl FnMut() -> Option<f32>,
    ) -> bool {
        if real_in > IN || real_out > OUT {
            return false;
        }
        for o in 0..OUT {
            for i in 0..IN {
                self.weight[(o, i)] = if o < real_out && i < real_in {
                    match next() {
                        Some(v) => v,
                        None => return false,
                    }
                } else {
                    0.0
                };
            }
        }
        for (o, b) in self.bias.iter_mut().enumerate() {
            *b = if o < real_out {
                match next() {
                    Some(v) => v,
                    None => return false,
                }
            } else {
                0.0
            };
        }
        true
    }
}

/// An MLP `IN → H1 → H2 → OUT` with one activation on both hidden layers and one on the output.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp<const IN: usize, const H1: usize, const H2: usize, const OUT: usize> {
    /// First layer.
    pub l1: Dense<IN, H1>,
    /// Second layer.
    pub l2: Dense<H1, H2>,
    /// Output layer.
    pub l3: Dense<H2, OUT>,
    /// Activation of the two hidden layers.
    pub hidden: Activation,
    /// Activation of the output layer.
    pub output: Activation,
}

impl<const IN: usize, const H1: usize, const H2: usize, const OUT: usize> Mlp<IN, H1, H2, OUT> {
    /// Number of parameters.
    pub const PARAMS: usize =
        Dense::<IN, H1>::PARAMS + Dense::<H1, H2>::PARAMS + Dense::<H2, OUT>::PARAMS;

    /// An MLP with zero parameters and the given activations.
    pub const fn zeros(hidden: Activation, output: Activation) -> Self {
        Self {
            l1: Dense::zeros(),
            l2: Dense::zeros(),
            l3: Dense::zeros(),
            hidden,
            output,
        }
    }

    /// The hidden representation after the two hidden layers.
    #[inline]
    pub fn trunk(&self, x: &SVector<f32, IN>) -> SVector<f32, H2> {
        self.l2
            .forward(&self.l1.forward(x, self.hidden), self.hidden)
    }

    /// The network output.
    #[inline]
    pub fn forward(&self, x: &SVector<f32, IN>) -> SVector<f32, OUT> {
        self.l3.forward(&self.trunk(x), self.output)
    }

    /// Visit every parameter, layer by layer.
    pub fn for_each_param(&self, f: &mut impl FnMut(f32)) {
        self.l1.for_each_param(f);
        self.l2.for_each_param(f);
        self.l3.for_each_param(f);
    }

    /// Overwrite every parameter from `next`; `false` when it runs dry.
    pub fn set_params(&mut self, next: &mut impl FnMut() -> Option<f32>) -> bool {
        self.l1.set_params(next) && self.l2.set_params(next) && self.l3.set_params(next)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dense_matches_hand_computation() {
        // W = [[1, 2], [-3, 0.5], [0, -1]], b = [0.5, 1, -2], x = [2, -1]
        // Wx + b = [1·2 + 2·(-1) + 0.5, -3·2 + 0.5·(-1) + 1, 0 + 1 - 2] = [0.5, -5.5, -1]
        let l =
            Dense::<2, 3>::from_rows(&[[1.0, 2.0], [-3.0, 0.5], [0.0, -1.0]], &[0.5, 1.0, -2.0]);
        let x = SVector::from([2.0, -1.0]);
        assert_eq!(
            l.forward(&x, Activation::Identity).as_slice(),
            &[0.5, -5.5, -1.0]
        );
        assert_eq!(l.forward(&x, Activation::Relu).as_slice(), &[0.5, 0.0, 0.0]);
        let t = l.forward(&x, Activation::Tanh);
        assert!((t[0] - 0.462_117_16).abs() < 1e-6 && (t[2] + 0.761_594_2).abs() < 1e-6);
    }

    #[test]
    fn mlp_matches_hand_computation() {
        // 1 → 2 → 2 → 1, ReLU hidden, identity output.
        // l1: h1 = relu([2x, -x + 1]); l2: h2 = relu([h1a + h1b, h1a - h1b - 1]); y = 3 h2a - h2b + 0.25
        let mlp = Mlp::<1, 2, 2, 1> {
            l1: Dense::from_rows(&[[2.0], [-1.0]], &[0.0, 1.0]),
            l2: Dense::from_rows(&[[1.0, 1.0], [1.0, -1.0]], &[0.0, -1.0]),
            l3: Dense::from_rows(&[[3.0, -1.0]], &[0.25]),
            hidden: Activation::Relu,
            output: Activation::Identity,
        };
        // x = 2: h1 = [4, 0] (−1 clipped), h2 = [4, 3], y = 12 − 3 + 0.25 = 9.25
        assert_eq!(mlp.forward(&SVector::from([2.0])).x, 9.25);
        // x = −1: h1 = [0, 2], h2 = [2, 0] (−3 clipped), y = 6.25
        assert_eq!(mlp.forward(&SVector::from([-1.0])).x, 6.25);
    }

    #[test]
    fn params_round_trip_in_documented_order() {
        let l = Dense::<2, 2>::from_rows(&[[1.0, 2.0], [3.0, 4.0]], &[5.0, 6.0]);
        let mut v = [0.0f32; 6];
        let mut n = 0;
        l.for_each_param(&mut |p| {
            v[n] = p;
            n += 1;
        });
        assert_eq!(v, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let mut m = Dense::<2, 2>::zeros();
        let mut it = v.iter().copied();
        assert!(m.set_params(&mut || it.next()));
        assert_eq!(m, l);
        let mut short = [1.0f32; 5].into_iter();
        assert!(!m.set_params(&mut || short.next()));
    }
}
