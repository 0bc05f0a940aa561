//! Reverse-mode automatic differentiation without a global tape.
//!
//! A [`Tensor`] produced by an op optionally carries a grad node: the op's backward closure
//! and its input tensors. The node is created only when grad mode is on (see [`no_grad`])
//! and at least one input tracks gradients (a trainable [`Param`](crate::Param)'s value or a
//! tensor made with [`Tensor::with_grad`]). Otherwise an op is a plain forward computation
//! with no bookkeeping at all, which is what inference runs.
//!
//! [`Tensor::backward`] sweeps the graph below a scalar in reverse topological order and
//! returns the [`Gradients`] of every leaf it reached.

use crate::error::{Result, TensorError};
use crate::shape::Shape;
use crate::tensor::Tensor;
use std::cell::Cell;
use std::collections::{HashMap, HashSet};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

static NEXT_ID: AtomicU64 = AtomicU64::new(1);

/// A fresh id for a leaf or an op node (unique within the process).
pub(crate) fn next_id() -> u64 {
    NEXT_ID.fetch_add(1, Ordering::Relaxed)
}

thread_local! {
    static GRAD_ENABLED: Cell<bool> = const { Cell::new(true) };
}

/// Runs `f` with gradient tracking switched off on this thread: ops inside record nothing,
/// even on trainable parameters. Nests, and restores the previous mode even if `f` panics.
///
/// ```
/// use poco_tensor::{Tensor, no_grad};
/// let x = Tensor::from_vec(vec![1.0, 2.0], &[2]).unwrap().with_grad();
/// let y = no_grad(|| x.mul_scalar(3.0)).unwrap();
/// assert!(!y.tracks_grad());
/// ```
pub fn no_grad<R>(f: impl FnOnce() -> R) -> R {
    with_thread_flag(&GRAD_ENABLED, false, f)
}

/// Runs `f` with the thread-local `flag` set to `value`, restoring its previous value afterwards,
/// even if `f` panics (so such scopes nest). Shared by [`no_grad`] and BatchNorm's
/// [`without_running_stats`](crate::nn::without_running_stats).
pub(crate) fn with_thread_flag<R>(
    flag: &'static std::thread::LocalKey<Cell<bool>>,
    value: bool,
    f: impl FnOnce() -> R,
) -> R {
    struct Restore(&'static std::thread::LocalKey<Cell<bool>>, bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            let previous = self.1;
            self.0.with(|g| g.set(previous));
        }
    }
    let _restore = Restore(flag, flag.with(|g| g.replace(value)));
    f()
}

/// Whether ops on this thread currently record gradient nodes (false inside [`no_grad`]).
pub fn is_grad_enabled() -> bool {
    GRAD_ENABLED.with(|g| g.get())
}

/// Gradients of the inputs of one op, in input order; `None` where not needed.
pub(crate) type InputGrads = Vec<Option<Vec<f32>>>;

/// The backward function of an op: given the gradient of the op's output (same layout as the
/// output), the op's inputs and which inputs need a gradient, return the input gradients.
pub(crate) type BackwardFn = dyn Fn(&[f32], &[Tensor], &[bool]) -> Result<InputGrads> + Send + Sync;

/// A node of the gradient graph: a leaf (no backward) or an op output.
pub(crate) struct Node {
    pub(crate) id: u64,
    pub(crate) name: &'static str,
    pub(crate) shape: Shape,
    pub(crate) inputs: Vec<Tensor>,
    pub(crate) backward: Option<Box<BackwardFn>>,
}

impl Node {
    pub(crate) fn leaf(id: u64, shape: Shape) -> Node {
        Node {
            id,
            name: "leaf",
            shape,
            inputs: Vec::new(),
            backward: None,
        }
    }
}

impl Drop for Node {
    // Dropping a long chain of nodes recursively could overflow the stack; unlink iteratively.
    fn drop(&mut self) {
        let mut stack: Vec<Arc<Node>> = self.inputs.drain(..).filter_map(|t| t.node).collect();
        while let Some(n) = stack.pop() {
            if let Ok(mut inner) = Arc::try_unwrap(n) {
                stack.extend(inner.inputs.drain(..).filter_map(|t| t.node));
            }
        }
    }
}

/// Whether an op on these inputs must record a grad node.
pub(crate) fn tracking(inputs: &[&Tensor]) -> bool {
    inputs.iter().any(|t| t.node.is_some()) && is_grad_enabled()
}

/// The gradients of a scalar with respect to the leaves it depends on, keyed by leaf.
///
/// Look a gradient up by the [`Param`](crate::Param) ([`Gradients::get`]) or by the leaf
/// tensor ([`Gradients::wrt`]).
#[derive(Clone, Default)]
pub struct Gradients {
    pub(crate) map: HashMap<u64, Tensor>,
}

impl std::fmt::Debug for Gradients {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gradients")
            .field("leaves", &self.map.len())
            .finish()
    }
}

impl Gradients {
    /// An empty set of gradients.
    pub fn new() -> Gradients {
        Gradients::default()
    }

    /// The gradient of a parameter, or `None` if the loss does not depend on it (or it is
    /// frozen, or a buffer).
    pub fn get(&self, param: &crate::Param) -> Option<&Tensor> {
        self.map.get(&param.id())
    }

    /// The gradient with respect to a leaf tensor made by [`Tensor::with_grad`] (or taken from
    /// a trainable parameter), or `None`.
    pub fn wrt(&self, leaf: &Tensor) -> Option<&Tensor> {
        leaf.node.as_ref().and_then(|n| self.map.get(&n.id))
    }

    /// Replaces (or inserts) the gradient of a parameter, e.g. after custom post-processing.
    pub fn set(&mut self, param: &crate::Param, grad: Tensor) -> Result<()> {
        if grad.shape() != param.shape() {
            return Err(TensorError::Param {
                name: param.name().to_string(),
                msg: format!(
                    "gradient of shape {} does not match the parameter's {}",
                    grad.shape(),
                    param.shape()
                ),
            });
        }
        self.map.insert(param.id(), grad);
        Ok(())
    }

    /// The number of leaves with a gradient.
    pub fn len(&self) -> usize {
        self.map.len()
    }

    /// Whether no leaf received a gradient.
    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }

    /// Adds `weight · other` to these gradients, leaf by leaf (a leaf only in `other` is
    /// inserted as `weight · g`). Data-parallel training combines its shards' gradients with it:
    /// for a loss that is a mean over the batch, the full batch's gradient is
    /// Σₛ (nₛ / n) · ∇ lossₛ over shards of nₛ samples, summed in shard order.
    ///
    /// Fails (changing nothing) if a leaf's gradients differ in shape, or `weight` is not finite.
    pub fn accumulate(&mut self, other: &Gradients, weight: f32) -> Result<()> {
        if !weight.is_finite() {
            return crate::error::arg_err(
                "Gradients::accumulate",
                format!("weight must be finite, got {weight}"),
            );
        }
        for (id, g) in &other.map {
            if let Some(mine) = self.map.get(id)
                && mine.shape() != g.shape()
            {
                return crate::error::arg_err(
                    "Gradients::accumulate",
                    format!(
                        "leaf {id}: gradient of shape {} cannot be added to one of shape {}",
                        g.shape(),
                        mine.shape()
                    ),
                );
            }
        }
        for (id, g) in other.sorted() {
            match self.map.get_mut(&id) {
                // In place: no allocation per parameter and step (copied only if shared).
                Some(mine) => {
                    let acc = Arc::make_mut(&mut mine.data);
                    scaled_add(acc, g.data(), weight);
                }
                None => {
                    let scaled = g.data().iter().map(|&b| b * weight).collect();
                    self.map.insert(id, Tensor::from_parts(scaled, *g.shape()));
                }
            }
        }
        Ok(())
    }

    /// Multiplies every gradient by `weight` in place: the same values as accumulating `self`
    /// with `weight` into an empty set, without copying (data shared with another tensor is
    /// copied first). Data-parallel training scales its first shard's gradients with it.
    ///
    /// Fails (changing nothing) if `weight` is not finite.
    pub fn scale(&mut self, weight: f32) -> Result<()> {
        if !weight.is_finite() {
            return crate::error::arg_err(
                "Gradients::scale",
                format!("weight must be finite, got {weight}"),
            );
        }
        for g in self.map.values_mut() {
            scale_slice(Arc::make_mut(&mut g.data).as_mut_slice(), weight);
        }
        Ok(())
    }

    /// `self · weight + Σᵢ wᵢ · otherᵢ`, leaf by leaf: the same values, bit for bit, as
    /// [`scale`](Self::scale) followed by [`accumulate`](Self::accumulate) with each `(other, w)`
    /// in order (every element takes the same operations in the same order), but in one pass
    /// over each leaf's values instead of one per call, split over threads when large.
    /// Data-parallel training combines its shards' gradients with it.
    ///
    /// Fails (changing nothing) if a weight is not finite or a leaf's gradients differ in shape.
    pub fn scale_then_accumulate(
        &mut self,
        weight: f32,
        others: &[(&Gradients, f32)],
    ) -> Result<()> {
        use rayon::prelude::*;
        const CHUNK: usize = 1 << 14;
        let op = "Gradients::scale_then_accumulate";
        for w in std::iter::once(weight).chain(others.iter().map(|&(_, w)| w)) {
            if !w.is_finite() {
                return crate::error::arg_err(op, format!("weight must be finite, got {w}"));
            }
        }
        let mut shapes: HashMap<u64, Shape> =
            self.map.iter().map(|(k, t)| (*k, *t.shape())).collect();
        for (other, _) in others {
            for (id, g) in &other.map {
                match shapes.get(id) {
                    Some(s) if s != g.shape() => {
                        return crate::error::arg_err(
                            op,
                            format!(
                                "leaf {id}: gradient of shape {} cannot be added to one of shape {s}",
                                g.shape()
                            ),
                        );
                    }
                    Some(_) => {}
                    None => {
                        shapes.insert(*id, *g.shape());
                    }
                }
            }
        }
        // The leaves these gradients already have: scaled, then each other's added, chunk by
        // chunk while the chunk is in cache.
        let mut jobs: Vec<ChunkJob<'_>> = Vec::new();
        for (id, t) in self.map.iter_mut() {
            let acc = Arc::make_mut(&mut t.data).as_mut_slice();
            let adds: Vec<(&Gradients, f32)> = others
                .iter()
                .filter(|(o, _)| o.map.contains_key(id))
                .map(|&(o, w)| (o, w))
                .collect();
            for (c, acc) in acc.chunks_mut(CHUNK).enumerate() {
                let parts = adds
                    .iter()
                    .map(|&(o, w)| {
                        let d = o.map[id].data();
                        (&d[c * CHUNK..c * CHUNK + acc.len()], w)
                    })
                    .collect();
                jobs.push((acc, parts));
            }
        }
        let run = |(acc, parts): ChunkJob<'_>| {
            scale_slice(acc, weight);
            for (g, w) in parts {
                scaled_add(acc, g, w);
            }
        };
        let total: usize = jobs.iter().map(|(a, _)| a.len()).sum();
        if total >= 1 << 18 && rayon::current_num_threads() > 1 {
            jobs.into_par_iter().for_each(run);
        } else {
            jobs.into_iter().for_each(run);
        }
        // Leaves only the others have: as `accumulate` inserts and adds them, in order.
        let had: HashSet<u64> = self.map.keys().copied().collect();
        for &(other, w) in others {
            for (id, g) in other.sorted() {
                if had.contains(&id) {
                    continue;
                }
                match self.map.get_mut(&id) {
                    Some(mine) => {
                        scaled_add(Arc::make_mut(&mut mine.data).as_mut_slice(), g.data(), w)
                    }
                    None => {
                        let scaled = g.data().iter().map(|&b| b * w).collect();
                        self.map.insert(id, Tensor::from_parts(scaled, *g.shape()));
                    }
                }
            }
        }
        Ok(())
    }

    /// The gradients in a fixed order (by leaf id, i.e. creation order), so sums over them are
    /// reproducible.
    pub(crate) fn sorted(&self) -> Vec<(u64, &Tensor)> {
        let mut v: Vec<(u64, &Tensor)> = self.map.iter().map(|(k, t)| (*k, t)).collect();
        v.sort_by_key(|(k, _)| *k);
        v
    }

    /// Whether every gradient value is finite (training refuses a step otherwise).
    pub fn all_finite(&self) -> bool {
        self.map.values().all(|g| g.all_finite())
    }

    /// The global L2 norm of all gradients together, √(Σ g²) (accumulated in f64, in a fixed
    /// order).
    pub fn global_norm(&self) -> f32 {
        let mut acc = 0.0f64;
        for (_, g) in self.sorted() {
            for &x in g.data() {
                acc += (x as f64) * (x as f64);
            }
        }
        acc.sqrt() as f32
    }

    /// Clips by global norm exactly as PyTorch's `clip_grad_norm_`: with total norm n, every
    /// gradient is multiplied by min(1, max_norm / (n + 1e-6)). Returns n (before clipping).
    /// A non-finite norm is returned unchanged and the gradients are left as they are, so the
    /// caller can detect it and skip the step.
    pub fn clip_global_norm(&mut self, max_norm: f32) -> Result<f32> {
        if max_norm.is_nan() || max_norm <= 0.0 || max_norm.is_infinite() {
            return crate::error::arg_err(
                "clip_global_norm",
                format!("max_norm must be positive and finite, got {max_norm}"),
            );
        }
        let n = self.global_norm();
        if !n.is_finite() {
            return Ok(n);
        }
        let coef = max_norm / (n + 1e-6);
        if coef < 1.0 {
            for g in self.map.values_mut() {
                let data: Vec<f32> = g.data().iter().map(|&x| x * coef).collect();
                *g = Tensor::from_parts(data, *g.shape());
            }
        }
        Ok(n)
    }
}

impl Tensor {
    /// Computes the gradients of this scalar (one element) with respect to every leaf it
    /// depends on: trainable, unfrozen parameters and tensors made with [`Tensor::with_grad`].
    ///
    /// Fails if the tensor has more than one element or does not depend on any leaf that
    /// tracks gradients (e.g. everything is frozen, or it was computed under [`no_grad`]).
    pub fn backward(&self) -> Result<Gradients> {
        if self.numel() != 1 {
            return Err(TensorError::Autograd(format!(
                "the loss must have one element, got shape {}",
                self.shape()
            )));
        }
        self.backward_with(&Tensor::from_parts(vec![1.0], *self.shape()))
    }

    /// Like [`Tensor::backward`] for a tensor of any shape, seeding the sweep with `grad`
    /// (the gradient of some scalar with respect to `self`, same shape).
    pub fn backward_with(&self, grad: &Tensor) -> Result<Gradients> {
        if grad.shape() != self.shape() {
            return Err(TensorError::Autograd(format!(
                "seed gradient of shape {} does not match the output's {}",
                grad.shape(),
                self.shape()
            )));
        }
        let Some(root) = &self.node else {
            return Err(TensorError::Autograd(
                "the output does not depend on any tensor that tracks gradients \
                 (all parameters frozen, or computed under no_grad?)"
                    .into(),
            ));
        };
        // Iterative post-order DFS: a node comes after all of its inputs.
        let mut order: Vec<&Arc<Node>> = Vec::new();
        let mut visited: HashSet<u64> = HashSet::new();
        let mut stack: Vec<(&Arc<Node>, usize)> = vec![(root, 0)];
        visited.insert(root.id);
        while let Some((node, next)) = stack.pop() {
            if next < node.inputs.len() {
                stack.push((node, next + 1));
                if let Some(child) = &node.inputs[next].node
                    && visited.insert(child.id)
                {
                    stack.push((child, 0));
                }
            } else {
                order.push(node);
            }
        }
        let mut pending: HashMap<u64, Vec<f32>> = HashMap::new();
        pending.insert(root.id, grad.data().to_vec());
        let mut out = Gradients::new();
        for node in order.iter().rev() {
            let Some(g) = pending.remove(&node.id) else {
                continue;
            };
            let Some(backward) = &node.backward else {
                out.map.insert(node.id, Tensor::from_parts(g, node.shape));
                continue;
            };
            let needs: Vec<bool> = node.inputs.iter().map(|t| t.node.is_some()).collect();
            let grads =
                crate::profile::backward_op(node.name, || backward(&g, &node.inputs, &needs))?;
            drop(g);
            for ((input, need), ig) in node.inputs.iter().zip(&needs).zip(grads) {
                let (Some(child), Some(ig)) = (&input.node, ig) else {
                    continue;
                };
                if !need {
                    continue;
                }
                if ig.len() != input.numel() {
                    return Err(TensorError::Autograd(format!(
                        "internal: {} produced a gradient of {} elements for an input of shape {}",
                        node.name,
                        ig.len(),
                        input.shape()
                    )));
                }
                match pending.get_mut(&child.id) {
                    Some(acc) => {
                        for (a, b) in acc.iter_mut().zip(&ig) {
                            *a += b;
                        }
                    }
                    None => {
                        pending.insert(child.id, ig);
                    }
                }
            }
        }
        Ok(out)
    }
}

/// One chunk of a leaf's combined gradient and the same chunk of every gradient added to it,
/// with its weight ([`Gradients::scale_then_accumulate`]).
type ChunkJob<'a> = (&'a mut [f32], Vec<(&'a [f32], f32)>);

/// `acc[i] = g[i]·weight + acc[i]`, one fused multiply-add per element.
///
/// `f32::mul_add` is correctly rounded on every path, so the vector builds give the portable
/// build's bits; without the dispatch the default x86-64 target compiles it to a call of the
/// software `fmaf` per element (it was 3–4 % of a data-parallel training step).
#[inline(always)]
fn scaled_add_kernel<const FMA: bool>(acc: &mut [f32], g: &[f32], weight: f32) {
    for (a, &b) in acc.iter_mut().zip(g) {
        *a = b.mul_add(weight, *a);
    }
}

crate::simd_dispatch!(fn scaled_add(acc: &mut [f32], g: &[f32], weight: f32) => scaled_add_kernel);

/// `v[i] *= weight`, dispatched to the widest vector unit (one rounding per element on every
/// instruction set).
#[inline(always)]
fn scale_kernel<const FMA: bool>(v: &mut [f32], weight: f32) {
    for x in v {
        *x *= weight;
    }
}

crate::simd_dispatch!(fn scale_slice(v: &mut [f32], weight: f32) => scale_kernel);
