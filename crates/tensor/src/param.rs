//! Named parameters and buffers: [`Param`], [`ParamStore`] and the prefix-aware
//! [`VarBuilder`] that layers are built from.
//!
//! Names are PyTorch state-dict names: a layer built with
//! `vb.pp("down_modules").pp("0")` creates `down_modules.0.weight`, so checkpoints map
//! one-to-one onto PyTorch's `state_dict()`.

use crate::autograd::{Node, next_id};
use crate::error::{Result, TensorError};
use crate::rng::Rng;
use crate::shape::Shape;
use crate::tensor::Tensor;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, RwLock};

/// Whether a stored tensor is learned or is state that a layer updates itself.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamKind {
    /// A learned parameter (PyTorch `nn.Parameter`): receives gradients unless frozen.
    Trainable,
    /// A buffer (PyTorch `register_buffer`, e.g. BatchNorm's `running_mean`): saved in
    /// checkpoints, never receives gradients.
    Buffer,
}

/// How a new parameter is initialised.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    /// All zeros.
    Zeros,
    /// All ones.
    Ones,
    /// Every element `c`.
    Constant(f32),
    /// Uniform in [lo, hi).
    Uniform {
        /// Lower bound.
        lo: f32,
        /// Upper bound.
        hi: f32,
    },
    /// Normal with the given mean and standard deviation.
    Normal {
        /// Mean.
        mean: f32,
        /// Standard deviation.
        std: f32,
    },
    /// PyTorch's default for Linear and Conv weights: `kaiming_uniform_(a = √5)`, which is
    /// uniform in ±gain·√(3/fan_in) with gain = √(2/(1 + a²)), i.e. ±1/√fan_in.
    KaimingUniformDefault {
        /// Inputs per output (in_features, or in_channels·kernel size).
        fan_in: usize,
    },
    /// `kaiming_normal_(mode, nonlinearity = "relu")`: normal with std √2/√fan (torchvision
    /// ResNet convolutions use fan = fan_out = out_channels·kernel size).
    KaimingNormalRelu {
        /// fan_in or fan_out, whichever the mode selects.
        fan: usize,
    },
}

impl Init {
    fn fill(&self, out: &mut [f32], rng: &mut Rng) {
        match *self {
            Init::Zeros => out.fill(0.0),
            Init::Ones => out.fill(1.0),
            Init::Constant(c) => out.fill(c),
            Init::Uniform { lo, hi } => rng.fill_uniform(out, lo, hi),
            Init::Normal { mean, std } => {
                for x in out {
                    *x = rng.normal_with(mean, std);
                }
            }
            Init::KaimingUniformDefault { fan_in } => {
                let b = if fan_in == 0 {
                    0.0
                } else {
                    1.0 / (fan_in as f32).sqrt()
                };
                rng.fill_uniform(out, -b, b);
            }
            Init::KaimingNormalRelu { fan } => {
                let std = if fan == 0 {
                    0.0
                } else {
                    (2.0 / fan as f32).sqrt()
                };
                for x in out {
                    *x = std * rng.normal();
                }
            }
        }
    }
}

struct ParamInner {
    name: String,
    kind: ParamKind,
    shape: Shape,
    value: RwLock<Tensor>,
    frozen: AtomicBool,
    leaf: Arc<Node>,
    batch_norm: bool,
    integer: bool,
}

/// A named tensor in a [`ParamStore`]: a trainable parameter or a buffer.
///
/// Cheap to clone (shared). The value changes only through [`Param::set`] (optimisers, EMA,
/// checkpoint loading, BatchNorm running statistics); [`Param::value`] returns a snapshot that
/// is a gradient leaf when the parameter is trainable and not frozen.
#[derive(Clone)]
pub struct Param(Arc<ParamInner>);

impl std::fmt::Debug for Param {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Param({} {} {:?}{})",
            self.0.name,
            self.0.shape,
            self.0.kind,
            if self.is_frozen() { ", frozen" } else { "" }
        )
    }
}

impl Param {
    fn new(name: String, kind: ParamKind, value: Tensor) -> Param {
        let id = next_id();
        let shape = value.shape;
        Param(Arc::new(ParamInner {
            name,
            kind,
            shape,
            value: RwLock::new(value.detach()),
            frozen: AtomicBool::new(false),
            leaf: Arc::new(Node::leaf(id, shape)),
            batch_norm: false,
            integer: false,
        }))
    }

    /// The unique id under which gradients of this parameter are reported.
    pub fn id(&self) -> u64 {
        self.0.leaf.id
    }

    /// The full dotted name, e.g. `layer1.0.bn1.weight`.
    pub fn name(&self) -> &str {
        &self.0.name
    }

    /// The shape (fixed at creation).
    pub fn shape(&self) -> &Shape {
        &self.0.shape
    }

    /// The number of elements.
    pub fn numel(&self) -> usize {
        self.0.shape.numel()
    }

    /// Trainable parameter or buffer.
    pub fn kind(&self) -> ParamKind {
        self.0.kind
    }

    /// Whether this parameter belongs to a BatchNorm layer (EMA copies these instead of
    /// averaging them, as Diffusion Policy's EMAModel does).
    pub fn in_batch_norm(&self) -> bool {
        self.0.batch_norm
    }

    /// Whether the value is an integer counter stored as `i64` in checkpoints (BatchNorm's
    /// `num_batches_tracked`).
    pub fn is_integer(&self) -> bool {
        self.0.integer
    }

    /// Whether gradients are currently disabled for this parameter.
    pub fn is_frozen(&self) -> bool {
        self.0.frozen.load(Ordering::Relaxed)
    }

    /// Freezes (`true`) or unfreezes this parameter. A frozen parameter's value is a plain
    /// tensor: nothing computed from it records gradients.
    pub fn set_frozen(&self, frozen: bool) {
        self.0.frozen.store(frozen, Ordering::Relaxed);
    }

    /// Whether [`Param::value`] currently returns a gradient leaf.
    pub fn requires_grad(&self) -> bool {
        self.0.kind == ParamKind::Trainable && !self.is_frozen()
    }

    /// The current value; a gradient leaf if the parameter is trainable and not frozen.
    pub fn value(&self) -> Tensor {
        let t = self.detached();
        if self.requires_grad() {
            Tensor {
                data: t.data,
                shape: t.shape,
                node: Some(self.0.leaf.clone()),
            }
        } else {
            t
        }
    }

    /// The current value without a grad node.
    pub fn detached(&self) -> Tensor {
        match self.0.value.read() {
            Ok(g) => g.clone(),
            Err(poisoned) => poisoned.into_inner().clone(),
        }
    }

    /// Replaces the value; the shape must match.
    pub fn set(&self, value: &Tensor) -> Result<()> {
        if value.shape != self.0.shape {
            return Err(TensorError::Param {
                name: self.0.name.clone(),
                msg: format!(
                    "new value of shape {} does not match the parameter's {}",
                    value.shape, self.0.shape
                ),
            });
        }
        let v = value.detach();
        match self.0.value.write() {
            Ok(mut g) => *g = v,
            Err(poisoned) => *poisoned.into_inner() = v,
        }
        Ok(())
    }

    /// Replaces the value from raw data of the right length.
    pub fn set_data(&self, data: Vec<f32>) -> Result<()> {
        if data.len() != self.numel() {
            return Err(TensorError::Param {
                name: self.0.name.clone(),
                msg: format!("{} values do not fill shape {}", data.len(), self.0.shape),
            });
        }
        self.set(&Tensor::from_parts(data, self.0.shape))
    }

    /// Changes the value in place through `f` (which sees every element, in order); the data is
    /// copied first only if another tensor still shares it, so tensors taken from this
    /// parameter earlier keep their values. Returns what `f` returns.
    pub(crate) fn update_data<R>(&self, f: impl FnOnce(&mut [f32]) -> R) -> R {
        let mut g = match self.0.value.write() {
            Ok(g) => g,
            Err(poisoned) => poisoned.into_inner(),
        };
        f(std::sync::Arc::make_mut(&mut g.data).as_mut_slice())
    }

    /// Whether `self` and `other` are the same parameter (not merely equal values).
    pub fn same(&self, other: &Param) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

struct StoreInner {
    params: Vec<Param>,
    index: HashMap<String, usize>,
    rng: Rng,
}

/// All parameters and buffers of a model, by name, in creation order.
///
/// Cheap to clone (shared). Parameters are created through [`ParamStore::root`]'s
/// [`VarBuilder`]; initial values are drawn from the store's seeded [`Rng`] in creation order,
/// so the same seed and the same construction code give bit-identical models.
///
/// ```
/// use poco_tensor::{ParamStore, nn::Linear};
/// let store = ParamStore::new(0);
/// let vb = store.root();
/// let enc = Linear::new(&vb.pp("encoder"), 4, 8).unwrap();
/// let head = Linear::new(&vb.pp("head"), 8, 2).unwrap();
/// assert_eq!(store.names(), ["encoder.weight", "encoder.bias", "head.weight", "head.bias"]);
/// store.freeze("encoder").unwrap();
/// assert_eq!(store.trainable().len(), 2);
/// # let _ = (enc, head);
/// ```
#[derive(Clone)]
pub struct ParamStore(Arc<Mutex<StoreInner>>);

impl std::fmt::Debug for ParamStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ParamStore({} tensors)", self.lock().params.len())
    }
}

/// Whether `name` is `prefix` itself or lies under it (`prefix.…`); the empty prefix
/// matches everything.
pub(crate) fn under_prefix(name: &str, prefix: &str) -> bool {
    prefix.is_empty()
        || name == prefix
        || (name.len() > prefix.len()
            && name.starts_with(prefix)
            && name.as_bytes()[prefix.len()] == b'.')
}

impl ParamStore {
    /// An empty store whose initialisers draw from `Rng::new(seed)`.
    pub fn new(seed: u64) -> ParamStore {
        ParamStore(Arc::new(Mutex::new(StoreInner {
            params: Vec::new(),
            index: HashMap::new(),
            rng: Rng::new(seed),
        })))
    }

    fn lock(&self) -> MutexGuard<'_, StoreInner> {
        match self.0.lock() {
            Ok(g) => g,
            Err(poisoned) => poisoned.into_inner(),
        }
    }

    /// The builder for top-level names (empty prefix).
    pub fn root(&self) -> VarBuilder {
        VarBuilder {
            store: self.clone(),
            prefix: String::new(),
        }
    }

    /// The parameter or buffer with this full name.
    pub fn get(&self, name: &str) -> Option<Param> {
        let g = self.lock();
        g.index.get(name).map(|&i| g.params[i].clone())
    }

    /// Every parameter and buffer, in creation order.
    pub fn all(&self) -> Vec<Param> {
        self.lock().params.clone()
    }

    /// Every name, in creation order.
    pub fn names(&self) -> Vec<String> {
        self.lock()
            .params
            .iter()
            .map(|p| p.name().to_string())
            .collect()
    }

    /// Trainable parameters that are not frozen (what an optimiser should step), in creation
    /// order.
    pub fn trainable(&self) -> Vec<Param> {
        self.lock()
            .params
            .iter()
            .filter(|p| p.requires_grad())
            .cloned()
            .collect()
    }

    /// Every parameter and buffer whose name lies under `prefix` (see [`ParamStore::freeze`]).
    pub fn under(&self, prefix: &str) -> Vec<Param> {
        self.lock()
            .params
            .iter()
            .filter(|p| under_prefix(p.name(), prefix))
            .cloned()
            .collect()
    }

    /// Freezes every trainable parameter named `prefix` or `prefix.…` (e.g. `"pose_estimator"`)
    /// and returns how many; fails if nothing matches, which is almost always a typo.
    pub fn freeze(&self, prefix: &str) -> Result<usize> {
        self.set_frozen(prefix, true)
    }

    /// Undoes [`ParamStore::freeze`] for everything under `prefix`.
    pub fn unfreeze(&self, prefix: &str) -> Result<usize> {
        self.set_frozen(prefix, false)
    }

    fn set_frozen(&self, prefix: &str, frozen: bool) -> Result<usize> {
        let ps = self.under(prefix);
        let mut n = 0;
        for p in ps.iter().filter(|p| p.kind() == ParamKind::Trainable) {
            p.set_frozen(frozen);
            n += 1;
        }
        if n == 0 {
            return Err(TensorError::Param {
                name: prefix.to_string(),
                msg: "no trainable parameter lies under this prefix".into(),
            });
        }
        Ok(n)
    }

    /// The number of trainable elements (frozen ones included, buffers excluded).
    pub fn num_parameters(&self) -> usize {
        self.lock()
            .params
            .iter()
            .filter(|p| p.kind() == ParamKind::Trainable)
            .map(|p| p.numel())
            .sum()
    }

    /// Copies every value (parameters and buffers) from `other`, which must hold exactly the
    /// same names and shapes (e.g. a second instance of the same model).
    pub fn copy_from(&self, other: &ParamStore) -> Result<()> {
        let mine = self.all();
        let theirs = other.all();
        if mine.len() != theirs.len() {
            return Err(TensorError::Param {
                name: String::new(),
                msg: format!(
                    "copy_from: stores hold {} and {} tensors",
                    mine.len(),
                    theirs.len()
                ),
            });
        }
        for p in &mine {
            let Some(q) = other.get(p.name()) else {
                return Err(TensorError::Param {
                    name: p.name().to_string(),
                    msg: "copy_from: missing in the source store".into(),
                });
            };
            p.set(&q.detached())?;
        }
        Ok(())
    }

    fn insert(
        &self,
        name: String,
        kind: ParamKind,
        shape: &[usize],
        init: Init,
        tags: (bool, bool),
    ) -> Result<Param> {
        let s = Shape::new(shape).map_err(|e| TensorError::Param {
            name: name.clone(),
            msg: e.to_string(),
        })?;
        let mut g = self.lock();
        if g.index.contains_key(&name) {
            return Err(TensorError::Param {
                name,
                msg: "already exists in this store (two layers built under the same prefix?)"
                    .into(),
            });
        }
        let mut data = vec![0.0f32; s.numel()];
        init.fill(&mut data, &mut g.rng);
        let mut p = Param::new(name.clone(), kind, Tensor::from_parts(data, s));
        if let Some(inner) = Arc::get_mut(&mut p.0) {
            inner.batch_norm = tags.0;
            inner.integer = tags.1;
        }
        let i = g.params.len();
        g.params.push(p.clone());
        g.index.insert(name, i);
        Ok(p)
    }

    /// A fresh generator forked from the store's (for layers that need randomness at run
    /// time, such as dropout).
    pub fn fork_rng(&self) -> Rng {
        self.lock().rng.fork()
    }
}

/// Creates parameters under a dotted name prefix in a [`ParamStore`].
///
/// `vb.pp("layer1").pp("0")` is the builder for `layer1.0.*`. Layers take a `&VarBuilder`
/// and create their tensors with [`VarBuilder::param`] / [`VarBuilder::buffer`].
#[derive(Clone, Debug)]
pub struct VarBuilder {
    store: ParamStore,
    prefix: String,
}

impl VarBuilder {
    /// The builder for the sub-prefix `name` ("push prefix").
    pub fn pp(&self, name: impl std::fmt::Display) -> VarBuilder {
        VarBuilder {
            store: self.store.clone(),
            prefix: self.path(&name.to_string()),
        }
    }

    /// The current prefix ("" at the root).
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The full name of `name` under this prefix.
    pub fn path(&self, name: &str) -> String {
        if self.prefix.is_empty() {
            name.to_string()
        } else {
            format!("{}.{name}", self.prefix)
        }
    }

    /// The store this builder writes into.
    pub fn store(&self) -> &ParamStore {
        &self.store
    }

    /// Creates a trainable parameter `prefix.name`.
    pub fn param(&self, name: &str, shape: &[usize], init: Init) -> Result<Param> {
        self.store.insert(
            self.path(name),
            ParamKind::Trainable,
            shape,
            init,
            (false, false),
        )
    }

    /// Creates a buffer `prefix.name` (saved in checkpoints, no gradient).
    pub fn buffer(&self, name: &str, shape: &[usize], init: Init) -> Result<Param> {
        self.store.insert(
            self.path(name),
            ParamKind::Buffer,
            shape,
            init,
            (false, false),
        )
    }

    /// Creates a BatchNorm tensor (trainable affine or buffer), tagged so EMA copies it and,
    /// for `integer`, checkpoints store it as `i64`.
    pub(crate) fn batch_norm_tensor(
        &self,
        name: &str,
        kind: ParamKind,
        shape: &[usize],
        init: Init,
        integer: bool,
    ) -> Result<Param> {
        self.store
            .insert(self.path(name), kind, shape, init, (true, integer))
    }

    /// A fresh generator forked from the store's.
    pub fn fork_rng(&self) -> Rng {
        self.store.fork_rng()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefix_matching_respects_name_boundaries() {
        assert!(under_prefix("layer1.0.weight", "layer1"));
        assert!(under_prefix("layer1", "layer1"));
        assert!(!under_prefix("layer10.weight", "layer1"));
        assert!(under_prefix("anything", ""));
    }

    #[test]
    fn duplicate_names_are_rejected_with_the_name() {
        let s = ParamStore::new(0);
        let vb = s.root().pp("a");
        vb.param("w", &[2], Init::Zeros).unwrap();
        let e = vb.param("w", &[2], Init::Zeros).unwrap_err().to_string();
        assert!(e.contains("a.w"), "{e}");
    }

    #[test]
    fn frozen_parameter_value_does_not_track_gradients() {
        let s = ParamStore::new(0);
        let p = s.root().param("w", &[3], Init::Ones).unwrap();
        assert!(p.value().tracks_grad());
        s.freeze("w").unwrap();
        assert!(!p.value().tracks_grad());
        assert!(s.trainable().is_empty());
        assert!(s.freeze("nothing").is_err());
    }

    #[test]
    fn same_seed_builds_identical_parameters() {
        let make = || {
            let s = ParamStore::new(11);
            s.root()
                .param(
                    "w",
                    &[5],
                    Init::Normal {
                        mean: 0.0,
                        std: 1.0,
                    },
                )
                .unwrap()
        };
        assert!(make().detached().bit_eq(&make().detached()));
    }

    #[test]
    fn set_rejects_wrong_shape_naming_the_parameter() {
        let s = ParamStore::new(0);
        let p = s
            .root()
            .pp("fc")
            .param("weight", &[2, 3], Init::Zeros)
            .unwrap();
        let e = p
            .set(&Tensor::zeros(&[3, 2]).unwrap())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("fc.weight") && e.contains("[3, 2]") && e.contains("[2, 3]"),
            "{e}"
        );
    }
}
