//! A chain of layers.

use crate::error::Result;
use crate::nn::{Mode, ModuleT};
use crate::tensor::Tensor;

/// Layers applied one after another (PyTorch `nn.Sequential`). Parameter names are the
/// caller's: build each layer under `vb.pp(i)` to get PyTorch's `0.weight`, `1.weight`, ….
///
/// ```
/// use poco_tensor::{ParamStore, Tensor, nn::{Activation, Linear, Mode, ModuleT, Sequential}};
/// let store = ParamStore::new(0);
/// let vb = store.root().pp("mlp");
/// let mlp = Sequential::new()
///     .add(Linear::new(&vb.pp(0), 3, 8).unwrap())
///     .add(Activation::Relu)
///     .add(Linear::new(&vb.pp(2), 8, 1).unwrap());
/// let y = mlp.forward_t(&Tensor::zeros(&[5, 3]).unwrap(), Mode::Eval).unwrap();
/// assert_eq!(y.dims(), &[5, 1]);
/// assert_eq!(store.names()[2], "mlp.2.weight");
/// ```
#[derive(Default)]
pub struct Sequential {
    layers: Vec<Box<dyn ModuleT>>,
}

impl std::fmt::Debug for Sequential {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Sequential({} layers)", self.layers.len())
    }
}

impl Sequential {
    /// An empty chain (the identity).
    pub fn new() -> Sequential {
        Sequential { layers: Vec::new() }
    }

    /// Appends a layer.
    #[allow(clippy::should_implement_trait)]
    pub fn add<M: ModuleT + 'static>(mut self, layer: M) -> Sequential {
        self.layers.push(Box::new(layer));
        self
    }

    /// Appends a function of the tensor as a layer (e.g. `|x| x.flatten_from(1)`).
    pub fn add_fn<F>(self, f: F) -> Sequential
    where
        F: Fn(&Tensor) -> Result<Tensor> + Send + Sync + 'static,
    {
        self.add(FnLayer(f))
    }

    /// The number of layers.
    pub fn len(&self) -> usize {
        self.layers.len()
    }

    /// Whether the chain is empty.
    pub fn is_empty(&self) -> bool {
        self.layers.is_empty()
    }
}

struct FnLayer<F>(F);

impl<F> ModuleT for FnLayer<F>
where
    F: Fn(&Tensor) -> Result<Tensor> + Send + Sync,
{
    fn forward_t(&self, x: &Tensor, _mode: Mode) -> Result<Tensor> {
        (self.0)(x)
    }
}

impl ModuleT for Sequential {
    fn forward_t(&self, x: &Tensor, mode: Mode) -> Result<Tensor> {
        let mut h = x.clone();
        for l in &self.layers {
            h = l.forward_t(&h, mode)?;
        }
        Ok(h)
    }
}
