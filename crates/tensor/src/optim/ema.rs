//! Exponential moving average of parameters, as Diffusion Policy's `EMAModel`.

use crate::error::{Result, TensorError, arg_err};
use crate::param::{Param, ParamKind, ParamStore};
use crate::tensor::Tensor;
use std::collections::HashMap;

/// EMA warm-up settings (defaults are Diffusion Policy's: power 0.75, inv_gamma 1,
/// update_after_step 0, decay clamped to [0, 0.9999]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EmaConfig {
    /// Exponent of the warm-up.
    pub power: f64,
    /// Inverse multiplicative factor of the warm-up.
    pub inv_gamma: f64,
    /// Steps before the average starts to move away from a plain copy.
    pub update_after_step: u64,
    /// Lower clamp of the decay.
    pub min_value: f64,
    /// Upper clamp of the decay.
    pub max_value: f64,
}

impl Default for EmaConfig {
    fn default() -> EmaConfig {
        EmaConfig {
            power: 0.75,
            inv_gamma: 1.0,
            update_after_step: 0,
            min_value: 0.0,
            max_value: 0.9999,
        }
    }
}

/// A shadow copy of a model's parameters, averaged after every optimiser step.
///
/// At the k-th call of [`Ema::step`] (k = 0, 1, …) the decay is, as in Diffusion Policy's
/// `EMAModel.get_decay`,
///
/// ```text
/// s = max(0, k − update_after_step − 1)
/// decay = 0                                              if s = 0
///       = clamp(1 − (1 + s/inv_gamma)^(−power), min, max) otherwise
/// ```
///
/// (so the first two calls copy the weights, the third uses 1 − 2^−0.75 ≈ 0.405), and each
/// trainable parameter becomes `shadow·decay + θ·(1 − decay)`. As in `EMAModel`, BatchNorm
/// parameters and frozen parameters are copied, not averaged. Buffers (BatchNorm running
/// statistics) are copied too; `EMAModel` leaves the EMA copy's buffers at their initial
/// values, which only matters for BatchNorm models and is almost certainly not intended.
///
/// ```
/// use poco_tensor::{ParamStore, Init, optim::{Ema, EmaConfig}};
/// let store = ParamStore::new(0);
/// let w = store.root().param("w", &[1], Init::Zeros).unwrap();
/// let mut ema = Ema::new(&store, EmaConfig::default()).unwrap();
/// assert_eq!(ema.decay_at(0), 0.0);
/// assert!((ema.decay_at(2) - (1.0 - 2f64.powf(-0.75))).abs() < 1e-12);
/// w.set_data(vec![1.0]).unwrap();
/// ema.step().unwrap();                      // decay 0: copies
/// assert_eq!(ema.shadow("w").unwrap().to_vec(), vec![1.0]);
/// ```
#[derive(Clone, Debug)]
pub struct Ema {
    config: EmaConfig,
    params: Vec<Param>,
    shadow: HashMap<String, Vec<f32>>,
    optimization_step: u64,
    decay: f64,
}

impl Ema {
    /// A shadow of every parameter and buffer of `store`, starting as a copy.
    pub fn new(store: &ParamStore, config: EmaConfig) -> Result<Ema> {
        let ok = |v: f64| v.is_finite();
        if !ok(config.power) || !ok(config.inv_gamma) || config.inv_gamma <= 0.0 {
            return arg_err("Ema", "power must be finite and inv_gamma positive");
        }
        if !(0.0..=1.0).contains(&config.min_value)
            || !(0.0..=1.0).contains(&config.max_value)
            || config.min_value > config.max_value
        {
            return arg_err("Ema", "needs 0 ≤ min_value ≤ max_value ≤ 1");
        }
        let params = store.all();
        let shadow = params
            .iter()
            .map(|p| (p.name().to_string(), p.detached().to_vec()))
            .collect();
        Ok(Ema {
            config,
            params,
            shadow,
            optimization_step: 0,
            decay: 0.0,
        })
    }

    /// The decay used at the k-th call of [`Ema::step`].
    pub fn decay_at(&self, k: u64) -> f64 {
        let c = &self.config;
        let s = k.saturating_sub(c.update_after_step).saturating_sub(1);
        if s == 0 {
            return 0.0;
        }
        let v = 1.0 - (1.0 + s as f64 / c.inv_gamma).powf(-c.power);
        v.min(c.max_value).max(c.min_value)
    }

    /// The decay used by the most recent [`Ema::step`].
    pub fn decay(&self) -> f64 {
        self.decay
    }

    /// How many times [`Ema::step`] has run.
    pub fn steps(&self) -> u64 {
        self.optimization_step
    }

    /// Folds the parameters' current values into the shadow.
    pub fn step(&mut self) -> Result<()> {
        self.decay = self.decay_at(self.optimization_step);
        let d = self.decay as f32;
        let w = (1.0 - self.decay) as f32;
        for p in &self.params {
            let Some(sh) = self.shadow.get_mut(p.name()) else {
                continue;
            };
            let v = p.detached();
            let copy = p.kind() == ParamKind::Buffer || p.in_batch_norm() || !p.requires_grad();
            if copy {
                sh.copy_from_slice(v.data());
            } else {
                for (s, &x) in sh.iter_mut().zip(v.data()) {
                    *s = *s * d + x * w;
                }
            }
        }
        self.optimization_step += 1;
        Ok(())
    }

    /// The averaged value of one parameter, by full name.
    pub fn shadow(&self, name: &str) -> Option<Tensor> {
        let p = self.params.iter().find(|p| p.name() == name)?;
        let v = self.shadow.get(name)?;
        Tensor::from_vec(v.clone(), p.shape()).ok()
    }

    /// Writes the averaged values into `target`, a store holding the same model (e.g. the
    /// evaluation copy); every name must exist there with the same shape.
    pub fn copy_into(&self, target: &ParamStore) -> Result<()> {
        for p in &self.params {
            let Some(q) = target.get(p.name()) else {
                return Err(TensorError::Param {
                    name: p.name().to_string(),
                    msg: "EMA target store has no tensor of this name".into(),
                });
            };
            if let Some(v) = self.shadow.get(p.name()) {
                q.set(&Tensor::from_vec(v.clone(), p.shape())?)?;
            }
        }
        Ok(())
    }

    /// The shadow as named tensors (for checkpoints), plus `__ema_steps__` as `[high, low]`.
    pub fn state_tensors(&self) -> Vec<(String, Tensor)> {
        let mut out: Vec<(String, Tensor)> = self
            .params
            .iter()
            .filter_map(|p| {
                let v = self.shadow.get(p.name())?;
                Some((
                    p.name().to_string(),
                    Tensor::from_vec(v.clone(), p.shape()).ok()?,
                ))
            })
            .collect();
        let s = self.optimization_step;
        out.push((
            "__ema_steps__".into(),
            Tensor::from_parts(
                vec![(s >> 24) as f32, (s & ((1 << 24) - 1)) as f32],
                crate::shape::Shape::vector(2),
            ),
        ));
        out
    }

    /// Restores a state saved by [`Ema::state_tensors`]; names and shapes must match.
    pub fn load_state_tensors(&mut self, tensors: &[(String, Tensor)]) -> Result<()> {
        let by: HashMap<&str, &Tensor> = tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
        let mut shadow = HashMap::new();
        for p in &self.params {
            let Some(t) = by.get(p.name()) else {
                return Err(TensorError::Param {
                    name: p.name().to_string(),
                    msg: "missing from the EMA state".into(),
                });
            };
            if t.shape() != p.shape() {
                return Err(TensorError::Param {
                    name: p.name().to_string(),
                    msg: format!(
                        "EMA state {} does not match the parameter's {}",
                        t.shape(),
                        p.shape()
                    ),
                });
            }
            if !t.all_finite() {
                return Err(TensorError::Param {
                    name: p.name().to_string(),
                    msg: "the EMA state holds NaN or infinite values".into(),
                });
            }
            shadow.insert(p.name().to_string(), t.to_vec());
        }
        let Some(st) = by.get("__ema_steps__") else {
            return Err(TensorError::Param {
                name: "__ema_steps__".into(),
                msg: "missing from the EMA state".into(),
            });
        };
        let lim = (1u64 << 24) as f32;
        let d = st.data();
        if st.shape() != &[2]
            || d.iter()
                .any(|&v| v.is_nan() || v < 0.0 || v.fract() != 0.0 || v >= lim)
        {
            return Err(TensorError::Param {
                name: "__ema_steps__".into(),
                msg: format!("not a valid step count: {:?}", d),
            });
        }
        if tensors.len() != self.params.len() + 1 {
            return Err(TensorError::Param {
                name: String::new(),
                msg: format!(
                    "EMA state holds {} tensors, the model {} (+1 step count)",
                    tensors.len(),
                    self.params.len()
                ),
            });
        }
        self.shadow = shadow;
        self.optimization_step = ((d[0] as u64) << 24) | d[1] as u64;
        Ok(())
    }
}
