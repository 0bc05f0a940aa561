//! Spatial softmax keypoints (robomimic's `SpatialSoftmax`).

use crate::error::{Result, arg_err, shape_err};
use crate::nn::{Conv2d, ConvConfig, Module};
use crate::param::{Init, Param, VarBuilder};
use crate::tensor::Tensor;

/// Spatial soft-argmax (Levine et al. 2016; robomimic `SpatialSoftmax`), the pooling of
/// Diffusion Policy's image encoder.
///
/// A 1×1 convolution `nets` maps the `[B, C, H, W]` feature map to K keypoint maps; each map
/// is flattened, divided by the temperature τ and soft-maxed over the H·W positions, and the
/// expected position is returned: `[B, K, 2]` holding (𝔼x, 𝔼y) in [−1, 1], with x running
/// along W and y along H (`pos_x`, `pos_y` are `linspace(−1, 1)` grids, stored as buffers
/// `[1, H·W]` as robomimic registers them).
///
/// τ is the parameter (or buffer, if not learnable) `temperature` `[1]`, initialised to the
/// given value; robomimic's default is 1.0, not learnable.
///
/// ```
/// use poco_tensor::{ParamStore, Tensor, nn::{Module, SpatialSoftmax}};
/// let store = ParamStore::new(0);
/// let ss = SpatialSoftmax::new(&store.root().pp("pool"), 8, 3, 3, 32, 1.0, false).unwrap();
/// let kp = ss.forward(&Tensor::zeros(&[2, 8, 3, 3]).unwrap()).unwrap();
/// assert_eq!(kp.dims(), &[2, 32, 2]);
/// ```
#[derive(Clone, Debug)]
pub struct SpatialSoftmax {
    nets: Conv2d,
    temperature: Param,
    pos_x: Param,
    pos_y: Param,
    num_kp: usize,
    h: usize,
    w: usize,
}

impl SpatialSoftmax {
    /// A spatial softmax over `[B, channels, h, w]` feature maps with `num_kp` keypoints.
    pub fn new(
        vb: &VarBuilder,
        channels: usize,
        h: usize,
        w: usize,
        num_kp: usize,
        temperature: f32,
        learnable_temperature: bool,
    ) -> Result<SpatialSoftmax> {
        if h == 0 || w == 0 || num_kp == 0 {
            return arg_err(
                "SpatialSoftmax",
                "feature map size and keypoint count must be positive",
            );
        }
        if temperature.is_nan() || temperature <= 0.0 || temperature.is_infinite() {
            return arg_err(
                "SpatialSoftmax",
                format!("temperature must be positive, got {temperature}"),
            );
        }
        let nets = Conv2d::new(&vb.pp("nets"), channels, num_kp, 1, ConvConfig::default())?;
        let temperature = if learnable_temperature {
            vb.param("temperature", &[1], Init::Constant(temperature))?
        } else {
            vb.buffer("temperature", &[1], Init::Constant(temperature))?
        };
        let lin = |n: usize, i: usize| {
            if n == 1 {
                -1.0
            } else {
                -1.0 + 2.0 * i as f32 / (n - 1) as f32
            }
        };
        let px: Vec<f32> = (0..h * w).map(|p| lin(w, p % w)).collect();
        let py: Vec<f32> = (0..h * w).map(|p| lin(h, p / w)).collect();
        let pos_x = vb.buffer("pos_x", &[1, h * w], Init::Zeros)?;
        pos_x.set_data(px)?;
        let pos_y = vb.buffer("pos_y", &[1, h * w], Init::Zeros)?;
        pos_y.set_data(py)?;
        Ok(SpatialSoftmax {
            nets,
            temperature,
            pos_x,
            pos_y,
            num_kp,
            h,
            w,
        })
    }

    /// The number of keypoints K.
    pub fn num_keypoints(&self) -> usize {
        self.num_kp
    }
}

impl Module for SpatialSoftmax {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        if x.rank() != 4 || x.dims()[2] != self.h || x.dims()[3] != self.w {
            return shape_err(
                "SpatialSoftmax",
                format!("expects [B, C, {}, {}], got {}", self.h, self.w, x.shape()),
            );
        }
        let b = x.dims()[0];
        let f = self
            .nets
            .forward(x)?
            .reshape(&[b * self.num_kp, self.h * self.w])?;
        let att = f.div(&self.temperature.value())?.softmax(1)?;
        let ex = att.mul(&self.pos_x.value())?.sum(&[1], true)?;
        let ey = att.mul(&self.pos_y.value())?.sum(&[1], true)?;
        Tensor::concat(&[&ex, &ey], 1)?.reshape(&[b, self.num_kp, 2])
    }
}
