//! Batched multilayer perceptrons trained by backpropagation, written by hand over nalgebra.
//!
//! Layout, fixed for every caller: **samples are columns**. A batch of `n` inputs is an
//! `in × n` matrix and the output an `out × n` matrix, so each sample is contiguous in
//! nalgebra's column-major storage and a layer is one gemm, `Z = W·X`.
//!
//! Parameters live in one flat vector in gene-core's order (`gene_core::nn`): layer by layer,
//! the weight matrix row-major (`out` rows of `in`) and then the bias. A row-major `out × in`
//! weight is a column-major `in × out` matrix, so `W`, `Wᵀ` and the gradient `∂L/∂W = Δ·Xᵀ`
//! are all strided views of flat slices. In `f32` on a CPU with AVX2 and FMA, a layer's forward
//! pass, input gradient and weight gradient go to the `nn::small_gemm` kernel, which reads the
//! operands where they lie and gives matrixmultiply's bits; otherwise (`f64`, other CPUs,
//! JVPs, a subset of input rows) every product goes to matrixmultiply's strided gemm
//! (nalgebra's own backend) without a transpose copy. Layers with at most 2 outputs
//! or inputs use hand loops instead, which are faster there. Activations, deltas and tangents
//! live in a [`Workspace`] that grows to the largest batch seen and is then reused without
//! allocating.

use std::any::Any;

use nalgebra::{DMatrixView, DMatrixViewMut, Dyn, Matrix, MatrixView, Storage};
use rand_core::RngCore;

pub use gene_core::Activation;

use super::{NnError, Real, as_f32, as_f32_mut, first_non_finite, small_gemm};

/// A matrix view with run-time row and column strides (used for row-major weights and
/// transposed activations).
pub type StridedView<'a, T> = MatrixView<'a, T, Dyn, Dyn, Dyn, Dyn>;

/// Weight initialisation. Biases start at zero except for [`Init::Torch`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Init {
    /// Glorot/Xavier uniform: `W ~ U(−a, a)`, `a = √(6 / (in + out))`.
    Xavier,
    /// He/Kaiming uniform for ReLU: `W ~ U(−a, a)`, `a = √(6 / in)`.
    He,
    /// He for layers followed by ReLU, Xavier for tanh and identity layers.
    Auto,
    /// PyTorch's `nn.Linear` default: weights and biases `U(−a, a)`, `a = 1/√in`.
    Torch,
}

/// `act(z)` for any scalar. On `f32` every activation matches `gene_core::Activation::apply`
/// bit for bit (ReLU maps NaN to 0 in both; tanh is gene-core's [`super::tanh::tanh`],
/// fdlibm's bits on every host). Other scalars take their own `tanh`.
#[inline(always)]
pub fn activate<T: Real>(act: Activation, z: T) -> T {
    match act {
        Activation::Identity => z,
        Activation::Relu => z.max(T::zero()),
        Activation::Tanh => match as_f32(std::slice::from_ref(&z)) {
            Some(&[v]) => {
                let t = super::tanh::tanh(v);
                // SAFETY: `T` is `f32` (`as_f32` checked the type id).
                unsafe { std::mem::transmute_copy(&t) }
            }
            _ => z.tanh(),
        },
    }
}

/// `act'(z)` expressed through the output `y = act(z)` (all three activations allow it, so the
/// backward pass needs only the stored outputs).
#[inline(always)]
fn derivative_from_output<T: Real>(act: Activation, y: T) -> T {
    match act {
        Activation::Identity => T::one(),
        Activation::Relu => {
            if y > T::zero() {
                T::one()
            } else {
                T::zero()
            }
        }
        Activation::Tanh => T::one() - y * y,
    }
}

/// Multiply `delta` (`fan_out × n`) in place by `act'` evaluated through the outputs `y`, and
/// write the row sums of the result (the bias gradient) into `bias_grad`. One pass, with the
/// activation matched outside the loops and selects instead of branches so that it vectorises.
#[inline]
fn scale_by_derivative_and_sum<T: Real>(
    act: Activation,
    delta: &mut [T],
    y: &[T],
    bias_grad: &mut [T],
) {
    #[inline(always)]
    fn run<T: Real>(delta: &mut [T], y: &[T], bias_grad: &mut [T], f: impl Fn(T, T) -> T) {
        let m = bias_grad.len();
        bias_grad.fill(T::zero());
        for (dcol, ycol) in delta.chunks_exact_mut(m).zip(y.chunks_exact(m)) {
            for i in 0..m {
                let d = f(dcol[i], ycol[i]);
                dcol[i] = d;
                bias_grad[i] += d;
            }
        }
    }
    match act {
        Activation::Identity => run(delta, y, bias_grad, |d, _| d),
        Activation::Relu => run(delta, y, bias_grad, |d, y| {
            if y > T::zero() { d } else { T::zero() }
        }),
        Activation::Tanh => run(delta, y, bias_grad, |d, y| d * (T::one() - y * y)),
    }
}

/// `z ← act(z + b)` per column of `z` (`b.len()` rows), the activation matched outside the loop.
#[inline]
fn add_bias_and_activate<T: Real>(act: Activation, z: &mut [T], b: &[T]) {
    #[inline(always)]
    fn run<T: Real>(z: &mut [T], b: &[T], f: impl Fn(T) -> T) {
        let m = b.len();
        for col in z.chunks_exact_mut(m) {
            for i in 0..m {
                col[i] = f(col[i] + b[i]);
            }
        }
    }
    match act {
        Activation::Identity => run(z, b, |v| v),
        Activation::Relu => run(z, b, |v| if v > T::zero() { v } else { T::zero() }),
        Activation::Tanh => {
            if let Some(z) = as_f32_mut(z) {
                // The bias first, then tanh eight lanes at a time, with the bits of one at a time.
                let b = as_f32(b).unwrap_or(&[]);
                let m = b.len();
                for col in z.chunks_exact_mut(m) {
                    for (v, &bv) in col.iter_mut().zip(b) {
                        *v += bv;
                    }
                }
                super::tanh::tanh_in_place(z);
            } else {
                run(z, b, |v| v.tanh());
            }
        }
    }
}

/// Reusable buffers for one network's forward, backward and JVP passes: the input copy, every
/// layer's output, and two ping-pong buffers each for deltas and tangents. Buffers only grow.
///
/// Keep one workspace per network: a backward pass uses whatever forward pass of a network of
/// the same layer sizes ran last on it (a different shape is caught as
/// [`NnError::NoForwardPass`], a different network of the same shape is not).
#[derive(Debug, Clone, Default)]
pub struct Workspace<T> {
    /// Layer sizes of the network whose forward pass is cached (empty: none yet).
    sizes: Vec<usize>,
    /// Batch size of the cached forward pass.
    batch: usize,
    input: Vec<T>,
    /// `input` holds the cached forward pass's input (false after [`Mlp::predict`], which
    /// reads its input where it lies).
    input_cached: bool,
    outputs: Vec<Vec<T>>,
    delta: [Vec<T>; 2],
    tangent: [Vec<T>; 2],
    /// A transposed weight matrix or gradient for the narrow-input kernels.
    scratch: Vec<T>,
}

fn grow<T: Real>(v: &mut Vec<T>, len: usize) {
    if v.len() < len {
        v.resize(len, T::zero());
    }
}

impl<T: Real> Workspace<T> {
    /// An empty workspace; it sizes itself on first use.
    pub fn new() -> Self {
        Self {
            sizes: Vec::new(),
            batch: 0,
            input: Vec::new(),
            input_cached: false,
            outputs: Vec::new(),
            delta: [Vec::new(), Vec::new()],
            tangent: [Vec::new(), Vec::new()],
            scratch: Vec::new(),
        }
    }

    fn prepare(&mut self, sizes: &[usize], batch: usize) {
        if self.sizes != sizes {
            self.sizes.clear();
            self.sizes.extend_from_slice(sizes);
        }
        self.batch = batch;
        grow(&mut self.input, sizes[0] * batch);
        self.outputs.resize_with(sizes.len() - 1, Vec::new);
        for (out, &size) in self.outputs.iter_mut().zip(&sizes[1..]) {
            grow(out, size * batch);
        }
        let widest = sizes.iter().copied().max().unwrap_or(0) * batch;
        for buf in self.delta.iter_mut().chain(self.tangent.iter_mut()) {
            grow(buf, widest);
        }
    }

    /// The output of the last forward pass as a column-major slice (`out` values per sample).
    pub fn output_slice(&self) -> Option<&[T]> {
        let out = *self.sizes.last()?;
        Some(&self.outputs.last()?[..out * self.batch])
    }

    /// The output of the last forward pass, `out × batch`, if there was one.
    pub fn output(&self) -> Option<DMatrixView<'_, T>> {
        let out = *self.sizes.last()?;
        let layers = self.outputs.len();
        Some(DMatrixView::from_slice(
            &self.outputs[layers - 1][..out * self.batch],
            out,
            self.batch,
        ))
    }
}

/// A read-only strided matrix over a slice: element `(r, c)` is `data[r·rs + c·cs]`.
#[derive(Clone, Copy)]
struct Mat<'a, T> {
    data: &'a [T],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

/// The writable counterpart of [`Mat`].
struct MatMut<'a, T> {
    data: &'a mut [T],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

/// Column-major `rows × cols` (each column, i.e. each sample, contiguous).
#[inline]
fn col_major<T>(data: &[T], rows: usize, cols: usize) -> Mat<'_, T> {
    Mat {
        data,
        rows,
        cols,
        rs: 1,
        cs: rows,
    }
}

#[inline]
fn col_major_mut<T>(data: &mut [T], rows: usize, cols: usize) -> MatMut<'_, T> {
    MatMut {
        data,
        rows,
        cols,
        rs: 1,
        cs: rows,
    }
}

/// Row-major `rows × cols`; a column-major buffer read row-major is its transpose.
#[inline]
fn row_major<T>(data: &[T], rows: usize, cols: usize) -> Mat<'_, T> {
    Mat {
        data,
        rows,
        cols,
        rs: cols,
        cs: 1,
    }
}

#[inline]
fn row_major_mut<T>(data: &mut [T], rows: usize, cols: usize) -> MatMut<'_, T> {
    MatMut {
        data,
        rows,
        cols,
        rs: cols,
        cs: 1,
    }
}

/// Whether every element of a `rows × cols` matrix with strides `rs`, `cs` lies in `len`.
#[inline]
fn fits(len: usize, rows: usize, cols: usize, rs: usize, cs: usize) -> bool {
    rows == 0 || cols == 0 || (rows - 1) * rs + (cols - 1) * cs < len
}

/// `c ← α·a·b + β·c` by matrixmultiply's strided sgemm/dgemm (`c` is not read when `β = 0`).
/// nalgebra's own `gemm` is not used because for a dimension ≤ 5 it falls back to a gemv
/// path that mishandles strided views; matrixmultiply takes any strides at full speed.
#[inline]
fn gemm<T: Real>(c: &mut MatMut<'_, T>, alpha: T, a: Mat<'_, T>, b: Mat<'_, T>, beta: T) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert!(
        b.rows == k && c.rows == m && c.cols == n,
        "gemm: shape mismatch"
    );
    assert!(
        fits(a.data.len(), m, k, a.rs, a.cs)
            && fits(b.data.len(), k, n, b.rs, b.cs)
            && fits(c.data.len(), m, n, c.rs, c.cs),
        "gemm: view out of bounds"
    );
    let any_alpha: &dyn Any = &alpha;
    let any_beta: &dyn Any = &beta;
    if let (Some(&al), Some(&be)) = (
        any_alpha.downcast_ref::<f32>(),
        any_beta.downcast_ref::<f32>(),
    ) {
        // SAFETY: `T` is `f32` (checked by the downcast), every index the kernel touches is
        // inside its slice (asserted above), and `c` is borrowed mutably, so it aliases neither
        // `a` nor `b`.
        unsafe {
            matrixmultiply::sgemm(
                m,
                k,
                n,
                al,
                a.data.as_ptr().cast::<f32>(),
                a.rs as isize,
                a.cs as isize,
                b.data.as_ptr().cast::<f32>(),
                b.rs as isize,
                b.cs as isize,
                be,
                c.data.as_mut_ptr().cast::<f32>(),
                c.rs as isize,
                c.cs as isize,
            );
        }
    } else if let (Some(&al), Some(&be)) = (
        any_alpha.downcast_ref::<f64>(),
        any_beta.downcast_ref::<f64>(),
    ) {
        // SAFETY: as above, with `T` = `f64`.
        unsafe {
            matrixmultiply::dgemm(
                m,
                k,
                n,
                al,
                a.data.as_ptr().cast::<f64>(),
                a.rs as isize,
                a.cs as isize,
                b.data.as_ptr().cast::<f64>(),
                b.rs as isize,
                b.cs as isize,
                be,
                c.data.as_mut_ptr().cast::<f64>(),
                c.rs as isize,
                c.cs as isize,
            );
        }
    } else {
        // Any other `RealField` (SIMD lanes, ...): the plain triple loop.
        for i in 0..m {
            for j in 0..n {
                let mut acc = T::zero();
                for l in 0..k {
                    acc += a.data[i * a.rs + l * a.cs] * b.data[l * b.rs + j * b.cs];
                }
                let ci = &mut c.data[i * c.rs + j * c.cs];
                *ci = if beta == T::zero() {
                    alpha * acc
                } else {
                    alpha * acc + beta * *ci
                };
            }
        }
    }
}

/// Layers with at most this many outputs (forward, `∂L/∂W`) or inputs (`∂L/∂W`, `∂L/∂X`) use
/// hand loops instead of gemm: matrixmultiply pads its micro-tiles, and measured on
/// `32 × 256` batches the hand loops were 1.2–2.5× faster up to 2 and slower from 4 on.
const NARROW: usize = 2;

/// `a · b` over the shorter of the two, with eight partial sums (so that it vectorises without
/// reassociation flags).
#[inline(always)]
pub fn dot<T: Real>(a: &[T], b: &[T]) -> T {
    let mut acc = [T::zero(); 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut sum = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for (x, y) in ra.iter().zip(rb) {
        sum += *x * *y;
    }
    sum
}

/// `Z = W·X` for a narrow layer: row-major `w` (`fan_out × fan_in`), column-major `x` and `z`.
fn forward_narrow<T: Real>(w: &[T], x: &[T], z: &mut [T], fan_in: usize, fan_out: usize) {
    for (xcol, zcol) in x.chunks_exact(fan_in).zip(z.chunks_exact_mut(fan_out)) {
        for (o, zv) in zcol.iter_mut().enumerate() {
            *zv = dot(&w[o * fan_in..(o + 1) * fan_in], xcol);
        }
    }
}

/// `∂L/∂W = Δ·Xᵀ` for a narrow layer as a sum of per-sample outer products (each a
/// contiguous axpy into one weight row).
fn weight_grad_narrow<T: Real>(delta: &[T], x: &[T], gw: &mut [T], fan_in: usize, fan_out: usize) {
    gw.fill(T::zero());
    for (dcol, xcol) in delta.chunks_exact(fan_out).zip(x.chunks_exact(fan_in)) {
        for (o, &d) in dcol.iter().enumerate() {
            let row = &mut gw[o * fan_in..(o + 1) * fan_in];
            for (g, &xv) in row.iter_mut().zip(xcol) {
                *g += d * xv;
            }
        }
    }
}

/// `∂L/∂W = Δ·Xᵀ` for a layer with few inputs: accumulated column-major in `scratch`
/// (per sample and input, one contiguous axpy of `Δ`'s column), then transposed into the
/// row-major `gw`.
fn weight_grad_narrow_in<T: Real>(
    delta: &[T],
    x: &[T],
    gw: &mut [T],
    scratch: &mut [T],
    fan_in: usize,
    fan_out: usize,
) {
    let acc = &mut scratch[..fan_in * fan_out];
    acc.fill(T::zero());
    for (dcol, xcol) in delta.chunks_exact(fan_out).zip(x.chunks_exact(fan_in)) {
        for (col, &xv) in acc.chunks_exact_mut(fan_out).zip(xcol) {
            for (a, &d) in col.iter_mut().zip(dcol) {
                *a += xv * d;
            }
        }
    }
    for (i, col) in acc.chunks_exact(fan_out).enumerate() {
        for (o, &a) in col.iter().enumerate() {
            gw[o * fan_in + i] = a;
        }
    }
}

/// `∂L/∂W = Δ·Xᵀ` into the row-major `gw` (`fan_out × fan_in`), by the kernel that suits the
/// shape.
fn weight_grad<T: Real>(
    scratch: &mut Vec<T>,
    delta: &[T],
    a_in: &[T],
    gw: &mut [T],
    fan_in: usize,
    fan_out: usize,
    n: usize,
) {
    if fan_out <= NARROW {
        if let (true, Some(d), Some(x), Some(g)) = (
            small_gemm::has_avx2(),
            as_f32(delta),
            as_f32(a_in),
            as_f32_mut(gw),
        ) {
            // The same sums, kept in registers instead of in `gw`.
            small_gemm::narrow_weight_grad(d, x, g, (fan_in, fan_out, n));
        } else {
            weight_grad_narrow(delta, a_in, gw, fan_in, fan_out);
        }
    } else if fan_in <= NARROW {
        grow(scratch, fan_in * fan_out);
        weight_grad_narrow_in(delta, a_in, gw, scratch, fan_in, fan_out);
    } else if let (true, Some(d), Some(x), Some(g)) = (
        small_gemm::applies(fan_in, 1),
        as_f32(delta),
        as_f32(a_in),
        as_f32_mut(gw),
    ) {
        // Without packing either operand; matrixmultiply's bits for every batch size.
        small_gemm::weight_grad(d, x, g, (fan_in, fan_out, n));
    } else {
        gemm(
            &mut row_major_mut(gw, fan_out, fan_in),
            T::one(),
            col_major(delta, fan_out, n),
            row_major(a_in, n, fan_in),
            T::zero(),
        );
    }
}

/// The row-major `fan_out × fan_in` weights `w` written column-major into `wt` (`wt[i·fan_out +
/// o] = w[o·fan_in + i]`): each input's weights contiguous. On `f32`, [`small_gemm::transpose`]
/// (8 × 8 AVX2 blocks).
fn transpose_into<T: Real>(w: &[T], wt: &mut [T], fan_in: usize, fan_out: usize) {
    if let (Some(w), Some(wt)) = (as_f32(w), as_f32_mut(wt)) {
        small_gemm::transpose(w, wt, fan_in, fan_out);
        return;
    }
    for o in 0..fan_out {
        for i in 0..fan_in {
            wt[i * fan_out + o] = w[o * fan_in + i];
        }
    }
}

/// `∂L/∂X = Wᵀ·Δ` for a layer with few inputs: each entry is a dot product of a column of `W`
/// (copied contiguous into `scratch`) with a column of `Δ`.
fn input_grad_narrow_in<T: Real>(
    w: &[T],
    delta: &[T],
    dx: &mut [T],
    scratch: &mut [T],
    fan_in: usize,
    fan_out: usize,
) {
    let wt = &mut scratch[..fan_in * fan_out];
    transpose_into(w, wt, fan_in, fan_out);
    for (dcol, xcol) in delta.chunks_exact(fan_out).zip(dx.chunks_exact_mut(fan_in)) {
        for (g, wrow) in xcol.iter_mut().zip(wt.chunks_exact(fan_out)) {
            *g = dot(wrow, dcol);
        }
    }
}

/// A batched MLP: `sizes[0] → sizes[1] → … → sizes[L]` with one activation per layer.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp<T> {
    sizes: Vec<usize>,
    activations: Vec<Activation>,
    /// Flat parameters in gene-core's order.
    params: Vec<T>,
    /// `offsets[l]` is where layer `l`'s weights start; `offsets[L]` is the parameter count.
    offsets: Vec<usize>,
}

fn layer_offsets(sizes: &[usize], activations: &[Activation]) -> Result<Vec<usize>, NnError> {
    if sizes.len() < 2 {
        return Err(NnError::InvalidShape(
            "an MLP needs at least an input and an output size",
        ));
    }
    if sizes.contains(&0) {
        return Err(NnError::InvalidShape("layer sizes must be positive"));
    }
    if activations.len() != sizes.len() - 1 {
        return Err(NnError::DimensionMismatch {
            what: "activations (one per layer)",
            expected: sizes.len() - 1,
            got: activations.len(),
        });
    }
    let mut offsets = Vec::with_capacity(sizes.len());
    let mut total = 0usize;
    offsets.push(0);
    for w in sizes.windows(2) {
        total = w[1]
            .checked_mul(w[0])
            .and_then(|p| p.checked_add(w[1]))
            .and_then(|p| p.checked_add(total))
            .ok_or(NnError::InvalidShape("parameter count overflows usize"))?;
        offsets.push(total);
    }
    Ok(offsets)
}

fn check_batch<T: Real, S: Storage<T, Dyn, Dyn>>(
    what: &'static str,
    m: &Matrix<T, Dyn, Dyn, S>,
    rows: usize,
) -> Result<(), NnError> {
    if m.nrows() != rows {
        return Err(NnError::DimensionMismatch {
            what,
            expected: rows,
            got: m.nrows(),
        });
    }
    if m.ncols() == 0 {
        return Err(NnError::EmptyBatch);
    }
    Ok(())
}

impl<T: Real> Mlp<T> {
    /// A freshly initialised network (biases zero, weights by `init` from `rng`).
    /// Errors: [`NnError::InvalidShape`] for fewer than two sizes or a zero size,
    /// [`NnError::DimensionMismatch`] unless there is one activation per layer.
    pub fn new(
        sizes: &[usize],
        activations: &[Activation],
        init: Init,
        rng: &mut impl RngCore,
    ) -> Result<Self, NnError> {
        let offsets = layer_offsets(sizes, activations)?;
        let mut params = vec![T::zero(); offsets[sizes.len() - 1]];
        for l in 0..sizes.len() - 1 {
            let (fan_in, fan_out) = (sizes[l], sizes[l + 1]);
            let xavier = (6.0 / (fan_in + fan_out) as f64).sqrt();
            let he = (6.0 / fan_in as f64).sqrt();
            let a = match (init, activations[l]) {
                (Init::Xavier, _) => xavier,
                (Init::He, _) | (Init::Auto, Activation::Relu) => he,
                (Init::Auto, _) => xavier,
                (Init::Torch, _) => 1.0 / (fan_in as f64).sqrt(),
            };
            let with_bias = if init == Init::Torch { fan_out } else { 0 };
            let layer = &mut params[offsets[l]..offsets[l] + fan_in * fan_out + with_bias];
            for p in layer {
                *p = nalgebra::convert(a * (2.0 * gene_core::rng::unit_f64(rng) - 1.0));
            }
        }
        Ok(Self {
            sizes: sizes.to_vec(),
            activations: activations.to_vec(),
            params,
            offsets,
        })
    }

    /// A network with the given flat parameters (gene-core order).
    /// Errors: as [`Mlp::new`], plus [`NnError::DimensionMismatch`] for a wrong parameter count
    /// and [`NnError::NonFinite`] for a NaN or infinite parameter.
    pub fn from_params(
        sizes: &[usize],
        activations: &[Activation],
        params: Vec<T>,
    ) -> Result<Self, NnError> {
        let offsets = layer_offsets(sizes, activations)?;
        let expected = offsets[sizes.len() - 1];
        if params.len() != expected {
            return Err(NnError::DimensionMismatch {
                what: "parameters",
                expected,
                got: params.len(),
            });
        }
        if let Some(index) = first_non_finite(&params) {
            return Err(NnError::NonFinite {
                what: "parameter",
                index,
            });
        }
        Ok(Self {
            sizes: sizes.to_vec(),
            activations: activations.to_vec(),
            params,
            offsets,
        })
    }

    /// Layer sizes, input first.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// One activation per layer.
    pub fn activations(&self) -> &[Activation] {
        &self.activations
    }

    /// Number of layers (weight matrices).
    pub fn num_layers(&self) -> usize {
        self.sizes.len() - 1
    }

    /// Input dimension.
    pub fn input_dim(&self) -> usize {
        self.sizes[0]
    }

    /// Output dimension.
    pub fn output_dim(&self) -> usize {
        self.sizes[self.sizes.len() - 1]
    }

    /// Total number of parameters.
    pub fn num_params(&self) -> usize {
        self.params.len()
    }

    /// The flat parameter vector (gene-core order: per layer row-major weights, then bias).
    pub fn params(&self) -> &[T] {
        &self.params
    }

    /// Mutable flat parameters, for optimisers. Writing NaN here is the caller's business.
    pub fn params_mut(&mut self) -> &mut [T] {
        &mut self.params
    }

    /// Overwrite all parameters from a flat vector. Errors on a wrong length or non-finite
    /// value; the network is unchanged on error.
    pub fn set_params(&mut self, params: &[T]) -> Result<(), NnError> {
        if params.len() != self.params.len() {
            return Err(NnError::DimensionMismatch {
                what: "parameters",
                expected: self.params.len(),
                got: params.len(),
            });
        }
        if let Some(index) = first_non_finite(params) {
            return Err(NnError::NonFinite {
                what: "parameter",
                index,
            });
        }
        self.params.copy_from_slice(params);
        Ok(())
    }

    /// The flat range of layer `l`'s parameters (weights then bias); `None` past the last
    /// layer.
    pub fn layer_range(&self, l: usize) -> Option<std::ops::Range<usize>> {
        Some(self.offsets[l]..*self.offsets.get(l + 1)?)
    }

    /// Layer `l`'s weights as an `out × in` view and its bias; `None` past the last layer.
    pub fn layer(&self, l: usize) -> Option<(StridedView<'_, T>, &[T])> {
        let p = &self.params[self.layer_range(l)?];
        let (fan_in, fan_out) = (self.sizes[l], self.sizes[l + 1]);
        let (w, b) = p.split_at(fan_in * fan_out);
        Some((
            StridedView::from_slice_with_strides(w, fan_out, fan_in, fan_in, 1),
            b,
        ))
    }

    /// Layer `l`'s weights as a row-major `out × in` matrix over the flat parameters.
    fn weight(&self, l: usize) -> Mat<'_, T> {
        let (fan_in, fan_out) = (self.sizes[l], self.sizes[l + 1]);
        row_major(&self.params[self.offsets[l]..], fan_out, fan_in)
    }

    fn bias(&self, l: usize) -> &[T] {
        let start = self.offsets[l] + self.sizes[l] * self.sizes[l + 1];
        &self.params[start..self.offsets[l + 1]]
    }

    /// Forward pass on a batch (`in × n`, samples are columns). Caches every layer's output in
    /// `ws` for [`Mlp::backward`] and returns the output, `out × n`.
    /// Errors: [`NnError::DimensionMismatch`] for a wrong row count, [`NnError::EmptyBatch`].
    pub fn forward<'w, S: Storage<T, Dyn, Dyn>>(
        &self,
        x: &Matrix<T, Dyn, Dyn, S>,
        ws: &'w mut Workspace<T>,
    ) -> Result<DMatrixView<'w, T>, NnError> {
        check_batch("input rows", x, self.input_dim())?;
        let (fan_in, n) = (self.input_dim(), x.ncols());
        self.forward_with(n, ws, |input| {
            DMatrixViewMut::from_slice(input, fan_in, n).copy_from(x);
        })
    }

    /// [`Mlp::forward`] on a batch of `n` samples that `fill` writes straight into the
    /// workspace's input buffer (`in × n`, column-major), so that a caller that builds its
    /// input saves a copy of it.
    /// Errors: [`NnError::EmptyBatch`] for `n = 0`.
    pub fn forward_with<'w>(
        &self,
        n: usize,
        ws: &'w mut Workspace<T>,
        fill: impl FnOnce(&mut [T]),
    ) -> Result<DMatrixView<'w, T>, NnError> {
        if n == 0 {
            return Err(NnError::EmptyBatch);
        }
        ws.prepare(&self.sizes, n);
        fill(&mut ws.input[..self.sizes[0] * n]);
        ws.input_cached = true;
        Ok(self.layers(n, ws, None))
    }

    /// [`Mlp::forward`] that reads `x` where it lies instead of copying it into `ws`, for a
    /// pass that no weight gradient follows (a target network's). The workspace keeps every
    /// layer's output, so [`Mlp::input_grad`] may follow, but not the input:
    /// [`Mlp::backward`] then fails with [`NnError::NoInputCached`]. The same bits as
    /// [`Mlp::forward`].
    /// Errors: [`NnError::DimensionMismatch`] for a wrong row count, [`NnError::EmptyBatch`].
    pub fn predict<'w>(
        &self,
        x: &nalgebra::DMatrix<T>,
        ws: &'w mut Workspace<T>,
    ) -> Result<DMatrixView<'w, T>, NnError> {
        check_batch("input rows", x, self.input_dim())?;
        let n = x.ncols();
        if n == 0 {
            return Err(NnError::EmptyBatch);
        }
        ws.prepare(&self.sizes, n);
        ws.input_cached = false;
        Ok(self.layers(n, ws, Some(x.as_slice())))
    }

    /// A forward pass on the input that the last [`Mlp::forward`] (or `forward_with`) on `ws`
    /// left there (from this network or one of its shape, such as its target), after `edit`
    /// changes it in place (`in × n`, column-major), so that
    /// a caller whose next input differs from the last in a few rows (MADDPG's actor step:
    /// the critic's input with one agent's actions replaced) copies only those.
    /// Errors: [`NnError::NoForwardPass`] unless `ws` holds a cached input of this shape (a
    /// [`Mlp::predict`] since the last forward leaves none).
    pub fn forward_edited<'w>(
        &self,
        ws: &'w mut Workspace<T>,
        edit: impl FnOnce(&mut [T]),
    ) -> Result<DMatrixView<'w, T>, NnError> {
        if ws.sizes != self.sizes || ws.batch == 0 || !ws.input_cached {
            return Err(NnError::NoForwardPass);
        }
        let n = ws.batch;
        edit(&mut ws.input[..self.sizes[0] * n]);
        Ok(self.layers(n, ws, None))
    }

    /// Every layer of a forward pass on `n` samples: the input is `input`, or the
    /// workspace's when `None`.
    fn layers<'w>(
        &self,
        n: usize,
        ws: &'w mut Workspace<T>,
        input: Option<&[T]>,
    ) -> DMatrixView<'w, T> {
        for l in 0..self.num_layers() {
            let (fan_in, fan_out) = (self.sizes[l], self.sizes[l + 1]);
            let (done, rest) = ws.outputs.split_at_mut(l);
            let a_in = match (l, input) {
                (0, Some(x)) => &x[..fan_in * n],
                (0, None) => &ws.input[..fan_in * n],
                _ => &done[l - 1][..fan_in * n],
            };
            let out = &mut rest[0][..fan_out * n];
            let w = &self.params[self.offsets[l]..self.offsets[l] + fan_in * fan_out];
            let (act, bias) = (self.activations[l], self.bias(l));
            if fan_out <= NARROW {
                if let (true, Some(wf), Some(x), Some(z)) = (
                    small_gemm::has_avx2(),
                    as_f32(w),
                    as_f32(a_in),
                    as_f32_mut(out),
                ) {
                    // Eight entries' sums side by side, the bits of `forward_narrow`.
                    small_gemm::narrow(wf, x, z, (fan_in, fan_out, n));
                } else {
                    forward_narrow(w, a_in, out, fan_in, fan_out);
                }
                add_bias_and_activate(act, out, bias);
            } else if let (true, Some(x), Some(b), Some(z)) = (
                small_gemm::applies(fan_out, fan_in),
                as_f32(a_in),
                as_f32(bias),
                as_f32_mut(out),
            ) {
                // `W` column-major in the scratch, then one pass with bias and ReLU fused.
                grow(&mut ws.scratch, fan_in * fan_out);
                let wt = &mut ws.scratch[..fan_in * fan_out];
                transpose_into(w, wt, fan_in, fan_out);
                let fused = matches!(act, Activation::Identity | Activation::Relu);
                let wt = as_f32(wt).unwrap_or(&[]);
                small_gemm::product(wt, x, z, (fan_out, fan_in, n), fused.then_some((b, act)));
                if !fused {
                    add_bias_and_activate(act, out, bias);
                }
            } else {
                gemm(
                    &mut col_major_mut(out, fan_out, n),
                    T::one(),
                    self.weight(l),
                    col_major(a_in, fan_in, n),
                    T::zero(),
                );
                add_bias_and_activate(act, out, bias);
            }
        }
        let out = self.output_dim();
        DMatrixView::from_slice(&ws.outputs[self.num_layers() - 1][..out * n], out, n)
    }

    fn check_cache<S: Storage<T, Dyn, Dyn>>(
        &self,
        ws: &Workspace<T>,
        d_output: &Matrix<T, Dyn, Dyn, S>,
        grad: &[T],
    ) -> Result<(), NnError> {
        if ws.sizes != self.sizes || ws.batch == 0 {
            return Err(NnError::NoForwardPass);
        }
        check_batch("output-gradient rows", d_output, self.output_dim())?;
        if d_output.ncols() != ws.batch {
            return Err(NnError::DimensionMismatch {
                what: "output-gradient columns (batch of the forward pass)",
                expected: ws.batch,
                got: d_output.ncols(),
            });
        }
        if grad.len() != self.num_params() {
            return Err(NnError::DimensionMismatch {
                what: "gradient length",
                expected: self.num_params(),
                got: grad.len(),
            });
        }
        Ok(())
    }

    /// Backward pass through the batch cached by the last [`Mlp::forward`] on `ws`: given
    /// `∂L/∂Y` (`out × n`), writes `∂L/∂θ` (summed over the batch, gene-core order) into
    /// `grad`, overwriting it. The cache stays valid for further backward passes.
    /// Errors: [`NnError::NoForwardPass`], [`NnError::DimensionMismatch`].
    pub fn backward<S: Storage<T, Dyn, Dyn>>(
        &self,
        ws: &mut Workspace<T>,
        d_output: &Matrix<T, Dyn, Dyn, S>,
        grad: &mut [T],
    ) -> Result<(), NnError> {
        self.backward_impl(ws, d_output, grad, None, true)
            .map(|_| ())
    }

    /// [`Mlp::backward`] that also returns `∂L/∂X` (`in × n`), e.g. `∂Q/∂a` for MADDPG.
    pub fn backward_with_input_grad<'w, S: Storage<T, Dyn, Dyn>>(
        &self,
        ws: &'w mut Workspace<T>,
        d_output: &Matrix<T, Dyn, Dyn, S>,
        grad: &mut [T],
    ) -> Result<DMatrixView<'w, T>, NnError> {
        let buf = self.backward_impl(ws, d_output, grad, Some(0..self.input_dim()), true)?;
        Ok(self.input_grad_view(ws, buf, self.input_dim()))
    }

    /// `∂L/∂X` (`in × n`) alone: [`Mlp::backward_with_input_grad`] without the weight
    /// gradients, about half the work (MADDPG's actor step needs only `∂Q/∂a`). `grad` is
    /// scratch of [`Mlp::num_params`] values; what it holds afterwards is unspecified. The
    /// input gradient is bit-identical to [`Mlp::backward_with_input_grad`]'s.
    pub fn input_grad<'w, S: Storage<T, Dyn, Dyn>>(
        &self,
        ws: &'w mut Workspace<T>,
        d_output: &Matrix<T, Dyn, Dyn, S>,
        grad: &mut [T],
    ) -> Result<DMatrixView<'w, T>, NnError> {
        let buf = self.backward_impl(ws, d_output, grad, Some(0..self.input_dim()), false)?;
        Ok(self.input_grad_view(ws, buf, self.input_dim()))
    }

    /// The input rows `rows` of [`Mlp::input_grad`] (`rows.len() × n`), bit-identical to them;
    /// the first layer computes only those rows (MADDPG's actor step needs `∂Q/∂a_i`, 2 of the
    /// critic's 48 inputs). Errors: as [`Mlp::input_grad`], and
    /// [`NnError::DimensionMismatch`] for an empty range or one past the input.
    pub fn input_grad_rows<'w, S: Storage<T, Dyn, Dyn>>(
        &self,
        ws: &'w mut Workspace<T>,
        d_output: &Matrix<T, Dyn, Dyn, S>,
        rows: std::ops::Range<usize>,
        grad: &mut [T],
    ) -> Result<DMatrixView<'w, T>, NnError> {
        if rows.is_empty() || rows.end > self.input_dim() {
            return Err(NnError::DimensionMismatch {
                what: "end of the input-gradient rows (non-empty, within the input)",
                expected: self.input_dim(),
                got: rows.end,
            });
        }
        let len = rows.len();
        let buf = self.backward_impl(ws, d_output, grad, Some(rows), false)?;
        Ok(self.input_grad_view(ws, buf, len))
    }

    fn input_grad_view<'w>(
        &self,
        ws: &'w Workspace<T>,
        buf: usize,
        rows: usize,
    ) -> DMatrixView<'w, T> {
        let n = ws.batch;
        DMatrixView::from_slice(&ws.delta[buf][..rows * n], rows, n)
    }

    /// Returns the delta buffer that holds the `input_rows` of `∂L/∂X` (`len × n`, contiguous)
    /// when they are given; skips the weight gradients unless `want_weights`.
    fn backward_impl<S: Storage<T, Dyn, Dyn>>(
        &self,
        ws: &mut Workspace<T>,
        d_output: &Matrix<T, Dyn, Dyn, S>,
        grad: &mut [T],
        input_rows: Option<std::ops::Range<usize>>,
        want_weights: bool,
    ) -> Result<usize, NnError> {
        self.check_cache(ws, d_output, grad)?;
        if want_weights && !ws.input_cached {
            return Err(NnError::NoInputCached);
        }
        let n = ws.batch;
        let out = self.output_dim();
        DMatrixViewMut::from_slice(&mut ws.delta[0][..out * n], out, n).copy_from(d_output);
        let mut cur = 0;
        // Set when the layer above already scaled this layer's delta by the derivative and
        // summed its bias gradient, fused into its input-gradient product.
        let mut scaled = false;
        for l in (0..self.num_layers()).rev() {
            let (fan_in, fan_out) = (self.sizes[l], self.sizes[l + 1]);
            let [d0, d1] = &mut ws.delta;
            let (delta, next) = if cur == 0 { (d0, d1) } else { (d1, d0) };
            let delta = &mut delta[..fan_out * n];
            let (below, here) = grad.split_at_mut(self.offsets[l]);
            let (gw, gb) =
                here[..self.offsets[l + 1] - self.offsets[l]].split_at_mut(fan_in * fan_out);
            if !std::mem::take(&mut scaled) {
                scale_by_derivative_and_sum(
                    self.activations[l],
                    delta,
                    &ws.outputs[l][..fan_out * n],
                    gb,
                );
            }
            let a_in = if l == 0 {
                &ws.input[..fan_in * n]
            } else {
                &ws.outputs[l - 1][..fan_in * n]
            };
            // ∂L/∂W = Δ·Xᵀ; Xᵀ is the activation buffer read row-major.
            if want_weights {
                weight_grad(&mut ws.scratch, delta, a_in, gw, fan_in, fan_out, n);
            }
            // Rows of ∂L/∂X wanted from this layer: all of them below the first layer.
            let rows = if l > 0 {
                Some(0..fan_in)
            } else {
                input_rows.clone()
            };
            if let Some(rows) = rows {
                // ∂L/∂X = Wᵀ·Δ; the row-major `out × in` weights are a column-major `in × out`.
                let w = &self.params[self.offsets[l]..self.offsets[l] + fan_in * fan_out];
                let len = rows.len();
                if fan_in <= NARROW {
                    let dx = &mut next[..fan_in * n];
                    grow(&mut ws.scratch, fan_in * fan_out);
                    input_grad_narrow_in(w, delta, dx, &mut ws.scratch, fan_in, fan_out);
                    if len < fan_in {
                        // Keep the wanted rows, packed; each lands at or before where it was.
                        for j in 0..n {
                            for r in 0..len {
                                dx[j * len + r] = dx[j * fan_in + rows.start + r];
                            }
                        }
                    }
                } else if let (true, true, Some(wt), Some(d), Some(dx)) = (
                    len == fan_in,
                    small_gemm::applies(fan_in, fan_out),
                    as_f32(w),
                    as_f32(delta),
                    as_f32_mut(&mut next[..fan_in * n]),
                ) {
                    // The row-major `W` is `Wᵀ` column-major already.
                    // The layer below's outputs and bias gradient, when its derivative and
                    // bias sums can join this product (ReLU or identity, `f32`).
                    let fusable = match l.checked_sub(1).map(|b| self.activations[b]) {
                        Some(act @ (Activation::Relu | Activation::Identity)) => {
                            as_f32(&ws.outputs[l - 1][..fan_in * n])
                                .zip(as_f32_mut(&mut below[self.offsets[l] - fan_in..]))
                                .map(|(y, gb)| (y, gb, act == Activation::Relu))
                        }
                        _ => None,
                    };
                    if let Some((y, gb_below, relu)) = fusable {
                        // The bits of `scale_by_derivative_and_sum` after the product, in the
                        // same pass.
                        small_gemm::input_grad_backprop(
                            wt,
                            d,
                            dx,
                            (fan_in, fan_out, n),
                            y,
                            relu,
                            gb_below,
                        );
                        scaled = true;
                    } else {
                        small_gemm::product(wt, d, dx, (fan_in, fan_out, n), None);
                    }
                } else if let (true, Some(d), Some(dx)) = (
                    small_gemm::applies(len, fan_out),
                    as_f32(delta),
                    as_f32_mut(&mut next[..len * n]),
                ) {
                    // Rows `rows` of `Wᵀ` alone (MADDPG's `∂Q/∂a`: a few rows of a wide
                    // input), packed column-major `len × fan_out`: each entry is the same
                    // FMA chain along `k` as in the full product, so the bits match.
                    grow(&mut ws.scratch, len * fan_out);
                    let packed = &mut ws.scratch[..len * fan_out];
                    for (o, col) in packed.chunks_exact_mut(len).enumerate() {
                        col.copy_from_slice(&w[o * fan_in + rows.start..][..len]);
                    }
                    let packed = as_f32(packed).unwrap_or(&[]);
                    small_gemm::product(packed, d, dx, (len, fan_out, n), None);
                } else {
                    // Rows `rows` of `Wᵀ` alone: each entry is the same gemm sum as in the full
                    // product (matrixmultiply adds along `k` alike for every row), so the bits
                    // match.
                    let wt = Mat {
                        data: &w[rows.start..],
                        rows: len,
                        cols: fan_out,
                        rs: 1,
                        cs: fan_in,
                    };
                    gemm(
                        &mut col_major_mut(&mut next[..len * n], len, n),
                        T::one(),
                        wt,
                        col_major(delta, fan_out, n),
                        T::zero(),
                    );
                }
                cur = 1 - cur;
            }
        }
        Ok(cur)
    }

    /// Forward-mode Jacobian-vector product with respect to the parameters: for a direction
    /// `v` in parameter space (gene-core order), returns `(∂Y/∂θ)·v` (`out × n`), the
    /// directional derivative of the batch output. Also leaves the forward cache in `ws`, so
    /// a following [`Mlp::backward`] gives the vector-Jacobian product at the same point (TRPO's
    /// Fisher-vector product is `Jᵀ M J v`).
    pub fn jvp<'w, S: Storage<T, Dyn, Dyn>>(
        &self,
        x: &Matrix<T, Dyn, Dyn, S>,
        direction: &[T],
        ws: &'w mut Workspace<T>,
    ) -> Result<DMatrixView<'w, T>, NnError> {
        if direction.len() != self.num_params() {
            return Err(NnError::DimensionMismatch {
                what: "JVP direction length",
                expected: self.num_params(),
                got: direction.len(),
            });
        }
        self.forward(x, ws)?;
        let n = ws.batch;
        let mut cur = 0;
        for l in 0..self.num_layers() {
            let (fan_in, fan_out) = (self.sizes[l], self.sizes[l + 1]);
            let [t0, t1] = &mut ws.tangent;
            let (prev, next) = if cur == 0 { (t0, t1) } else { (t1, t0) };
            let next = &mut next[..fan_out * n];
            let a_in = if l == 0 {
                &ws.input[..fan_in * n]
            } else {
                &ws.outputs[l - 1][..fan_in * n]
            };
            let v = &direction[self.offsets[l]..self.offsets[l + 1]];
            let (vw, vb) = v.split_at(fan_in * fan_out);
            let mut dz = col_major_mut(next, fan_out, n);
            // dZ = dW·X + W·dX (+ db below); the input's tangent is zero.
            gemm(
                &mut dz,
                T::one(),
                row_major(vw, fan_out, fan_in),
                col_major(a_in, fan_in, n),
                T::zero(),
            );
            if l > 0 {
                gemm(
                    &mut dz,
                    T::one(),
                    self.weight(l),
                    col_major(&prev[..fan_in * n], fan_in, n),
                    T::one(),
                );
            }
            let act = self.activations[l];
            let y = &ws.outputs[l][..fan_out * n];
            for (col, ycol) in next.chunks_exact_mut(fan_out).zip(y.chunks_exact(fan_out)) {
                for ((t, &b), &y) in col.iter_mut().zip(vb).zip(ycol) {
                    *t = (*t + b) * derivative_from_output(act, y);
                }
            }
            cur = 1 - cur;
        }
        let out = self.output_dim();
        Ok(DMatrixView::from_slice(&ws.tangent[cur][..out * n], out, n))
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::DMatrix;
    use rand_pcg::Pcg64Mcg;

    use super::*;
    use crate::nn::{Adam, AdamConfig, standard_normal};

    fn random_matrix(rows: usize, cols: usize, rng: &mut Pcg64Mcg) -> DMatrix<f64> {
        DMatrix::from_fn(rows, cols, |_, _| standard_normal(rng))
    }

    /// `L = Σ c ⊙ Y`, so `∂L/∂Y = c`.
    fn weighted_sum(net: &Mlp<f64>, x: &DMatrix<f64>, c: &DMatrix<f64>) -> f64 {
        let mut ws = Workspace::new();
        net.forward(x, &mut ws).unwrap().component_mul(c).sum()
    }

    /// Narrow layers (≤ 2 outputs or inputs: hand kernels) and wide ones (gemm).
    const SHAPES: &[&[usize]] = &[
        &[3, 5, 4, 2],
        &[1, 7, 1],
        &[4, 3, 3, 3, 2],
        &[2, 6],
        &[3, 12, 10, 9],
        &[11, 2, 13],
    ];
    const ACTS: &[Activation] = &[Activation::Relu, Activation::Tanh, Activation::Identity];

    /// Every shape with every activation on all layers, plus a mixed stack. Parameters get
    /// noise on top of the init so that biases are non-zero: with zero biases a ReLU unit whose
    /// inputs are all zero sits exactly on its kink, where no derivative exists.
    fn nets(rng: &mut Pcg64Mcg) -> Vec<Mlp<f64>> {
        let mut nets = Vec::new();
        for sizes in SHAPES {
            let mixed: Vec<_> = (0..sizes.len() - 1).map(|l| ACTS[l % 3]).collect();
            let stacks = ACTS.iter().map(|&act| vec![act; sizes.len() - 1]);
            for (i, acts) in stacks.chain([mixed]).enumerate() {
                let init = if i % 2 == 0 { Init::Xavier } else { Init::He };
                let mut net = Mlp::new(sizes, &acts, init, rng).unwrap();
                for p in net.params_mut().iter_mut() {
                    *p += 0.1 * standard_normal(rng);
                }
                nets.push(net);
            }
        }
        nets
    }

    #[test]
    fn input_grad_alone_is_bit_identical_to_the_full_backward() {
        let mut rng = Pcg64Mcg::new(11);
        for net in nets(&mut rng) {
            let n = 7;
            let x = random_matrix(net.input_dim(), n, &mut rng);
            let c = random_matrix(net.output_dim(), n, &mut rng);
            let mut ws = Workspace::new();
            net.forward(&x, &mut ws).unwrap();
            let mut grad = vec![0.0; net.num_params()];
            let full = net
                .backward_with_input_grad(&mut ws, &c, &mut grad)
                .unwrap()
                .clone_owned();
            let alone = net
                .input_grad(&mut ws, &c, &mut grad)
                .unwrap()
                .clone_owned();
            let bits = |m: &DMatrix<f64>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&full), bits(&alone), "{:?}", net.sizes());
            let d = net.input_dim();
            for rows in [0..1, d - 1..d, d / 2..d, 0..d] {
                let part = net
                    .input_grad_rows(&mut ws, &c, rows.clone(), &mut grad)
                    .unwrap()
                    .clone_owned();
                let want = full.rows(rows.start, rows.len()).clone_owned();
                assert_eq!(bits(&want), bits(&part), "{:?} {rows:?}", net.sizes());
            }
            assert!(net.input_grad_rows(&mut ws, &c, 0..0, &mut grad).is_err());
            assert!(
                net.input_grad_rows(&mut ws, &c, 0..d + 1, &mut grad)
                    .is_err()
            );
        }
    }

    /// MADDPG's case in `f32`, through sgemm: rows of a 48-input critic's input gradient.
    #[test]
    fn input_grad_rows_of_a_wide_f32_net_are_bit_identical_to_the_full_one() {
        let mut rng = Pcg64Mcg::new(12);
        let acts = [Activation::Relu, Activation::Relu, Activation::Identity];
        let net = Mlp::<f32>::new(&[48, 64, 64, 1], &acts, Init::Xavier, &mut rng).unwrap();
        let n = 300;
        let x = random_matrix(48, n, &mut rng).map(|v| v as f32);
        let c = random_matrix(1, n, &mut rng).map(|v| v as f32);
        let mut ws = Workspace::new();
        net.forward(&x, &mut ws).unwrap();
        let mut grad = vec![0.0f32; net.num_params()];
        let full = net
            .input_grad(&mut ws, &c, &mut grad)
            .unwrap()
            .clone_owned();
        let bits = |m: &DMatrix<f32>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        for rows in [42..44, 46..48, 0..2, 5..29] {
            let part = net
                .input_grad_rows(&mut ws, &c, rows.clone(), &mut grad)
                .unwrap()
                .clone_owned();
            let want = full.rows(rows.start, rows.len()).clone_owned();
            assert_eq!(bits(&want), bits(&part), "{rows:?}");
        }
    }

    #[test]
    fn backward_matches_central_differences_for_params_and_inputs() {
        let mut rng = Pcg64Mcg::new(7);
        let h = 1e-6;
        for net in nets(&mut rng) {
            let n = 5;
            let x = random_matrix(net.input_dim(), n, &mut rng);
            let c = random_matrix(net.output_dim(), n, &mut rng);
            let mut ws = Workspace::new();
            net.forward(&x, &mut ws).unwrap();
            let mut grad = vec![0.0; net.num_params()];
            let dx = net
                .backward_with_input_grad(&mut ws, &c, &mut grad)
                .unwrap()
                .clone_owned();
            let mut probe = net.clone();
            for (i, &g) in grad.iter().enumerate() {
                let p = net.params()[i];
                probe.params_mut()[i] = p + h;
                let up = weighted_sum(&probe, &x, &c);
                probe.params_mut()[i] = p - h;
                let down = weighted_sum(&probe, &x, &c);
                probe.params_mut()[i] = p;
                let fd = (up - down) / (2.0 * h);
                assert!(
                    (fd - g).abs() < 1e-6 * (1.0 + fd.abs()),
                    "{:?} {:?} param {i}: fd {fd} vs backprop {g}",
                    net.sizes(),
                    net.activations(),
                );
            }
            for i in 0..x.len() {
                let mut xp = x.clone();
                xp[i] += h;
                let up = weighted_sum(&net, &xp, &c);
                xp[i] -= 2.0 * h;
                let down = weighted_sum(&net, &xp, &c);
                let fd = (up - down) / (2.0 * h);
                assert!(
                    (fd - dx[i]).abs() < 1e-6 * (1.0 + fd.abs()),
                    "{:?} {:?} input {i}: fd {fd} vs backprop {}",
                    net.sizes(),
                    net.activations(),
                    dx[i]
                );
            }
            // Plain backward gives the same parameter gradient.
            let mut again = vec![f64::NAN; net.num_params()];
            net.backward(&mut ws, &c, &mut again).unwrap();
            assert_eq!(again, grad);
        }
    }

    #[test]
    fn jvp_matches_central_differences() {
        let mut rng = Pcg64Mcg::new(11);
        let h = 1e-6;
        for net in nets(&mut rng) {
            let n = 4;
            let x = random_matrix(net.input_dim(), n, &mut rng);
            let v: Vec<f64> = (0..net.num_params())
                .map(|_| standard_normal(&mut rng))
                .collect();
            let mut ws = Workspace::new();
            let jv = net.jvp(&x, &v, &mut ws).unwrap().clone_owned();
            let shifted = |s: f64| {
                let p: Vec<f64> = net
                    .params()
                    .iter()
                    .zip(&v)
                    .map(|(p, v)| p + s * v)
                    .collect();
                let m = Mlp::from_params(net.sizes(), net.activations(), p).unwrap();
                let mut ws = Workspace::new();
                m.forward(&x, &mut ws).unwrap().clone_owned()
            };
            let fd = (shifted(h) - shifted(-h)) / (2.0 * h);
            for (a, b) in fd.iter().zip(jv.iter()) {
                assert!(
                    (a - b).abs() < 1e-6 * (1.0 + a.abs()),
                    "{:?} {:?}: fd {a} vs jvp {b}",
                    net.sizes(),
                    net.activations()
                );
            }
            // The forward cache left by jvp is the forward pass at θ.
            assert_eq!(ws.output().unwrap().clone_owned(), shifted(0.0));
        }
    }

    #[test]
    fn workspace_reuse_across_batch_sizes_gives_the_same_results() {
        let mut rng = Pcg64Mcg::new(3);
        let net =
            Mlp::<f64>::new(&[3, 8, 2], &[Activation::Tanh; 2], Init::Auto, &mut rng).unwrap();
        let big = random_matrix(3, 9, &mut rng);
        let small = big.columns(0, 2).clone_owned();
        let mut fresh = Workspace::new();
        let expected = net.forward(&small, &mut fresh).unwrap().clone_owned();
        let mut ws = Workspace::new();
        net.forward(&big, &mut ws).unwrap();
        assert_eq!(
            net.forward(&small, &mut ws).unwrap().clone_owned(),
            expected
        );
        // Each column is computed independently of the others.
        let full = net.forward(&big, &mut ws).unwrap().clone_owned();
        assert_eq!(full.columns(0, 2).clone_owned(), expected);
    }

    #[test]
    fn warm_workspace_is_reused_without_reallocating() {
        let mut rng = Pcg64Mcg::new(31);
        let acts = [Activation::Relu, Activation::Tanh, Activation::Identity];
        let net = Mlp::<f32>::new(&[2, 16, 16, 1], &acts, Init::Auto, &mut rng).unwrap();
        let (big, small) = (DMatrix::<f32>::zeros(2, 64), DMatrix::<f32>::zeros(2, 7));
        let mut grad = vec![0.0; net.num_params()];
        let mut ws = Workspace::new();
        net.forward(&big, &mut ws).unwrap();
        net.backward_with_input_grad(&mut ws, &DMatrix::zeros(1, 64), &mut grad)
            .unwrap();
        net.jvp(&big, &grad, &mut ws).unwrap();
        let buffers = |ws: &Workspace<f32>| {
            let mut p: Vec<*const f32> = ws.outputs.iter().map(|b| b.as_ptr()).collect();
            p.extend(ws.delta.iter().chain(&ws.tangent).map(|b| b.as_ptr()));
            p.push(ws.input.as_ptr());
            p.push(ws.scratch.as_ptr());
            p
        };
        let before = buffers(&ws);
        for x in [&small, &big, &small] {
            net.forward(x, &mut ws).unwrap();
            let dy = DMatrix::from_element(1, x.ncols(), 1.0);
            net.backward_with_input_grad(&mut ws, &dy, &mut grad)
                .unwrap();
            net.jvp(x, &grad, &mut ws).unwrap();
        }
        assert_eq!(buffers(&ws), before);
    }

    #[test]
    fn predict_and_forward_edited_give_forwards_bits() {
        let mut rng = Pcg64Mcg::new(37);
        // A 48-input critic shape (MADDPG's) and a tanh network; batches past and below the
        // kernels' column tiles.
        for (sizes, acts) in [
            (
                &[48usize, 64, 64, 1][..],
                &[Activation::Relu, Activation::Relu, Activation::Identity][..],
            ),
            (
                &[5, 16, 2][..],
                &[Activation::Tanh, Activation::Identity][..],
            ),
        ] {
            let net = Mlp::<f32>::new(sizes, acts, Init::Auto, &mut rng).unwrap();
            for n in [1usize, 7, 100] {
                let x = DMatrix::<f32>::from_fn(sizes[0], n, |i, j| {
                    ((i * 7 + j * 13) % 17) as f32 / 8.0 - 1.0
                });
                let mut edited = x.clone();
                for j in 0..n {
                    edited[(1, j)] = -0.5 + j as f32 / 64.0;
                }
                let bits =
                    |m: DMatrixView<'_, f32>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                let (mut ws, mut ws2) = (Workspace::new(), Workspace::new());
                let want = bits(net.forward(&x, &mut ws).unwrap());
                assert_eq!(bits(net.predict(&x, &mut ws2).unwrap()), want);
                let want_edited = bits(net.forward(&edited, &mut ws).unwrap());
                // The input left by a forward pass on x, edited into `edited`.
                net.forward(&x, &mut ws2).unwrap();
                let got = net
                    .forward_edited(&mut ws2, |input| {
                        for j in 0..n {
                            input[j * sizes[0] + 1] = edited[(1, j)];
                        }
                    })
                    .unwrap();
                assert_eq!(bits(got), want_edited);
                // Input gradients after predict are those after forward; weight gradients refused.
                let dy = DMatrix::from_element(*sizes.last().unwrap(), n, 0.25f32);
                let mut grad = vec![0.0; net.num_params()];
                net.forward(&x, &mut ws).unwrap();
                let want_dx: Vec<u32> = net
                    .input_grad(&mut ws, &dy, &mut grad)
                    .unwrap()
                    .iter()
                    .map(|v| v.to_bits())
                    .collect();
                net.predict(&x, &mut ws2).unwrap();
                let dx: Vec<u32> = net
                    .input_grad(&mut ws2, &dy, &mut grad)
                    .unwrap()
                    .iter()
                    .map(|v| v.to_bits())
                    .collect();
                assert_eq!(dx, want_dx);
                assert!(matches!(
                    net.backward(&mut ws2, &dy, &mut grad),
                    Err(NnError::NoInputCached)
                ));
                // No cached input to edit after predict, nor on a fresh workspace.
                assert!(matches!(
                    net.forward_edited(&mut ws2, |_| {}),
                    Err(NnError::NoForwardPass)
                ));
                assert!(matches!(
                    net.forward_edited(&mut Workspace::new(), |_| {}),
                    Err(NnError::NoForwardPass)
                ));
                // A forward pass caches the input again.
                net.forward(&x, &mut ws2).unwrap();
                net.backward(&mut ws2, &dy, &mut grad).unwrap();
            }
            assert!(matches!(
                net.predict(&DMatrix::zeros(sizes[0] + 1, 3), &mut Workspace::new()),
                Err(NnError::DimensionMismatch { .. })
            ));
            assert!(matches!(
                net.predict(&DMatrix::zeros(sizes[0], 0), &mut Workspace::new()),
                Err(NnError::EmptyBatch)
            ));
        }
    }

    #[test]
    fn bad_shapes_and_calls_are_typed_errors() {
        let mut rng = Pcg64Mcg::new(1);
        assert!(matches!(
            Mlp::<f32>::new(&[3], &[], Init::He, &mut rng),
            Err(NnError::InvalidShape(_))
        ));
        assert!(matches!(
            Mlp::<f32>::new(&[3, 0, 1], &[Activation::Relu; 2], Init::He, &mut rng),
            Err(NnError::InvalidShape(_))
        ));
        assert!(matches!(
            Mlp::<f32>::new(&[3, 2], &[Activation::Relu; 2], Init::He, &mut rng),
            Err(NnError::DimensionMismatch {
                expected: 1,
                got: 2,
                ..
            })
        ));
        let net = Mlp::<f32>::new(&[3, 4, 2], &[Activation::Relu; 2], Init::He, &mut rng).unwrap();
        let mut ws = Workspace::new();
        let mut grad = vec![0.0; net.num_params()];
        let dy = DMatrix::<f32>::zeros(2, 5);
        assert!(matches!(
            net.backward(&mut ws, &dy, &mut grad),
            Err(NnError::NoForwardPass)
        ));
        assert!(matches!(
            net.forward(&DMatrix::<f32>::zeros(2, 5), &mut ws),
            Err(NnError::DimensionMismatch {
                expected: 3,
                got: 2,
                ..
            })
        ));
        assert!(matches!(
            net.forward(&DMatrix::<f32>::zeros(3, 0), &mut ws),
            Err(NnError::EmptyBatch)
        ));
        net.forward(&DMatrix::<f32>::zeros(3, 4), &mut ws).unwrap();
        assert!(matches!(
            net.backward(&mut ws, &dy, &mut grad),
            Err(NnError::DimensionMismatch {
                expected: 4,
                got: 5,
                ..
            })
        ));
        assert!(matches!(
            net.backward(&mut ws, &DMatrix::<f32>::zeros(2, 4), &mut grad[1..]),
            Err(NnError::DimensionMismatch { .. })
        ));
        assert!(matches!(
            net.jvp(&DMatrix::<f32>::zeros(3, 4), &grad[1..], &mut ws),
            Err(NnError::DimensionMismatch { .. })
        ));
        let mut other = net.clone();
        let mut bad = net.params().to_vec();
        bad[3] = f32::NAN;
        assert!(matches!(
            other.set_params(&bad),
            Err(NnError::NonFinite { index: 3, .. })
        ));
        assert_eq!(other, net);
    }

    #[test]
    fn init_respects_its_bounds_and_the_rng() {
        let sizes = [6, 40, 3];
        let acts = [Activation::Relu, Activation::Identity];
        for init in [Init::Xavier, Init::He, Init::Auto, Init::Torch] {
            let net = Mlp::<f64>::new(&sizes, &acts, init, &mut Pcg64Mcg::new(21)).unwrap();
            for l in 0..2 {
                let (fan_in, fan_out) = (sizes[l], sizes[l + 1]);
                let xavier = (6.0 / (fan_in + fan_out) as f64).sqrt();
                let he = (6.0 / fan_in as f64).sqrt();
                let bound = match (init, l) {
                    (Init::Xavier, _) | (Init::Auto, 1) => xavier,
                    (Init::He, _) | (Init::Auto, _) => he,
                    (Init::Torch, _) => 1.0 / (fan_in as f64).sqrt(),
                };
                let (w, b) = net.layer(l).unwrap();
                let max = w.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                // Uniform on (−a, a): the largest of 240 or 120 draws is close to a.
                assert!(
                    max <= bound && max > 0.9 * bound,
                    "{init:?} layer {l}: {max} vs {bound}"
                );
                if init == Init::Torch {
                    assert!(b.iter().all(|v| v.abs() <= bound) && b.iter().any(|v| *v != 0.0));
                } else {
                    assert!(b.iter().all(|v| *v == 0.0));
                }
            }
            let other = Mlp::<f64>::new(&sizes, &acts, init, &mut Pcg64Mcg::new(23)).unwrap();
            assert_ne!(net.params(), other.params());
            let again = Mlp::<f64>::new(&sizes, &acts, init, &mut Pcg64Mcg::new(21)).unwrap();
            assert_eq!(net, again);
        }
    }

    #[test]
    fn params_are_in_gene_core_order() {
        // 2 → 3 layer: weights row-major (o, i) at o·2 + i, then bias; check by forward.
        let params: Vec<f32> = vec![1.0, 2.0, -3.0, 0.5, 0.0, -1.0, 0.5, 1.0, -2.0];
        let net = Mlp::from_params(&[2, 3], &[Activation::Identity], params).unwrap();
        let x = DMatrix::from_column_slice(2, 1, &[2.0, -1.0]);
        let mut ws = Workspace::new();
        // Same numbers as gene-core's dense_matches_hand_computation: [0.5, -5.5, -1].
        let y: Vec<f32> = net.forward(&x, &mut ws).unwrap().iter().copied().collect();
        assert_eq!(y, [0.5, -5.5, -1.0]);
        let (w, b) = net.layer(0).unwrap();
        assert!(net.layer(1).is_none() && net.layer_range(1).is_none());
        assert_eq!(w[(1, 0)], -3.0);
        assert_eq!(b, &[0.5, 1.0, -2.0]);
    }

    #[test]
    fn learns_sin_on_minus_pi_to_pi() {
        // 1 → 32 → 32 → 1 tanh MLP, full batch of 256 points, Adam lr 1e-2: MSE < 0.01.
        let mut rng = Pcg64Mcg::new(42);
        let n = 256;
        let x = DMatrix::<f32>::from_fn(1, n, |_, j| {
            -std::f32::consts::PI + 2.0 * std::f32::consts::PI * j as f32 / (n - 1) as f32
        });
        let y = x.map(f32::sin);
        let acts = [Activation::Tanh, Activation::Tanh, Activation::Identity];
        let mut net = Mlp::<f32>::new(&[1, 32, 32, 1], &acts, Init::Auto, &mut rng).unwrap();
        let mut adam = Adam::new(
            net.num_params(),
            AdamConfig {
                learning_rate: 1e-2,
                ..Default::default()
            },
        )
        .unwrap();
        let mut ws = Workspace::new();
        let mut grad = vec![0.0; net.num_params()];
        let mse = |net: &Mlp<f32>, ws: &mut Workspace<f32>| {
            (net.forward(&x, ws).unwrap() - &y).map(|e| e * e).mean()
        };
        let initial = mse(&net, &mut ws);
        let mut d = DMatrix::<f32>::zeros(1, n);
        for _ in 0..500 {
            let out = net.forward(&x, &mut ws).unwrap();
            d.copy_from(&((out - &y) * (2.0 / n as f32)));
            net.backward(&mut ws, &d, &mut grad).unwrap();
            adam.step(net.params_mut(), &grad).unwrap();
        }
        let last = mse(&net, &mut ws);
        assert!(initial > 0.1, "initial MSE {initial}");
        assert!(
            last < 0.01,
            "MSE after 500 Adam steps: {last} (from {initial})"
        );
    }
}
