//! The structural similarity index (SSIM) of Wang, Bovik, Sheikh & Simoncelli (2004), as the
//! contact indicator of PoCoDP3's eq. 4 uses it.
//!
//! For two grey images `x`, `y` and a Gaussian window `w` (11×11, σ = 1.5, weights summing to 1)
//! at every position where it fits entirely inside the image ("valid" windows, no padding —
//! the border handling of pytorch-msssim, and of scikit-image which filters the padded image
//! and then discards the border), with local statistics
//! `μx = Σ w x`, `σx² = Σ w x² − μx²`, `σxy = Σ w x y − μx μy`,
//!
//! `SSIM = mean over windows of ((2 μx μy + C1)(2 σxy + C2)) / ((μx² + μy² + C1)(σx² + σy² + C2))`
//!
//! with `C1 = (K1 L)²`, `C2 = (K2 L)²`, `K1 = 0.01`, `K2 = 0.03` and data range `L = 1`.
//! Statistics are the plain weighted moments (no `N/(N−1)` sample-covariance correction: Wang
//! et al. and pytorch-msssim use none; scikit-image applies one unless
//! `use_sample_covariance=False`). Sums are taken in f64.
//!
//! Colour images are first reduced to grey with ITU-R BT.601 luma weights
//! (`Y = 0.299 R + 0.587 G + 0.114 B`, see [`LUMA_BT601`]).

use crate::error::{Result, TactileError};
use poco_types::TactileImage;

/// ITU-R BT.601 luma weights for `(R, G, B)`.
pub const LUMA_BT601: [f32; 3] = [0.299, 0.587, 0.114];

/// A single-channel image, row-major, values nominally in `[0, 1]`.
#[derive(Clone, Debug, PartialEq)]
pub struct GreyImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width · height` values, row after row.
    pub data: Vec<f32>,
}

impl GreyImage {
    /// A grey image from its values; fails when the count is wrong or a value is not finite.
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> Result<Self> {
        let img = Self {
            width,
            height,
            data,
        };
        img.validate("grey image")?;
        Ok(img)
    }

    /// The BT.601 luma of a tactile image ([`LUMA_BT601`]); fails on a wrong buffer size or a
    /// non-finite value.
    pub fn from_tactile(image: &TactileImage) -> Result<Self> {
        let n = image.width * image.height;
        if image.data.len() != 3 * n {
            return Err(TactileError::ImageShape {
                what: "tactile image",
                width: image.width,
                height: image.height,
                expected: 3 * n,
                got: image.data.len(),
            });
        }
        let (r, rest) = image.data.split_at(n);
        let (g, b) = rest.split_at(n);
        let data: Vec<f32> = (0..n)
            .map(|i| LUMA_BT601[0] * r[i] + LUMA_BT601[1] * g[i] + LUMA_BT601[2] * b[i])
            .collect();
        if let Some(index) = data.iter().position(|v| !v.is_finite()) {
            return Err(TactileError::NonFinite {
                what: "tactile image",
                index,
            });
        }
        Ok(Self {
            width: image.width,
            height: image.height,
            data,
        })
    }

    fn validate(&self, what: &'static str) -> Result<()> {
        let n = self.width * self.height;
        if self.data.len() != n {
            return Err(TactileError::ImageShape {
                what,
                width: self.width,
                height: self.height,
                expected: n,
                got: self.data.len(),
            });
        }
        if let Some(index) = self.data.iter().position(|v| !v.is_finite()) {
            return Err(TactileError::NonFinite { what, index });
        }
        Ok(())
    }
}

/// SSIM parameters. The defaults are Wang et al.'s.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SsimConfig {
    /// Side of the square Gaussian window, odd (default 11).
    pub window: usize,
    /// Standard deviation of the Gaussian window, pixels (default 1.5).
    pub sigma: f64,
    /// `K1` (default 0.01).
    pub k1: f64,
    /// `K2` (default 0.03).
    pub k2: f64,
    /// Dynamic range `L` of the pixel values (default 1, images in `[0, 1]`).
    pub data_range: f64,
}

impl Default for SsimConfig {
    fn default() -> Self {
        Self {
            window: 11,
            sigma: 1.5,
            k1: 0.01,
            k2: 0.03,
            data_range: 1.0,
        }
    }
}

/// An SSIM evaluator with its window precomputed.
///
/// ```
/// use poco_tactile::{GreyImage, Ssim};
/// let ssim = Ssim::wang();
/// let a = GreyImage::new(16, 16, (0..256).map(|i| (i % 7) as f32 / 7.0).collect()).unwrap();
/// assert!((ssim.compare(&a, &a).unwrap() - 1.0).abs() < 1e-12);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Ssim {
    config: SsimConfig,
    kernel: Vec<f64>,
}

impl Default for Ssim {
    fn default() -> Self {
        Self::wang()
    }
}

impl Ssim {
    /// Wang et al.'s SSIM: 11×11 Gaussian window with σ = 1.5, K1 = 0.01, K2 = 0.03, L = 1.
    pub fn wang() -> Self {
        let config = SsimConfig::default();
        Self {
            kernel: gaussian_kernel(config.window, config.sigma),
            config,
        }
    }

    /// SSIM with other parameters; fails on an even or zero window, or a non-positive σ, K or L.
    pub fn new(config: SsimConfig) -> Result<Self> {
        let bad = |reason: String| TactileError::InvalidParameter {
            what: "SSIM config",
            reason,
        };
        if config.window.is_multiple_of(2) {
            return Err(bad(format!("window must be odd, got {}", config.window)));
        }
        for (name, v) in [
            ("sigma", config.sigma),
            ("k1", config.k1),
            ("k2", config.k2),
            ("data_range", config.data_range),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(format!("{name} must be finite and > 0, got {v}")));
            }
        }
        Ok(Self {
            kernel: gaussian_kernel(config.window, config.sigma),
            config,
        })
    }

    /// The parameters.
    pub fn config(&self) -> &SsimConfig {
        &self.config
    }

    /// The normalised 1-D Gaussian window (the 2-D window is its outer product).
    pub fn kernel(&self) -> &[f64] {
        &self.kernel
    }

    /// Mean SSIM of two grey images of the same size over all valid window positions.
    pub fn compare(&self, a: &GreyImage, b: &GreyImage) -> Result<f64> {
        a.validate("first SSIM image")?;
        b.validate("second SSIM image")?;
        if a.width != b.width || a.height != b.height {
            return Err(TactileError::SizeMismatch {
                what: "SSIM images",
                a_width: a.width,
                a_height: a.height,
                b_width: b.width,
                b_height: b.height,
            });
        }
        let n = self.config.window;
        if a.width < n || a.height < n {
            return Err(TactileError::ImageTooSmall {
                what: "SSIM image",
                width: a.width,
                height: a.height,
                window: n,
            });
        }
        let (w, h) = (a.width, a.height);
        let x: Vec<f64> = a.data.iter().map(|&v| v as f64).collect();
        let y: Vec<f64> = b.data.iter().map(|&v| v as f64).collect();
        let xx: Vec<f64> = x.iter().map(|v| v * v).collect();
        let yy: Vec<f64> = y.iter().map(|v| v * v).collect();
        let xy: Vec<f64> = x.iter().zip(&y).map(|(p, q)| p * q).collect();
        let mu_x = filter_valid(&x, w, h, &self.kernel);
        let mu_y = filter_valid(&y, w, h, &self.kernel);
        let e_xx = filter_valid(&xx, w, h, &self.kernel);
        let e_yy = filter_valid(&yy, w, h, &self.kernel);
        let e_xy = filter_valid(&xy, w, h, &self.kernel);
        let c1 = (self.config.k1 * self.config.data_range).powi(2);
        let c2 = (self.config.k2 * self.config.data_range).powi(2);
        let mut sum = 0.0;
        for i in 0..mu_x.len() {
            let (mx, my) = (mu_x[i], mu_y[i]);
            let sxx = e_xx[i] - mx * mx;
            let syy = e_yy[i] - my * my;
            let sxy = e_xy[i] - mx * my;
            sum += ((2.0 * mx * my + c1) * (2.0 * sxy + c2))
                / ((mx * mx + my * my + c1) * (sxx + syy + c2));
        }
        Ok(sum / mu_x.len() as f64)
    }

    /// Mean SSIM of two tactile images, each reduced to BT.601 grey first.
    pub fn compare_images(&self, a: &TactileImage, b: &TactileImage) -> Result<f64> {
        self.compare(&GreyImage::from_tactile(a)?, &GreyImage::from_tactile(b)?)
    }
}

/// Wang et al.'s SSIM of two tactile images on their BT.601 grey levels.
pub fn ssim(a: &TactileImage, b: &TactileImage) -> Result<f64> {
    Ssim::wang().compare_images(a, b)
}

/// `g_i ∝ exp(−(i − n/2)² / (2σ²))` for `i = 0 … n−1`, normalised to sum 1.
fn gaussian_kernel(n: usize, sigma: f64) -> Vec<f64> {
    let r = (n / 2) as f64;
    let g: Vec<f64> = (0..n)
        .map(|i| (-(i as f64 - r).powi(2) / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = g.iter().sum();
    g.into_iter().map(|v| v / s).collect()
}

/// Separable "valid" correlation with `k` along rows then columns: output
/// `(w − n + 1) × (h − n + 1)`.
fn filter_valid(src: &[f64], w: usize, h: usize, k: &[f64]) -> Vec<f64> {
    let n = k.len();
    let (ow, oh) = (w + 1 - n, h + 1 - n);
    let mut rows = vec![0.0; h * ow];
    let mut out = vec![0.0; oh * ow];
    filter_valid_into(src, w, h, k, &mut rows, &mut out);
    out
}

/// [`filter_valid`] into zeroed buffers `rows` (`h × ow`) and `out` (`oh × ow`). Both passes add
/// the taps in order, tap by tap over a whole row (so the loops vectorise across the outputs),
/// each output summing `k[0]·s[0] + k[1]·s[1] + …` from zero in that order; dispatched to the
/// widest vector unit (no fused multiply-adds: every instruction set gives the same bits).
#[inline(always)]
fn filter_valid_kernel<const FMA: bool>(
    src: &[f64],
    w: usize,
    h: usize,
    k: &[f64],
    rows: &mut [f64],
    out: &mut [f64],
) {
    let n = k.len();
    let (ow, oh) = (w + 1 - n, h + 1 - n);
    for yy in 0..h {
        let line = &src[yy * w..(yy + 1) * w];
        let dst = &mut rows[yy * ow..(yy + 1) * ow];
        for (i, &ki) in k.iter().enumerate() {
            add_tap(dst, &line[i..i + ow], ki);
        }
    }
    for yy in 0..oh {
        let dst = &mut out[yy * ow..(yy + 1) * ow];
        for (i, &ki) in k.iter().enumerate() {
            add_tap(dst, &rows[(yy + i) * ow..(yy + i + 1) * ow], ki);
        }
    }
}

/// `dst += k·src`, element by element (one tap of [`filter_valid_kernel`]'s passes).
#[inline(always)]
fn add_tap(dst: &mut [f64], src: &[f64], k: f64) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d += k * s;
    }
}

poco_tensor::simd_dispatch!(fn filter_valid_into(
    src: &[f64],
    w: usize,
    h: usize,
    k: &[f64],
    rows: &mut [f64],
    out: &mut [f64],
) => filter_valid_kernel);

#[cfg(test)]
mod tests {
    use super::*;

    const C1: f64 = 1e-4;
    const C2: f64 = 9e-4;

    #[test]
    fn separable_filter_sums_each_output_in_tap_order_like_the_plain_loops() {
        let (w, h) = (23usize, 17usize);
        let src: Vec<f64> = pattern(w, h, 3).into_iter().map(f64::from).collect();
        let k = [0.1, 0.25, 0.3, 0.25, 0.1];
        let n = k.len();
        let (ow, oh) = (w + 1 - n, h + 1 - n);
        let got = filter_valid(&src, w, h, &k);
        for yy in 0..oh {
            for xx in 0..ow {
                // Rows then columns, each a sum from zero in tap order.
                let mut acc = 0.0f64;
                for (i, &ki) in k.iter().enumerate() {
                    let mut r = 0.0f64;
                    for (j, &kj) in k.iter().enumerate() {
                        r += kj * src[(yy + i) * w + xx + j];
                    }
                    acc += ki * r;
                }
                assert_eq!(got[yy * ow + xx].to_bits(), acc.to_bits(), "({xx}, {yy})");
            }
        }
    }

    /// A deterministic pseudo-random pattern in [0, 1] (a fixed LCG, independent of any crate).
    fn pattern(w: usize, h: usize, seed: u64) -> Vec<f32> {
        let mut s = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (0..w * h)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 40) as f32) / (1u64 << 24) as f32
            })
            .collect()
    }

    fn grey(w: usize, h: usize, data: Vec<f32>) -> GreyImage {
        GreyImage::new(w, h, data).unwrap()
    }

    #[test]
    fn ssim_of_identical_images_is_one() {
        let a = grey(30, 25, pattern(30, 25, 1));
        let s = Ssim::wang().compare(&a, &a).unwrap();
        assert!((s - 1.0).abs() < 1e-12, "{s}");
    }

    #[test]
    fn ssim_is_symmetric() {
        let a = grey(20, 20, pattern(20, 20, 2));
        let b = grey(20, 20, pattern(20, 20, 3));
        let ssim = Ssim::wang();
        let ab = ssim.compare(&a, &b).unwrap();
        let ba = ssim.compare(&b, &a).unwrap();
        assert_eq!(ab, ba);
        assert!(ab < 0.5);
    }

    #[test]
    fn ssim_of_two_constant_images_matches_the_hand_worked_value() {
        // One 11×11 window, μx = 0.5, μy = 0.75 (both exact in f32), no variance: the
        // structure term is C2/C2 = 1 and
        // SSIM = (2·0.5·0.75 + C1) / (0.5² + 0.75² + C1) = 0.7501 / 0.8126.
        let a = grey(11, 11, vec![0.5; 121]);
        let b = grey(11, 11, vec![0.75; 121]);
        let s = Ssim::wang().compare(&a, &b).unwrap();
        assert!((s - 0.7501 / 0.8126).abs() < 1e-12, "{s}");
        // A larger image of the same constants averages identical windows.
        let a = grey(14, 12, vec![0.5; 168]);
        let b = grey(14, 12, vec![0.75; 168]);
        assert!((Ssim::wang().compare(&a, &b).unwrap() - 0.7501 / 0.8126).abs() < 1e-12);
    }

    #[test]
    fn ssim_of_constant_vs_checkerboard_matches_the_closed_form() {
        // x = 0.5 everywhere, y = 0.5 + 0.1·(−1)^(i+j) on one 11×11 window. With the separable
        // window, Σ w (−1)^(i+j) = G² where G = Σ_i g_i (−1)^i, so μy = 0.5 + 0.1 G²,
        // σy² = 0.01 (1 − G⁴), σx = σxy = 0, and
        // SSIM = (2·0.5·μy + C1)/(0.25 + μy² + C1) · C2/(σy² + C2).
        let data: Vec<f32> = (0..121)
            .map(|k| if (k / 11 + k % 11) % 2 == 0 { 0.6 } else { 0.4 })
            .collect();
        let a = grey(11, 11, vec![0.5; 121]);
        let b = grey(11, 11, data);
        // g_i from its definition, independently of the implementation's kernel.
        let raw: Vec<f64> = (0..11)
            .map(|i| (-((i as f64 - 5.0).powi(2)) / 4.5).exp())
            .collect();
        let total: f64 = raw.iter().sum();
        let g: f64 = raw
            .iter()
            .enumerate()
            .map(|(i, v)| v / total * if i % 2 == 0 { 1.0 } else { -1.0 })
            .sum();
        // 0.6 and 0.4 are not exact in f32: use the stored values' deviation.
        let hi = 0.6f32 as f64;
        let lo = 0.4f32 as f64;
        let mean_w = 0.5 * (hi + lo) + 0.5 * (hi - lo) * g * g;
        let e2 = 0.5 * (hi * hi + lo * lo) + 0.5 * (hi * hi - lo * lo) * g * g;
        let var = e2 - mean_w * mean_w;
        let expected = (2.0 * 0.5 * mean_w + C1) / (0.25 + mean_w * mean_w + C1) * C2 / (var + C2);
        let s = Ssim::wang().compare(&a, &b).unwrap();
        assert!((s - expected).abs() < 1e-12, "{s} vs {expected}");
    }

    #[test]
    fn ssim_drops_as_noise_grows() {
        let (w, h) = (40, 40);
        let base: Vec<f32> = (0..w * h)
            .map(|k| 0.5 + 0.3 * ((k % w) as f32 / 6.0).sin() * ((k / w) as f32 / 5.0).cos())
            .collect();
        let noise: Vec<f32> = pattern(w, h, 9).iter().map(|v| v - 0.5).collect();
        let a = grey(w, h, base.clone());
        let ssim = Ssim::wang();
        let mut last = 1.0;
        for amp in [0.005f32, 0.01, 0.02, 0.05, 0.1, 0.2] {
            let noisy: Vec<f32> = base.iter().zip(&noise).map(|(b, n)| b + amp * n).collect();
            let s = ssim.compare(&a, &grey(w, h, noisy)).unwrap();
            assert!(s < last, "amplitude {amp}: {s} not below {last}");
            last = s;
        }
        assert!(last < 0.9);
    }

    #[test]
    fn grey_conversion_uses_bt601_luma() {
        let mut img = TactileImage::filled(1, 1, 0.0);
        img.data = vec![1.0, 0.5, 0.25];
        let g = GreyImage::from_tactile(&img).unwrap();
        assert!((g.data[0] - (0.299 + 0.587 * 0.5 + 0.114 * 0.25)).abs() < 1e-7);
    }

    #[test]
    fn ssim_rejects_bad_inputs_with_named_errors() {
        let ssim = Ssim::wang();
        let a = grey(12, 12, vec![0.5; 144]);
        let small = grey(10, 12, vec![0.5; 120]);
        assert!(matches!(
            ssim.compare(&small, &small),
            Err(TactileError::ImageTooSmall { .. })
        ));
        assert!(matches!(
            ssim.compare(&a, &small),
            Err(TactileError::SizeMismatch { .. })
        ));
        assert!(matches!(
            GreyImage::new(2, 2, vec![0.0; 3]),
            Err(TactileError::ImageShape { .. })
        ));
        let mut nan = vec![0.5; 144];
        nan[7] = f32::NAN;
        assert!(matches!(
            GreyImage::new(12, 12, nan),
            Err(TactileError::NonFinite { index: 7, .. })
        ));
        assert!(
            Ssim::new(SsimConfig {
                window: 4,
                ..Default::default()
            })
            .is_err()
        );
        assert!(
            Ssim::new(SsimConfig {
                sigma: -1.0,
                ..Default::default()
            })
            .is_err()
        );
    }

    #[test]
    fn gaussian_kernel_sums_to_one_and_is_symmetric() {
        let k = Ssim::wang().kernel().to_vec();
        assert_eq!(k.len(), 11);
        assert!((k.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        for i in 0..5 {
            assert_eq!(k[i], k[10 - i]);
        }
        assert!((k[5] / k[6] - (1.0f64 / 4.5).exp()).abs() < 1e-12);
    }
}
