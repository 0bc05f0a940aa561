//! Tensor shapes: a small inline list of dimension sizes.

use crate::error::{Result, shape_err};
use std::fmt;

/// The largest rank a [`Shape`] can hold.
pub const MAX_RANK: usize = 8;

/// The dimensions of a tensor, outermost first (row-major), stored inline (no allocation).
///
/// Displays as `[2, 3]`; dereferences to `&[usize]`.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Shape {
    dims: [usize; MAX_RANK],
    rank: u8,
}

impl Shape {
    /// A shape from a slice of dimensions; fails if the rank exceeds [`MAX_RANK`] or the
    /// element count overflows `usize`.
    pub fn new(dims: &[usize]) -> Result<Shape> {
        if dims.len() > MAX_RANK {
            return shape_err(
                "shape",
                format!(
                    "{dims:?} has rank {}, more than the maximum {MAX_RANK}",
                    dims.len()
                ),
            );
        }
        let mut count: usize = 1;
        for &d in dims {
            count = match count.checked_mul(d) {
                Some(c) => c,
                None => return shape_err("shape", format!("{dims:?}: element count overflows")),
            };
        }
        let mut s = Shape {
            dims: [0; MAX_RANK],
            rank: dims.len() as u8,
        };
        s.dims[..dims.len()].copy_from_slice(dims);
        Ok(s)
    }

    /// The shape of a scalar (rank 0, one element).
    pub const fn scalar() -> Shape {
        Shape {
            dims: [0; MAX_RANK],
            rank: 0,
        }
    }

    /// A rank-1 shape.
    pub(crate) const fn vector(n: usize) -> Shape {
        let mut dims = [0; MAX_RANK];
        dims[0] = n;
        Shape { dims, rank: 1 }
    }

    /// A shape from dims known to be valid (rank ≤ MAX_RANK, product fits): internal, for
    /// shapes derived from existing ones.
    pub(crate) fn from_known(d: &[usize]) -> Shape {
        debug_assert!(d.len() <= MAX_RANK);
        let mut s = Shape::scalar();
        let r = d.len().min(MAX_RANK);
        s.dims[..r].copy_from_slice(&d[..r]);
        s.rank = r as u8;
        s
    }

    /// The dimension sizes.
    pub fn dims(&self) -> &[usize] {
        &self.dims[..self.rank as usize]
    }

    /// The number of dimensions.
    pub fn rank(&self) -> usize {
        self.rank as usize
    }

    /// The number of elements (1 for a scalar).
    pub fn numel(&self) -> usize {
        self.dims().iter().product()
    }

    /// Row-major strides in elements.
    pub fn strides(&self) -> [usize; MAX_RANK] {
        let mut st = [0usize; MAX_RANK];
        let mut acc = 1;
        for i in (0..self.rank()).rev() {
            st[i] = acc;
            acc *= self.dims[i];
        }
        st
    }

    /// This shape with dimension `axis` replaced by `size`.
    pub(crate) fn with_dim(&self, axis: usize, size: usize) -> Shape {
        let mut s = *self;
        s.dims[axis] = size;
        s
    }

    /// This shape without dimension `axis`.
    pub(crate) fn without(&self, axis: usize) -> Shape {
        let mut v: Vec<usize> = self.dims().to_vec();
        v.remove(axis);
        Shape::from_known(&v)
    }

    /// (product of dims before `axis`, dims[axis], product of dims after `axis`).
    pub(crate) fn split_at_axis(&self, axis: usize) -> (usize, usize, usize) {
        let d = self.dims();
        (
            d[..axis].iter().product(),
            d[axis],
            d[axis + 1..].iter().product(),
        )
    }
}

impl std::ops::Deref for Shape {
    type Target = [usize];
    fn deref(&self) -> &[usize] {
        self.dims()
    }
}

impl fmt::Debug for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}", self.dims())
    }
}

impl fmt::Display for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}", self.dims())
    }
}

impl PartialEq<[usize]> for Shape {
    fn eq(&self, other: &[usize]) -> bool {
        self.dims() == other
    }
}

impl<const N: usize> PartialEq<[usize; N]> for Shape {
    fn eq(&self, other: &[usize; N]) -> bool {
        self.dims() == other
    }
}

/// The broadcast shape of `a` and `b` under NumPy rules (align trailing dimensions; a size
/// of 1 stretches).
pub(crate) fn broadcast_shapes(op: &'static str, a: &Shape, b: &Shape) -> Result<Shape> {
    let rank = a.rank().max(b.rank());
    let mut out = [0usize; MAX_RANK];
    for i in 0..rank {
        let da = if i < rank - a.rank() {
            1
        } else {
            a[i - (rank - a.rank())]
        };
        let db = if i < rank - b.rank() {
            1
        } else {
            b[i - (rank - b.rank())]
        };
        out[i] = if da == db || db == 1 {
            da
        } else if da == 1 {
            db
        } else {
            return shape_err(
                op,
                format!("{a} and {b} do not broadcast: dimension {i} is {da} against {db}"),
            );
        };
    }
    Shape::new(&out[..rank])
}

/// Strides of `s` aligned to an output of rank `rank`, with 0 on broadcast dimensions.
pub(crate) fn broadcast_strides(s: &Shape, out: &Shape) -> [usize; MAX_RANK] {
    let st = s.strides();
    let mut r = [0usize; MAX_RANK];
    let off = out.rank() - s.rank();
    for i in 0..s.rank() {
        r[i + off] = if s[i] == 1 { 0 } else { st[i] };
    }
    r
}

/// Checks an axis against a rank, naming the op.
pub(crate) fn check_axis(op: &'static str, shape: &Shape, axis: usize) -> Result<()> {
    if axis >= shape.rank() {
        return crate::error::arg_err(
            op,
            format!(
                "axis {axis} is out of range for shape {shape} (rank {})",
                shape.rank()
            ),
        );
    }
    Ok(())
}
