//! The [`Tensor`] type: constructors and accessors.

use crate::autograd::{BackwardFn, Node, next_id};
use crate::error::{Result, arg_err, shape_err};
use crate::rng::Rng;
use crate::shape::Shape;
use std::fmt;
use std::sync::Arc;

/// An n-dimensional array of `f32`, row-major and contiguous, with optional gradient tracking.
///
/// The data sits behind an `Arc`: cloning a tensor is cheap and never copies, and data is
/// never mutated in place (ops return new tensors). A tensor that depends on a trainable
/// parameter (or on a tensor made with [`Tensor::with_grad`]) while grad mode is on carries a
/// grad node, so [`Tensor::backward`] can reach the parameters; otherwise it is plain data.
///
/// Ops are methods returning `Result<Tensor, TensorError>`; shape errors name the op and the
/// shapes involved.
///
/// ```
/// use poco_tensor::Tensor;
/// let a = Tensor::from_vec(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0], &[2, 3]).unwrap();
/// let b = Tensor::ones(&[3, 1]).unwrap();
/// let c = a.matmul(&b).unwrap();
/// assert_eq!(c.dims(), &[2, 1]);
/// assert_eq!(c.to_vec(), vec![6.0, 15.0]);
/// let err = a.matmul(&a).unwrap_err().to_string();
/// assert_eq!(err, "matmul: [2, 3] × [2, 3]: inner dimensions 3 and 2 differ");
/// ```
#[derive(Clone)]
pub struct Tensor {
    pub(crate) data: Arc<Vec<f32>>,
    pub(crate) shape: Shape,
    pub(crate) node: Option<Arc<Node>>,
}

impl fmt::Debug for Tensor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.numel();
        write!(f, "Tensor{}", self.shape)?;
        if n <= 16 {
            write!(f, " {:?}", self.data())?;
        } else {
            write!(
                f,
                " [{:?}, {:?}, … {:?}]",
                self.data[0],
                self.data[1],
                self.data[n - 1]
            )?;
        }
        if self.node.is_some() {
            write!(f, " (tracks grad)")?;
        }
        Ok(())
    }
}

impl Tensor {
    /// A plain tensor from owned data whose length already matches the shape (internal).
    pub(crate) fn from_parts(data: Vec<f32>, shape: Shape) -> Tensor {
        debug_assert_eq!(data.len(), shape.numel());
        Tensor {
            data: Arc::new(data),
            shape,
            node: None,
        }
    }

    /// An op output that records a grad node over `inputs` (internal; call only when
    /// [`crate::autograd::tracking`] said so).
    pub(crate) fn from_op(
        data: Vec<f32>,
        shape: Shape,
        name: &'static str,
        inputs: Vec<Tensor>,
        backward: Box<BackwardFn>,
    ) -> Tensor {
        Tensor::from_op_shared(Arc::new(data), shape, name, inputs, backward)
    }

    /// [`Tensor::from_op`] for data already behind an `Arc` (e.g. a reshape sharing storage).
    pub(crate) fn from_op_shared(
        data: Arc<Vec<f32>>,
        shape: Shape,
        name: &'static str,
        inputs: Vec<Tensor>,
        backward: Box<BackwardFn>,
    ) -> Tensor {
        debug_assert_eq!(data.len(), shape.numel());
        crate::profile::forward_op(name);
        Tensor {
            data,
            shape,
            node: Some(Arc::new(Node {
                id: next_id(),
                name,
                shape,
                inputs,
                backward: Some(backward),
            })),
        }
    }

    /// A tensor from row-major data; fails if `data.len()` differs from the shape's element
    /// count.
    pub fn from_vec(data: Vec<f32>, shape: &[usize]) -> Result<Tensor> {
        let s = Shape::new(shape)?;
        if s.numel() != data.len() {
            return shape_err(
                "from_vec",
                format!(
                    "{} values do not fill shape {s} ({} elements)",
                    data.len(),
                    s.numel()
                ),
            );
        }
        Ok(Tensor::from_parts(data, s))
    }

    /// A tensor from a slice (copied).
    pub fn from_slice(data: &[f32], shape: &[usize]) -> Result<Tensor> {
        Tensor::from_vec(data.to_vec(), shape)
    }

    /// A tensor filled with `value`.
    pub fn full(shape: &[usize], value: f32) -> Result<Tensor> {
        let s = Shape::new(shape)?;
        Ok(Tensor::from_parts(vec![value; s.numel()], s))
    }

    /// A tensor of zeros.
    pub fn zeros(shape: &[usize]) -> Result<Tensor> {
        Tensor::full(shape, 0.0)
    }

    /// A tensor of ones.
    pub fn ones(shape: &[usize]) -> Result<Tensor> {
        Tensor::full(shape, 1.0)
    }

    /// A tensor of zeros with the shape of `self`.
    pub fn zeros_like(&self) -> Tensor {
        Tensor::from_parts(vec![0.0; self.numel()], self.shape)
    }

    /// A rank-0 tensor holding one value.
    pub fn scalar(value: f32) -> Tensor {
        Tensor::from_parts(vec![value], Shape::scalar())
    }

    /// Standard normal samples.
    pub fn randn(shape: &[usize], rng: &mut Rng) -> Result<Tensor> {
        let s = Shape::new(shape)?;
        let mut v = vec![0.0; s.numel()];
        rng.fill_normal(&mut v);
        Ok(Tensor::from_parts(v, s))
    }

    /// Uniform samples in [lo, hi).
    pub fn rand_uniform(shape: &[usize], lo: f32, hi: f32, rng: &mut Rng) -> Result<Tensor> {
        if !lo.is_finite() || !hi.is_finite() || lo > hi {
            return arg_err(
                "rand_uniform",
                format!("bounds must be finite with lo ≤ hi, got [{lo}, {hi})"),
            );
        }
        let s = Shape::new(shape)?;
        let mut v = vec![0.0; s.numel()];
        rng.fill_uniform(&mut v, lo, hi);
        Ok(Tensor::from_parts(v, s))
    }

    /// The values 0, 1, …, n−1 as a 1-D tensor.
    pub fn arange(n: usize) -> Tensor {
        Tensor::from_parts((0..n).map(|i| i as f32).collect(), Shape::vector(n))
    }

    /// The shape.
    pub fn shape(&self) -> &Shape {
        &self.shape
    }

    /// The dimension sizes, outermost first.
    pub fn dims(&self) -> &[usize] {
        self.shape.dims()
    }

    /// The number of dimensions.
    pub fn rank(&self) -> usize {
        self.shape.rank()
    }

    /// The size of dimension `axis`.
    pub fn dim(&self, axis: usize) -> Result<usize> {
        crate::shape::check_axis("dim", &self.shape, axis)?;
        Ok(self.shape[axis])
    }

    /// The number of elements.
    pub fn numel(&self) -> usize {
        self.data.len()
    }

    /// The values, row-major.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// A copy of the values, row-major.
    pub fn to_vec(&self) -> Vec<f32> {
        self.data.as_ref().clone()
    }

    /// The value of a one-element tensor (of any rank).
    pub fn item(&self) -> Result<f32> {
        if self.numel() != 1 {
            return shape_err(
                "item",
                format!("needs exactly one element, got shape {}", self.shape),
            );
        }
        Ok(self.data[0])
    }

    /// Whether this tensor carries a grad node (it depends on something that tracks gradients).
    pub fn tracks_grad(&self) -> bool {
        self.node.is_some()
    }

    /// The same data as a new gradient leaf: [`Tensor::backward`] on anything computed from
    /// it reports its gradient under [`Gradients::wrt`](crate::Gradients::wrt). Useful for
    /// input gradients and gradient checks; parameters get their leaves from
    /// [`Param::value`](crate::Param::value).
    pub fn with_grad(&self) -> Tensor {
        Tensor {
            data: self.data.clone(),
            shape: self.shape,
            node: Some(Arc::new(Node::leaf(next_id(), self.shape))),
        }
    }

    /// The same data without a grad node: gradients do not flow through the result.
    pub fn detach(&self) -> Tensor {
        Tensor {
            data: self.data.clone(),
            shape: self.shape,
            node: None,
        }
    }

    /// Whether all values are finite (no NaN or ±∞).
    pub fn all_finite(&self) -> bool {
        self.data.iter().all(|x| x.is_finite())
    }

    /// Whether two tensors have the same shape and bit-identical values.
    pub fn bit_eq(&self, other: &Tensor) -> bool {
        self.shape == other.shape
            && self
                .data
                .iter()
                .zip(other.data.iter())
                .all(|(a, b)| a.to_bits() == b.to_bits())
    }

    /// The largest absolute element-wise difference to `other` (same shape required).
    pub fn max_abs_diff(&self, other: &Tensor) -> Result<f32> {
        if self.shape != other.shape {
            return shape_err(
                "max_abs_diff",
                format!("{} and {} differ", self.shape, other.shape),
            );
        }
        Ok(self
            .data
            .iter()
            .zip(other.data.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max))
    }
}
