//! The one concrete tensor type: f32, row-major, rank 0 to 4.

use faer::{MatMut, MatRef};
use rand::Rng;
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};

/// A shape of rank 0 to 4, stored inline (no allocation).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Shape {
    dims: [usize; 4],
    rank: u8,
}

impl Shape {
    /// A shape from its dimensions.
    ///
    /// # Panics
    /// If `dims` has more than 4 entries.
    #[track_caller]
    pub fn new(dims: &[usize]) -> Self {
        assert!(
            dims.len() <= 4,
            "Shape::new: rank {} > 4 ({dims:?})",
            dims.len()
        );
        let mut d = [1; 4];
        d[..dims.len()].copy_from_slice(dims);
        Self {
            dims: d,
            rank: dims.len() as u8,
        }
    }

    /// The dimensions.
    pub fn dims(&self) -> &[usize] {
        &self.dims[..self.rank as usize]
    }

    /// The rank (number of dimensions).
    pub fn rank(&self) -> usize {
        self.rank as usize
    }

    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.dims().iter().product()
    }

    /// The size of the last (feature) axis; 1 for a scalar.
    pub fn cols(&self) -> usize {
        if self.rank == 0 {
            1
        } else {
            self.dims[self.rank as usize - 1]
        }
    }

    /// Product of all axes but the last: the number of rows of the 2-D view.
    pub fn rows(&self) -> usize {
        self.numel().checked_div(self.cols()).unwrap_or(0)
    }

    /// The same leading axes with the last one replaced by `cols`.
    pub fn with_cols(&self, cols: usize) -> Self {
        let mut s = *self;
        if s.rank == 0 {
            return Shape::new(&[1, cols]);
        }
        s.dims[s.rank as usize - 1] = cols;
        s
    }
}

impl std::fmt::Debug for Shape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.dims())
    }
}

impl From<&[usize]> for Shape {
    fn from(d: &[usize]) -> Self {
        Shape::new(d)
    }
}

impl<const N: usize> From<[usize; N]> for Shape {
    fn from(d: [usize; N]) -> Self {
        Shape::new(&d)
    }
}

/// A dense f32 tensor in row-major order.
///
/// Every op that reads a tensor as a matrix uses its 2-D view: `rows = product of all but the last
/// axis`, `cols = last axis`.
#[derive(Clone, PartialEq)]
pub struct Tensor {
    shape: Shape,
    data: Vec<f32>,
}

impl std::fmt::Debug for Tensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let n = self.data.len().min(8);
        write!(f, "Tensor{:?} {:?}", self.shape, &self.data[..n])?;
        if self.data.len() > n {
            write!(f, "…")?;
        }
        Ok(())
    }
}

impl Tensor {
    /// All zeros.
    pub fn zeros(shape: impl Into<Shape>) -> Self {
        let shape = shape.into();
        Self {
            shape,
            data: vec![0.0; shape.numel()],
        }
    }

    /// Every element `value`.
    pub fn full(shape: impl Into<Shape>, value: f32) -> Self {
        let shape = shape.into();
        Self {
            shape,
            data: vec![value; shape.numel()],
        }
    }

    /// A rank-0 tensor.
    pub fn scalar(value: f32) -> Self {
        Self {
            shape: Shape::new(&[]),
            data: vec![value],
        }
    }

    /// Wrap a vector.
    ///
    /// # Panics
    /// If `data.len()` is not the number of elements of `shape`.
    #[track_caller]
    pub fn from_vec(data: Vec<f32>, shape: impl Into<Shape>) -> Self {
        let shape = shape.into();
        assert_eq!(
            data.len(),
            shape.numel(),
            "Tensor::from_vec: {} values for shape {shape:?}",
            data.len()
        );
        Self { shape, data }
    }

    /// Copy a slice.
    ///
    /// # Panics
    /// If `data.len()` is not the number of elements of `shape`.
    #[track_caller]
    pub fn from_slice(data: &[f32], shape: impl Into<Shape>) -> Self {
        Self::from_vec(data.to_vec(), shape)
    }

    /// Standard-normal samples drawn from `rng`.
    pub fn randn(shape: impl Into<Shape>, rng: &mut (impl Rng + ?Sized)) -> Self {
        let shape = shape.into();
        let data = (0..shape.numel())
            .map(|_| StandardNormal.sample(rng))
            .collect();
        Self { shape, data }
    }

    /// Uniform samples in `[lo, hi)` drawn from `rng`.
    pub fn uniform(
        shape: impl Into<Shape>,
        lo: f32,
        hi: f32,
        rng: &mut (impl Rng + ?Sized),
    ) -> Self {
        let shape = shape.into();
        let data = (0..shape.numel())
            .map(|_| lo + (hi - lo) * rng.random::<f32>())
            .collect();
        Self { shape, data }
    }

    /// The shape.
    pub fn shape(&self) -> Shape {
        self.shape
    }

    /// The dimensions.
    pub fn dims(&self) -> &[usize] {
        self.shape.dims()
    }

    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.data.len()
    }

    /// Rows of the 2-D view.
    pub fn rows(&self) -> usize {
        self.shape.rows()
    }

    /// Columns of the 2-D view (the last axis).
    pub fn cols(&self) -> usize {
        self.shape.cols()
    }

    /// The elements in row-major order.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// The elements in row-major order, mutable.
    pub fn data_mut(&mut self) -> &mut [f32] {
        &mut self.data
    }

    /// Take the elements.
    pub fn into_vec(self) -> Vec<f32> {
        self.data
    }

    /// One row of the 2-D view.
    ///
    /// # Panics
    /// If `i >= rows`.
    #[track_caller]
    pub fn row(&self, i: usize) -> &[f32] {
        let c = self.cols();
        assert!(
            i < self.rows(),
            "Tensor::row: row {i} of shape {:?}",
            self.shape
        );
        &self.data[i * c..(i + 1) * c]
    }

    /// The same data under a new shape.
    ///
    /// # Panics
    /// If the element counts differ.
    #[track_caller]
    pub fn reshape(mut self, shape: impl Into<Shape>) -> Self {
        let shape = shape.into();
        assert_eq!(
            shape.numel(),
            self.data.len(),
            "Tensor::reshape: {:?} -> {shape:?} changes the element count",
            self.shape
        );
        self.shape = shape;
        self
    }

    /// A faer view of the 2-D view.
    pub fn as_mat(&self) -> MatRef<'_, f32> {
        MatRef::from_row_major_slice(&self.data, self.rows(), self.cols())
    }

    /// A mutable faer view of the 2-D view.
    pub fn as_mat_mut(&mut self) -> MatMut<'_, f32> {
        let (r, c) = (self.rows(), self.cols());
        MatMut::from_row_major_slice_mut(&mut self.data, r, c)
    }

    /// True when every element is finite.
    pub fn is_finite(&self) -> bool {
        self.data.iter().all(|x| x.is_finite())
    }

    /// Largest absolute elementwise difference to `other`.
    ///
    /// # Panics
    /// If the shapes differ.
    #[track_caller]
    pub fn max_abs_diff(&self, other: &Tensor) -> f32 {
        assert_eq!(
            self.shape, other.shape,
            "Tensor::max_abs_diff: shapes differ"
        );
        self.data
            .iter()
            .zip(&other.data)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max)
    }
}
