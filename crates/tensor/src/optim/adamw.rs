//! AdamW with PyTorch semantics.

use crate::autograd::Gradients;
use crate::error::{Result, TensorError, arg_err};
use crate::param::Param;
use crate::tensor::Tensor;
use std::collections::HashMap;

/// AdamW hyper-parameters (defaults are PyTorch's `torch.optim.AdamW`: lr 1e-3,
/// betas (0.9, 0.999), eps 1e-8, weight decay 1e-2). Diffusion Policy trains with lr 1e-4,
/// betas (0.95, 0.999), weight decay 1e-6.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamWConfig {
    /// Learning rate γ (a schedule may change it between steps with [`AdamW::set_lr`]).
    pub lr: f64,
    /// β₁, the first-moment decay.
    pub beta1: f64,
    /// β₂, the second-moment decay.
    pub beta2: f64,
    /// ε added to the denominator.
    pub eps: f64,
    /// Decoupled weight decay λ.
    pub weight_decay: f64,
}

impl Default for AdamWConfig {
    fn default() -> AdamWConfig {
        AdamWConfig {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 1e-2,
        }
    }
}

impl AdamWConfig {
    fn validate(&self) -> Result<()> {
        let ok = |v: f64| v.is_finite();
        if !ok(self.lr) || self.lr < 0.0 {
            return arg_err(
                "AdamW",
                format!("lr must be finite and ≥ 0, got {}", self.lr),
            );
        }
        for (name, b) in [("beta1", self.beta1), ("beta2", self.beta2)] {
            if !ok(b) || !(0.0..1.0).contains(&b) {
                return arg_err("AdamW", format!("{name} must be in [0, 1), got {b}"));
            }
        }
        if !ok(self.eps) || self.eps < 0.0 {
            return arg_err(
                "AdamW",
                format!("eps must be finite and ≥ 0, got {}", self.eps),
            );
        }
        if !ok(self.weight_decay) || self.weight_decay < 0.0 {
            return arg_err(
                "AdamW",
                format!(
                    "weight_decay must be finite and ≥ 0, got {}",
                    self.weight_decay
                ),
            );
        }
        Ok(())
    }
}

#[derive(Clone, Debug)]
struct Moments {
    step: u64,
    exp_avg: Vec<f32>,
    exp_avg_sq: Vec<f32>,
}

/// AdamW (Loshchilov & Hutter), computed exactly as PyTorch's single-tensor implementation:
/// per parameter with gradient g at its step t,
///
/// ```text
/// θ ← θ·(1 − γλ)                       (decoupled weight decay)
/// m ← m + (1 − β₁)(g − m)              (lerp)
/// v ← β₂v + (1 − β₂)g²
/// θ ← θ − γ/(1 − β₁ᵗ) · m / (√v / √(1 − β₂ᵗ) + ε)
/// ```
///
/// Scalars are computed in f64 and applied in f32, as PyTorch does. A parameter without a
/// gradient in a step (unused, or frozen) is skipped and its step count does not advance.
///
/// ```
/// use poco_tensor::{ParamStore, Tensor, optim::{AdamW, AdamWConfig}, nn::{Linear, Module}};
/// let store = ParamStore::new(0);
/// let fc = Linear::new(&store.root().pp("fc"), 2, 1).unwrap();
/// let mut opt = AdamW::new(store.trainable(), AdamWConfig { lr: 1e-2, ..Default::default() }).unwrap();
/// let x = Tensor::ones(&[4, 2]).unwrap();
/// let loss = fc.forward(&x).unwrap().square().unwrap().mean_all().unwrap();
/// opt.step(&loss.backward().unwrap()).unwrap();
/// assert_eq!(opt.steps(), 1);
/// ```
#[derive(Clone, Debug)]
pub struct AdamW {
    params: Vec<Param>,
    config: AdamWConfig,
    state: HashMap<u64, Moments>,
    steps: u64,
}

impl AdamW {
    /// An optimiser over `params` (typically [`ParamStore::trainable`](crate::ParamStore::trainable)).
    pub fn new(params: Vec<Param>, config: AdamWConfig) -> Result<AdamW> {
        config.validate()?;
        Ok(AdamW {
            params,
            config,
            state: HashMap::new(),
            steps: 0,
        })
    }

    /// The hyper-parameters.
    pub fn config(&self) -> &AdamWConfig {
        &self.config
    }

    /// The current learning rate.
    pub fn lr(&self) -> f64 {
        self.config.lr
    }

    /// Sets the learning rate (for schedules).
    pub fn set_lr(&mut self, lr: f64) -> Result<()> {
        let c = AdamWConfig { lr, ..self.config };
        c.validate()?;
        self.config = c;
        Ok(())
    }

    /// How many times [`AdamW::step`] has run.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The parameters being optimised.
    pub fn params(&self) -> &[Param] {
        &self.params
    }

    /// One update of every parameter that has a gradient in `grads`.
    pub fn step(&mut self, grads: &Gradients) -> Result<()> {
        let c = self.config;
        // Checks and state first (in parameter order), then the element-wise updates, one
        // parameter per task on threads: each parameter's update reads and writes only its own
        // values, so the result does not depend on the thread count.
        let mut work: HashMap<u64, (&Param, &Tensor)> = HashMap::new();
        for p in &self.params {
            let Some(g) = grads.get(p) else { continue };
            if g.shape() != p.shape() {
                return Err(TensorError::Param {
                    name: p.name().to_string(),
                    msg: format!("gradient {} does not match shape {}", g.shape(), p.shape()),
                });
            }
            let n = p.numel();
            let st = self.state.entry(p.id()).or_insert_with(|| Moments {
                step: 0,
                exp_avg: vec![0.0; n],
                exp_avg_sq: vec![0.0; n],
            });
            st.step += 1;
            work.insert(p.id(), (p, g));
        }
        let jobs: Vec<(&Param, &Tensor, &mut Moments)> = self
            .state
            .iter_mut()
            .filter_map(|(id, st)| work.get(id).map(|&(p, g)| (p, g, st)))
            .collect();
        let total: usize = jobs.iter().map(|(p, _, _)| p.numel()).sum();
        let update_one = |(p, g, st): (&Param, &Tensor, &mut Moments)| -> Result<()> {
            let t = st.step as f64;
            let bias_correction1 = 1.0 - c.beta1.powf(t);
            let bias_correction2 = 1.0 - c.beta2.powf(t);
            let k = AdamWStep {
                decay: (1.0 - c.lr * c.weight_decay) as f32,
                w1: (1.0 - c.beta1) as f32,
                beta2: c.beta2 as f32,
                w2: (1.0 - c.beta2) as f32,
                bc2_sqrt: bias_correction2.sqrt() as f32,
                eps: c.eps as f32,
                step_size: (c.lr / bias_correction1) as f32,
            };
            // In place (the value is copied first only if another tensor still shares it).
            p.update_data(|theta| {
                adamw_update(theta, &mut st.exp_avg, &mut st.exp_avg_sq, g.data(), &k)
            });
            Ok(())
        };
        if total >= 1 << 16 && rayon::current_num_threads() > 1 {
            use rayon::prelude::*;
            jobs.into_par_iter().try_for_each(update_one)?;
        } else {
            jobs.into_iter().try_for_each(update_one)?;
        }
        self.steps += 1;
        Ok(())
    }

    /// The optimiser state as named tensors, for checkpoints: for each parameter `name` with
    /// state, `name.exp_avg`, `name.exp_avg_sq` and `name.step` (the count as `[high, low]`, see below), plus
    /// `__steps__`. Use [`AdamW::load_state_tensors`] to restore.
    pub fn state_tensors(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        for p in &self.params {
            if let Some(st) = self.state.get(&p.id()) {
                let s = *p.shape();
                out.push((
                    format!("{}.exp_avg", p.name()),
                    Tensor::from_parts(st.exp_avg.clone(), s),
                ));
                out.push((
                    format!("{}.exp_avg_sq", p.name()),
                    Tensor::from_parts(st.exp_avg_sq.clone(), s),
                ));
                out.push((format!("{}.step", p.name()), step_tensor(st.step)));
            }
        }
        out.push(("__steps__".to_string(), step_tensor(self.steps)));
        out
    }

    /// Restores state saved by [`AdamW::state_tensors`]; every name must belong to one of
    /// this optimiser's parameters with the right shape.
    pub fn load_state_tensors(&mut self, tensors: &[(String, Tensor)]) -> Result<()> {
        let by_name: HashMap<&str, &Tensor> =
            tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
        let mut state = HashMap::new();
        let mut used = 1usize;
        for p in &self.params {
            let get = |suffix: &str| {
                by_name
                    .get(format!("{}.{suffix}", p.name()).as_str())
                    .copied()
            };
            match (get("exp_avg"), get("exp_avg_sq"), get("step")) {
                (None, None, None) => continue,
                (Some(m), Some(v), Some(s)) => {
                    for (what, t) in [("exp_avg", m), ("exp_avg_sq", v)] {
                        if t.shape() != p.shape() {
                            return Err(TensorError::Param {
                                name: format!("{}.{what}", p.name()),
                                msg: format!(
                                    "optimiser state {} does not match the parameter's {}",
                                    t.shape(),
                                    p.shape()
                                ),
                            });
                        }
                        if !t.all_finite() {
                            return Err(TensorError::Param {
                                name: format!("{}.{what}", p.name()),
                                msg: "the optimiser state holds NaN or infinite values".into(),
                            });
                        }
                    }
                    state.insert(
                        p.id(),
                        Moments {
                            step: read_step(&format!("{}.step", p.name()), s)?,
                            exp_avg: m.to_vec(),
                            exp_avg_sq: v.to_vec(),
                        },
                    );
                    used += 3;
                }
                _ => {
                    return Err(TensorError::Param {
                        name: p.name().to_string(),
                        msg: "optimiser state is incomplete (needs exp_avg, exp_avg_sq and step)"
                            .into(),
                    });
                }
            }
        }
        let steps = match by_name.get("__steps__") {
            Some(t) => read_step("__steps__", t)?,
            None => {
                return Err(TensorError::Param {
                    name: "__steps__".into(),
                    msg: "missing from the optimiser state".into(),
                });
            }
        };
        if used != tensors.len() {
            let known: std::collections::HashSet<String> = self
                .params
                .iter()
                .flat_map(|p| {
                    ["exp_avg", "exp_avg_sq", "step"].map(|s| format!("{}.{s}", p.name()))
                })
                .chain(["__steps__".to_string()])
                .collect();
            let extra = tensors
                .iter()
                .find(|(n, _)| !known.contains(n))
                .map(|(n, _)| n.clone())
                .unwrap_or_default();
            return Err(TensorError::Param {
                name: extra,
                msg: "optimiser state for a parameter this optimiser does not hold".into(),
            });
        }
        self.state = state;
        self.steps = steps;
        Ok(())
    }
}

/// A step count as a tensor `[high, low]` with `step = high·2²⁴ + low`: both halves are
/// integers below 2²⁴, which f32 holds exactly (counts up to 2⁴⁸).
/// The per-step constants of [`adamw_update`].
struct AdamWStep {
    decay: f32,
    w1: f32,
    beta2: f32,
    w2: f32,
    bc2_sqrt: f32,
    eps: f32,
    step_size: f32,
}

/// One AdamW update of a parameter's values, moments and gradient, element by element.
///
/// Zipped slices without bounds checks, so the loop vectorises; it is dispatched to the widest
/// vector unit (the default x86-64 target would run it four lanes wide). It has no fused
/// multiply-adds, and sqrt and division are correctly rounded in every lane, so every
/// instruction set gives the scalar loop's bits.
#[inline(always)]
fn adamw_kernel<const FMA: bool>(
    theta: &mut [f32],
    exp_avg: &mut [f32],
    exp_avg_sq: &mut [f32],
    grad: &[f32],
    k: &AdamWStep,
) {
    for (((t, m), v), &g) in theta
        .iter_mut()
        .zip(exp_avg.iter_mut())
        .zip(exp_avg_sq.iter_mut())
        .zip(grad)
    {
        *t *= k.decay;
        // torch.lerp: weight < 0.5 → start + w·(end − start), else end − (end − start)(1 − w).
        *m = if k.w1 < 0.5 {
            *m + k.w1 * (g - *m)
        } else {
            g - (g - *m) * (1.0 - k.w1)
        };
        *v = *v * k.beta2 + k.w2 * g * g;
        let denom = v.sqrt() / k.bc2_sqrt + k.eps;
        *t += -k.step_size * (*m / denom);
    }
}

crate::simd_dispatch!(fn adamw_update(
    theta: &mut [f32],
    exp_avg: &mut [f32],
    exp_avg_sq: &mut [f32],
    grad: &[f32],
    k: &AdamWStep,
) => adamw_kernel);

fn step_tensor(step: u64) -> Tensor {
    let hi = (step >> 24) as f32;
    let lo = (step & ((1 << 24) - 1)) as f32;
    Tensor::from_parts(vec![hi, lo], crate::shape::Shape::vector(2))
}

fn read_step(name: &str, t: &Tensor) -> Result<u64> {
    let bad = |msg: String| TensorError::Param {
        name: name.to_string(),
        msg,
    };
    if t.shape() != &[2] {
        return Err(bad(format!(
            "a step count is stored as [high, low], got shape {}",
            t.shape()
        )));
    }
    let lim = (1u64 << 24) as f32;
    let (hi, lo) = (t.data()[0], t.data()[1]);
    for v in [hi, lo] {
        if v.is_nan() || v < 0.0 || v.fract() != 0.0 || v >= lim {
            return Err(bad(format!("[{hi}, {lo}] is not a valid step count")));
        }
    }
    Ok(((hi as u64) << 24) | lo as u64)
}
