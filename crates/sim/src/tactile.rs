//! A FOTS-style visuotactile fingertip sensor (docs/tasks.md, "Grasp and sensor model").
//!
//! Per finger and control step:
//! 1. **Pad wrench** from the contact solver: normal force `F_n`, tangential force `F_t` (in the
//!    gel plane), torque `τ_n` about the gel normal, and the force-weighted contact centre `G`.
//! 2. **Height map**: rays cast from just behind the gel along its normal give the distance `h`
//!    from the gel surface to the object at every pixel (only near the contact, the rest is far).
//! 3. **Indentation** as in FOTS: the gel is pressed by `δ = min(F_n / k_press, δ_max)`; the
//!    contact mask is `h < δ` and the indentation there is `z = δ − h` (mm).
//! 4. **Smoothing**: FOTS's Gaussian pyramid (kernels 51, 21, 11, 5 px at 19.58 px/mm, scaled to
//!    this sensor's px/mm), re-imposing the indentation inside the contact mask after each blur.
//! 5. **Normals** by central differences, **shading** by three coloured lights at azimuths 30°,
//!    150°, 270° (TACTO's layout; a Lambertian stand-in for FOTS's calibrated MLP) over a
//!    smooth per-sensor background, dark marker dots, and Gaussian pixel noise.
//! 6. **Markers** (11×11): FOTS's three displacements applied in turn, each decaying as
//!    `exp(−λ d²)` with FOTS's fitted λ converted to mm⁻² (λ_px · 19.58²):
//!    dilation `Σ_i h_i (p − c_i) exp(−λ_d |p − c_i|²)` over markers `c_i` in contact;
//!    shear `s · exp(−λ_s |p − G|²)` with `s = c_shear · F_t + slip`;
//!    twist: rotate `p − G` by `θ = c_twist · τ_n + slip yaw` (clipped to ±50°), scaled by
//!    `exp(−λ_t |p − G|²)`. Driving shear by force through the gel compliance means a firmly
//!    held object that meets an external contact still moves the markers.
//!
//! Conventions follow poco-tactile: images `[3, h, w]` in `[0, 1]`, marker positions in mm from
//! the gel's top-left corner, `u` along the image width, `v` down the image (toward the
//! fingertip). Each sensor's camera looks from behind its gel toward the object, so the two
//! images are mirror images of each other for a symmetric grasp.

use poco_types::{MarkerField, SensorSpec, TactileImage, TactileReading};
use rapier3d::prelude::{QueryFilter, Ray, RigidBodyHandle};

use crate::error::{Result, invalid};
use crate::hand::{Gripper, Side};
use crate::math::{Pose, Vec3};
use crate::rng::SimRng;
use crate::world::{Role, Scene, role_of};

/// FOTS's pixel density, px/mm (params.py).
pub const FOTS_PX_PER_MM: f32 = 19.58;
/// FOTS's fitted marker decay constants (dilate, shear, twist) in px⁻² at 19.58 px/mm.
pub const FOTS_LAMBDA_PX: [f32; 3] = [0.00125, 0.00021, 0.00038];

/// Settings of one visuotactile sensor.
#[derive(Clone, Debug, PartialEq)]
pub struct TactileConfig {
    /// Image width, pixels (84 in the paper's simulation).
    pub image_width: usize,
    /// Image height, pixels.
    pub image_height: usize,
    /// Gel width seen by the camera, mm (default 15).
    pub gel_width_mm: f32,
    /// Gel height seen by the camera, mm (default 15).
    pub gel_height_mm: f32,
    /// Marker rows (default 11).
    pub marker_rows: usize,
    /// Marker columns (default 11).
    pub marker_cols: usize,
    /// Marker dot radius in the image, mm (default 0.3).
    pub marker_radius_mm: f32,
    /// Normal force per mm of press depth, N/mm (default 15).
    pub press_stiffness: f32,
    /// Deepest press, mm (default 1.5).
    pub max_depth_mm: f32,
    /// Gel shear compliance, mm per newton of tangential force (default 0.08).
    pub shear_compliance: f32,
    /// Gel twist compliance, radians per N·m of torque about the normal (default 5).
    pub twist_compliance: f32,
    /// Largest marker shear, mm (default 2).
    pub max_shear_mm: f32,
    /// Marker decay constants (dilate, shear, twist), mm⁻² (default: FOTS's, converted).
    pub lambda_mm: [f32; 3],
    /// Standard deviation of the pixel noise, in image units (default 0.01).
    pub noise_std: f32,
    /// Strength of the shading, image units per unit of `n·L` change (default 0.8).
    pub shading_gain: f32,
}

impl Default for TactileConfig {
    fn default() -> Self {
        let s = FOTS_PX_PER_MM * FOTS_PX_PER_MM;
        Self {
            image_width: 84,
            image_height: 84,
            gel_width_mm: 15.0,
            gel_height_mm: 15.0,
            marker_rows: 11,
            marker_cols: 11,
            marker_radius_mm: 0.3,
            press_stiffness: 15.0,
            max_depth_mm: 1.5,
            shear_compliance: 0.08,
            twist_compliance: 5.0,
            max_shear_mm: 2.0,
            lambda_mm: [
                FOTS_LAMBDA_PX[0] * s,
                FOTS_LAMBDA_PX[1] * s,
                FOTS_LAMBDA_PX[2] * s,
            ],
            noise_std: 0.01,
            shading_gain: 0.8,
        }
    }
}

impl TactileConfig {
    /// A smaller sensor for fast CPU configurations (`size × size` pixels).
    pub fn with_resolution(mut self, size: usize) -> Self {
        self.image_width = size;
        self.image_height = size;
        self
    }

    /// Checks the ranges.
    pub fn validate(&self) -> Result<()> {
        if self.image_width < 8
            || self.image_height < 8
            || self.image_width > 1024
            || self.image_height > 1024
        {
            return Err(invalid(
                "tactile.image_width/image_height",
                format!(
                    "must be in 8..=1024, got {}×{}",
                    self.image_width, self.image_height
                ),
            ));
        }
        if self.marker_rows == 0
            || self.marker_cols == 0
            || self.marker_rows > 64
            || self.marker_cols > 64
        {
            return Err(invalid(
                "tactile.marker_rows/marker_cols",
                "must be in 1..=64",
            ));
        }
        for (name, v) in [
            ("tactile.gel_width_mm", self.gel_width_mm),
            ("tactile.gel_height_mm", self.gel_height_mm),
            ("tactile.marker_radius_mm", self.marker_radius_mm),
            ("tactile.press_stiffness", self.press_stiffness),
            ("tactile.max_depth_mm", self.max_depth_mm),
            ("tactile.max_shear_mm", self.max_shear_mm),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(
                    name,
                    format!("must be positive and finite, got {v}"),
                ));
            }
        }
        for (name, v) in [
            ("tactile.shear_compliance", self.shear_compliance),
            ("tactile.twist_compliance", self.twist_compliance),
            ("tactile.noise_std", self.noise_std),
            ("tactile.shading_gain", self.shading_gain),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(name, format!("must be ≥ 0 and finite, got {v}")));
            }
        }
        if self.lambda_mm.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
            return Err(invalid("tactile.lambda_mm", "all three must be positive"));
        }
        Ok(())
    }

    /// The poco-tactile description of this sensor.
    pub fn spec(&self) -> SensorSpec {
        SensorSpec {
            gel_width_mm: self.gel_width_mm,
            gel_height_mm: self.gel_height_mm,
            image_width: self.image_width,
            image_height: self.image_height,
            marker_rows: self.marker_rows,
            marker_cols: self.marker_cols,
        }
    }

    /// Pixels per mm along the image width.
    pub fn px_per_mm(&self) -> f32 {
        self.image_width as f32 / self.gel_width_mm
    }

    /// The undeformed marker grid, mm from the top-left corner, row-major; the grid is centred
    /// with a half-pitch margin.
    pub fn reference_markers(&self) -> Vec<[f32; 2]> {
        let pu = self.gel_width_mm / self.marker_cols as f32;
        let pv = self.gel_height_mm / self.marker_rows as f32;
        let mut m = Vec::with_capacity(self.marker_rows * self.marker_cols);
        for r in 0..self.marker_rows {
            for c in 0..self.marker_cols {
                m.push([(c as f32 + 0.5) * pu, (r as f32 + 0.5) * pv]);
            }
        }
        m
    }

    /// FOTS's pyramid kernel sizes (51, 21, 11, 5 px at 19.58 px/mm) scaled to this sensor,
    /// odd, at least 3; the last entry is the final blur.
    pub fn pyramid_kernels(&self) -> Vec<usize> {
        let scale = self.px_per_mm() / FOTS_PX_PER_MM;
        let mut out: Vec<usize> = Vec::new();
        for k in [51.0f32, 21.0, 11.0, 5.0] {
            let mut s = (k * scale).round() as usize;
            if s.is_multiple_of(2) {
                s += 1;
            }
            let s = s.max(3);
            if out.last() != Some(&s) || k == 5.0 {
                out.push(s);
            }
        }
        out
    }
}

/// The wrench a pad feels from the objects it touches, in gel coordinates.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PadWrench {
    /// Normal force pressing the gel, newtons (≥ 0).
    pub normal_force: f32,
    /// Tangential force the object exerts on the gel surface, `(u, v)` newtons.
    pub shear_force: [f32; 2],
    /// Torque about the gel normal, N·m (positive rotates `u` toward `v`).
    pub twist_torque: f32,
    /// Force-weighted contact centre, mm from the gel centre, `(u, v)`.
    pub center_mm: [f32; 2],
    /// The object body touched with the largest force, if any.
    pub object: Option<RigidBodyHandle>,
}

/// The gel frame of one pad: origin at the gel centre, `n` toward the object.
#[derive(Clone, Copy, Debug)]
pub struct GelFrame {
    /// Gel centre, world.
    pub origin: Vec3,
    /// Image `u` direction, world unit vector.
    pub u: Vec3,
    /// Image `v` direction, world unit vector.
    pub v: Vec3,
    /// Gel normal pointing out of the gel toward the grasped object.
    pub n: Vec3,
}

impl GelFrame {
    /// The gel frame of a pad from the finger body's pose.
    pub fn of_pad(pad: &Pose, side: Side) -> Self {
        let x = pad.rotation * Vec3::X;
        let y = pad.rotation * Vec3::Y;
        let z = pad.rotation * Vec3::Z;
        let s = side.sign();
        Self {
            origin: pad.translation,
            u: x * s,
            v: z,
            n: -y * s,
        }
    }

    /// World point → gel coordinates `(u, v, n)` in mm.
    pub fn to_gel_mm(&self, p: Vec3) -> Vec3 {
        let d = p - self.origin;
        Vec3::new(d.dot(self.u), d.dot(self.v), d.dot(self.n)) * 1000.0
    }

    /// Pose of the gel frame in the world (columns u, v, n).
    pub fn pose(&self) -> Pose {
        let m = crate::math::Mat3::from_cols(self.u, self.v, self.n);
        Pose::from_parts(self.origin, crate::math::Quat::from_mat3(&m).normalize())
    }
}

/// Contact state remembered between observations to measure real slip.
#[derive(Clone, Copy, Debug, Default)]
struct SlipAnchor {
    object: Option<RigidBodyHandle>,
    /// Object pose in the gel frame when contact began.
    gel_to_object: Option<Pose>,
    /// Contact centre when contact began, gel mm.
    center_mm: [f32; 2],
}

/// One finger's simulated visuotactile sensor.
pub struct TactileSensor {
    /// Settings.
    pub config: TactileConfig,
    /// Which finger.
    pub side: Side,
    background: Vec<f32>,
    reference_image: TactileImage,
    reference_markers: Vec<[f32; 2]>,
    anchor: SlipAnchor,
}

/// Everything one sensor computed at one instant (the reading plus the physical quantities
/// behind it, for tests, rendering and labels).
#[derive(Clone, Debug)]
pub struct TactileSample {
    /// What the sensor reports.
    pub reading: TactileReading,
    /// The pad wrench that drove it.
    pub wrench: PadWrench,
    /// Press depth δ, mm.
    pub press_depth_mm: f32,
    /// Number of pixels in contact.
    pub contact_pixels: usize,
}

impl TactileSensor {
    /// A sensor with its background and no-contact reference image.
    pub fn new(config: TactileConfig, side: Side) -> Result<Self> {
        config.validate()?;
        let background = background_image(&config, side);
        let reference_markers = config.reference_markers();
        let mut reference = background.clone();
        draw_markers(&config, &mut reference, &reference_markers);
        let reference_image = TactileImage {
            width: config.image_width,
            height: config.image_height,
            data: reference,
        };
        Ok(Self {
            config,
            side,
            background,
            reference_image,
            reference_markers,
            anchor: SlipAnchor::default(),
        })
    }

    /// The no-contact reference image (noise-free).
    pub fn reference_image(&self) -> &TactileImage {
        &self.reference_image
    }

    /// Forgets the slip anchor (call at episode reset).
    pub fn reset(&mut self) {
        self.anchor = SlipAnchor::default();
    }

    /// The pad wrench: while the gripper's compliant attachment holds an object, the normal
    /// force is the grip force and the shear and twist are this pad's half of the attachment's
    /// load; otherwise they come from the solver's contact points on this finger.
    pub fn pad_wrench(&self, scene: &Scene, gripper: &Gripper) -> PadWrench {
        if let Some(a) = gripper.attachment() {
            let gel = GelFrame::of_pad(&gripper.pad_pose(scene, self.side), self.side);
            let load = gripper.attachment_load(scene);
            let tcp = gripper.tcp_pose(scene);
            let f = tcp.rotation * (load.force * 0.5);
            let t = tcp.rotation * (load.torque * 0.5);
            return PadWrench {
                normal_force: gripper.grip_force(),
                shear_force: [f.dot(gel.u), f.dot(gel.v)],
                twist_torque: t.dot(gel.n),
                center_mm: [0.0, 0.0],
                object: Some(a.object),
            };
        }
        let idx = match self.side {
            Side::Left => 0,
            Side::Right => 1,
        };
        let gel = GelFrame::of_pad(&gripper.pad_pose(scene, self.side), self.side);
        let half_u = 0.5 * self.config.gel_width_mm + 1.0;
        let half_v = 0.5 * self.config.gel_height_mm + 1.0;
        let mut contacts = Vec::new();
        for c in scene.contacts_of(gripper.finger_colliders[idx]) {
            let Some(other) = scene.world.colliders.get(c.other) else {
                continue;
            };
            if role_of(other.user_data) != Role::Object {
                continue;
            }
            let g = gel.to_gel_mm(c.point);
            // Only points on the gel face (within 1 mm of its plane, inside its extent).
            if g.z.abs() > 1.0 || g.x.abs() > half_u || g.y.abs() > half_v {
                continue;
            }
            contacts.push((c, g, other.parent()));
        }
        let mut w = PadWrench::default();
        let mut best: Option<(f32, RigidBodyHandle)> = None;
        let mut fsum = Vec3::ZERO;
        let mut weight = 0.0;
        let mut center = [0.0f32; 2];
        for (c, g, parent) in &contacts {
            // The object pushes the gel back along −n.
            let fn_ = -c.force.dot(gel.n);
            if fn_ <= 0.0 {
                continue;
            }
            weight += fn_;
            center[0] += fn_ * g.x;
            center[1] += fn_ * g.y;
            fsum += c.force;
            if let Some(p) = parent
                && best.is_none_or(|(f, _)| fn_ > f)
            {
                best = Some((fn_, *p));
            }
        }
        if weight <= 0.0 {
            return w;
        }
        center[0] /= weight;
        center[1] /= weight;
        let mut torque = 0.0;
        for (c, g, _) in &contacts {
            let r = Vec3::new((g.x - center[0]) * 1e-3, (g.y - center[1]) * 1e-3, 0.0);
            let f = Vec3::new(c.force.dot(gel.u), c.force.dot(gel.v), 0.0);
            torque += r.x * f.y - r.y * f.x;
        }
        w.normal_force = -fsum.dot(gel.n);
        w.shear_force = [fsum.dot(gel.u), fsum.dot(gel.v)];
        w.twist_torque = torque;
        w.center_mm = center;
        w.object = best.map(|(_, h)| h);
        w
    }

    /// Renders this sensor's reading now; `rng` supplies the pixel noise.
    pub fn sample(&mut self, scene: &Scene, gripper: &Gripper, rng: &mut SimRng) -> TactileSample {
        let cfg = &self.config;
        let (w, h) = (cfg.image_width, cfg.image_height);
        let wrench = self.pad_wrench(scene, gripper);
        let gel = GelFrame::of_pad(&gripper.pad_pose(scene, self.side), self.side);
        let in_contact = wrench.normal_force > 0.02 && wrench.object.is_some();
        let mut indentation = vec![0.0f32; w * h];
        let mut wrench = wrench;
        let mut delta = 0.0;
        let mut contact_pixels = 0;
        if in_contact {
            delta = (wrench.normal_force / cfg.press_stiffness).min(cfg.max_depth_mm);
            let heights = self.height_map(scene, &gel, true);
            let (mut su, mut sv, mut sw) = (0.0f32, 0.0f32, 0.0f32);
            for (k, (z, hm)) in indentation.iter_mut().zip(&heights).enumerate() {
                if *hm < delta {
                    *z = delta - hm.max(-delta);
                    contact_pixels += 1;
                    let (i, j) = (k / w, k % w);
                    su += *z * ((j as f32 + 0.5) / w as f32 - 0.5) * cfg.gel_width_mm;
                    sv += *z * ((i as f32 + 0.5) / h as f32 - 0.5) * cfg.gel_height_mm;
                    sw += *z;
                }
            }
            if gripper.attachment().is_some() && sw > 0.0 {
                wrench.center_mm = [su / sw, sv / sw];
            }
        }
        // Slip anchor: remember the object pose in the gel frame at contact onset.
        let gel_pose = gel.pose();
        let mut slip = [0.0f32; 2];
        let mut slip_yaw = 0.0f32;
        if in_contact {
            let obj = wrench.object;
            let obj_pose = obj
                .and_then(|o| scene.world.bodies.get(o))
                .map(|b| *b.position());
            match (
                self.anchor.object == obj,
                self.anchor.gel_to_object,
                obj_pose,
            ) {
                (true, Some(p0), Some(p)) => {
                    let now = gel_pose.inverse() * p;
                    let c0 =
                        Vec3::new(self.anchor.center_mm[0], self.anchor.center_mm[1], 0.0) * 1e-3;
                    let moved = now * (p0.inverse() * c0);
                    slip = [(moved.x - c0.x) * 1e3, (moved.y - c0.y) * 1e3];
                    let dq = (now.rotation * p0.rotation.inverse()).normalize();
                    let (axis, angle) = dq.to_axis_angle();
                    slip_yaw = axis.z * angle;
                }
                (_, _, Some(p)) => {
                    self.anchor = SlipAnchor {
                        object: obj,
                        gel_to_object: Some(gel_pose.inverse() * p),
                        center_mm: wrench.center_mm,
                    };
                }
                _ => {}
            }
        } else {
            self.anchor = SlipAnchor::default();
        }
        // Markers.
        let markers = if in_contact {
            self.displace_markers(&indentation, &wrench, slip, slip_yaw)
        } else {
            self.reference_markers.clone()
        };
        // Image.
        let mut img = if contact_pixels > 0 {
            let smooth = pyramid_smooth(cfg, &indentation);
            shade(cfg, &self.background, &smooth)
        } else {
            self.background.clone()
        };
        draw_markers(cfg, &mut img, &markers);
        if cfg.noise_std > 0.0 {
            for pair in img.chunks_mut(2) {
                let z = rng.normal_pair();
                for (v, z) in pair.iter_mut().zip(z) {
                    *v = (*v + cfg.noise_std * z).clamp(0.0, 1.0);
                }
            }
        }
        TactileSample {
            reading: TactileReading {
                image: TactileImage {
                    width: w,
                    height: h,
                    data: img,
                },
                markers: MarkerField {
                    rows: cfg.marker_rows,
                    cols: cfg.marker_cols,
                    reference: self.reference_markers.clone(),
                    current: markers,
                },
            },
            wrench,
            press_depth_mm: delta,
            contact_pixels,
        }
    }

    /// Distance (mm) from the gel surface to the nearest object along the normal at each
    /// pixel; `f32::INFINITY` where nothing is within reach.
    ///
    /// Rays are cast only over the pixel rectangle that the objects' bounding boxes cover in
    /// the gel plane (their corners projected onto the gel), and not at all when no object's
    /// box reaches the slab the rays sweep; pixels outside cannot be hit, so the map is the
    /// same as casting every pixel (`cull = false`, kept for the test that checks this).
    fn height_map(&self, scene: &Scene, gel: &GelFrame, cull: bool) -> Vec<f32> {
        let cfg = &self.config;
        let (w, h) = (cfg.image_width, cfg.image_height);
        let back = 0.002f32;
        let reach = back + 0.001 * (cfg.max_depth_mm + 0.5);
        let mut out = vec![f32::INFINITY; w * h];
        let du = cfg.gel_width_mm / w as f32;
        let dv = cfg.gel_height_mm / h as f32;
        let (mut i0, mut i1, mut j0, mut j1) = (0usize, h, 0usize, w);
        if cull {
            let Some([u_lo, u_hi, v_lo, v_hi]) = object_extent_on_gel(scene, gel, back, reach)
            else {
                return out;
            };
            // Pixel centres (j + 0.5)·du − W/2 inside [u_lo, u_hi], one pixel of margin.
            let to_col = |u: f32| (u + 0.5 * cfg.gel_width_mm) / du - 0.5;
            let to_row = |v: f32| (v + 0.5 * cfg.gel_height_mm) / dv - 0.5;
            let clamp = |x: f32, n: usize| x.clamp(0.0, n as f32) as usize;
            j0 = clamp(to_col(u_lo).floor() - 1.0, w);
            j1 = clamp(to_col(u_hi).ceil() + 2.0, w);
            i0 = clamp(to_row(v_lo).floor() - 1.0, h);
            i1 = clamp(to_row(v_hi).ceil() + 2.0, h);
            if j0 >= j1 || i0 >= i1 {
                return out;
            }
        }
        let predicate = |_: rapier3d::prelude::ColliderHandle, c: &rapier3d::prelude::Collider| {
            role_of(c.user_data) == Role::Object
        };
        let filter = QueryFilter {
            predicate: Some(&predicate),
            ..QueryFilter::default()
        };
        let qp = scene.world.query_pipeline_with_filter(filter);
        for i in i0..i1 {
            let vm = (i as f32 + 0.5) * dv - 0.5 * cfg.gel_height_mm;
            for j in j0..j1 {
                let um = (j as f32 + 0.5) * du - 0.5 * cfg.gel_width_mm;
                let p = gel.origin + gel.u * (um * 1e-3) + gel.v * (vm * 1e-3) - gel.n * back;
                let ray = Ray::new(p, gel.n);
                if let Some((_, toi)) = qp.cast_ray(&ray, reach, true) {
                    out[i * w + j] = (toi - back) * 1000.0;
                }
            }
        }
        out
    }

    fn displace_markers(
        &self,
        indentation: &[f32],
        wrench: &PadWrench,
        slip: [f32; 2],
        slip_yaw: f32,
    ) -> Vec<[f32; 2]> {
        let cfg = &self.config;
        let (w, h) = (cfg.image_width, cfg.image_height);
        let [ld, ls, lt] = cfg.lambda_mm;
        let refm = &self.reference_markers;
        // Markers in contact and their local depth (mm).
        let mut in_contact = Vec::new();
        for m in refm {
            let j = ((m[0] / cfg.gel_width_mm) * w as f32)
                .floor()
                .clamp(0.0, (w - 1) as f32) as usize;
            let i = ((m[1] / cfg.gel_height_mm) * h as f32)
                .floor()
                .clamp(0.0, (h - 1) as f32) as usize;
            let z = indentation[i * w + j];
            if z > 0.0 {
                in_contact.push((*m, z));
            }
        }
        // Contact centre in top-left mm coordinates.
        let g = [
            wrench.center_mm[0] + 0.5 * cfg.gel_width_mm,
            wrench.center_mm[1] + 0.5 * cfg.gel_height_mm,
        ];
        let mut shear = [
            cfg.shear_compliance * wrench.shear_force[0] + slip[0],
            cfg.shear_compliance * wrench.shear_force[1] + slip[1],
        ];
        let len = (shear[0] * shear[0] + shear[1] * shear[1]).sqrt();
        if len > cfg.max_shear_mm {
            shear = [
                shear[0] * cfg.max_shear_mm / len,
                shear[1] * cfg.max_shear_mm / len,
            ];
        }
        let limit = 50f32.to_radians();
        let theta = (cfg.twist_compliance * wrench.twist_torque + slip_yaw).clamp(-limit, limit);
        let (st, ct) = theta.sin_cos();
        refm.iter()
            .map(|p0| {
                let mut p = *p0;
                // Dilation.
                let mut d = [0.0f32; 2];
                for (c, z) in &in_contact {
                    let dx = p0[0] - c[0];
                    let dy = p0[1] - c[1];
                    let e = z * (-ld * (dx * dx + dy * dy)).exp();
                    d[0] += e * dx;
                    d[1] += e * dy;
                }
                p[0] += d[0];
                p[1] += d[1];
                // Shear.
                let (dx, dy) = (p[0] - g[0], p[1] - g[1]);
                let e = (-ls * (dx * dx + dy * dy)).exp();
                p[0] += shear[0] * e;
                p[1] += shear[1] * e;
                // Twist.
                let (dx, dy) = (p[0] - g[0], p[1] - g[1]);
                let e = (-lt * (dx * dx + dy * dy)).exp();
                let rx = ct * dx - st * dy;
                let ry = st * dx + ct * dy;
                p[0] += (rx - dx) * e;
                p[1] += (ry - dy) * e;
                p
            })
            .collect()
    }
}

/// The `[u_lo, u_hi, v_lo, v_hi]` extent (mm, gel coordinates) of the object colliders whose
/// world bounding boxes reach the slab `n ∈ [−back, reach − back]` (metres) the height-map rays
/// sweep, from the boxes' corners projected onto the gel; `None` when no object reaches it.
fn object_extent_on_gel(scene: &Scene, gel: &GelFrame, back: f32, reach: f32) -> Option<[f32; 4]> {
    let (n_lo, n_hi) = (-back * 1000.0, (reach - back) * 1000.0);
    let mut extent: Option<[f32; 4]> = None;
    for (_, c) in scene.world.colliders.iter() {
        if role_of(c.user_data) != Role::Object {
            continue;
        }
        let aabb = c.compute_aabb();
        let (lo, hi) = (aabb.mins, aabb.maxs);
        let mut box_n = (f32::INFINITY, f32::NEG_INFINITY);
        let mut box_uv = [
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ];
        for k in 0..8 {
            let corner = Vec3::new(
                if k & 1 == 0 { lo.x } else { hi.x },
                if k & 2 == 0 { lo.y } else { hi.y },
                if k & 4 == 0 { lo.z } else { hi.z },
            );
            let g = gel.to_gel_mm(corner);
            box_n = (box_n.0.min(g.z), box_n.1.max(g.z));
            box_uv = [
                box_uv[0].min(g.x),
                box_uv[1].max(g.x),
                box_uv[2].min(g.y),
                box_uv[3].max(g.y),
            ];
        }
        if box_n.1 < n_lo || box_n.0 > n_hi {
            continue;
        }
        extent = Some(match extent {
            None => box_uv,
            Some(e) => [
                e[0].min(box_uv[0]),
                e[1].max(box_uv[1]),
                e[2].min(box_uv[2]),
                e[3].max(box_uv[3]),
            ],
        });
    }
    extent
}

/// A smooth, sensor-specific background: a lit gel with a soft vignette (channel-major).
fn background_image(cfg: &TactileConfig, side: Side) -> Vec<f32> {
    let (w, h) = (cfg.image_width, cfg.image_height);
    let base = match side {
        Side::Left => [0.42, 0.50, 0.58],
        Side::Right => [0.44, 0.49, 0.56],
    };
    let tilt = match side {
        Side::Left => [0.06, -0.03],
        Side::Right => [-0.05, 0.04],
    };
    let mut img = vec![0.0; 3 * w * h];
    for i in 0..h {
        let y = (i as f32 + 0.5) / h as f32 * 2.0 - 1.0;
        for j in 0..w {
            let x = (j as f32 + 0.5) / w as f32 * 2.0 - 1.0;
            let vignette = 1.0 - 0.18 * (x * x + y * y);
            for ch in 0..3 {
                let grad = tilt[0] * x * (ch as f32 - 1.0) + tilt[1] * y * (1.0 - ch as f32 * 0.5);
                img[ch * w * h + i * w + j] = (base[ch] * vignette + grad).clamp(0.0, 1.0);
            }
        }
    }
    img
}

/// Dark anti-aliased marker dots at the given positions (mm from top-left).
fn draw_markers(cfg: &TactileConfig, img: &mut [f32], markers: &[[f32; 2]]) {
    let (w, h) = (cfg.image_width, cfg.image_height);
    let ku = w as f32 / cfg.gel_width_mm;
    let kv = h as f32 / cfg.gel_height_mm;
    let r = (cfg.marker_radius_mm * ku).max(0.6);
    for m in markers {
        let cx = m[0] * ku - 0.5;
        let cy = m[1] * kv - 0.5;
        let i0 = (cy - r - 1.0).floor().max(0.0) as usize;
        let i1 = ((cy + r + 1.0).ceil() as isize).clamp(0, h as isize - 1) as usize;
        let j0 = (cx - r - 1.0).floor().max(0.0) as usize;
        let j1 = ((cx + r + 1.0).ceil() as isize).clamp(0, w as isize - 1) as usize;
        if cx + r + 1.0 < 0.0 || cy + r + 1.0 < 0.0 {
            continue;
        }
        for i in i0..=i1 {
            for j in j0..=j1 {
                let d = ((j as f32 - cx).powi(2) + (i as f32 - cy).powi(2)).sqrt();
                let cover = (r + 0.5 - d).clamp(0.0, 1.0);
                if cover > 0.0 {
                    for ch in 0..3 {
                        let v = &mut img[ch * w * h + i * w + j];
                        *v *= 1.0 - 0.75 * cover;
                    }
                }
            }
        }
    }
}

/// OpenCV's default Gaussian σ for a kernel size.
fn kernel_sigma(k: usize) -> f32 {
    0.3 * ((k as f32 - 1.0) * 0.5 - 1.0) + 0.8
}

fn gaussian_blur(src: &[f32], w: usize, h: usize, k: usize) -> Vec<f32> {
    let r = (k / 2) as isize;
    let sigma = kernel_sigma(k);
    let weights: Vec<f32> = (-r..=r)
        .map(|d| (-(d * d) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let norm: f32 = weights.iter().sum();
    let weights: Vec<f32> = weights.iter().map(|x| x / norm).collect();
    let clampi = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
    let mut tmp = vec![0.0; w * h];
    for i in 0..h {
        for j in 0..w {
            let mut s = 0.0;
            for (t, wt) in weights.iter().enumerate() {
                s += wt * src[i * w + clampi(j as isize + t as isize - r, w)];
            }
            tmp[i * w + j] = s;
        }
    }
    let mut out = vec![0.0; w * h];
    for i in 0..h {
        for j in 0..w {
            let mut s = 0.0;
            for (t, wt) in weights.iter().enumerate() {
                s += wt * tmp[clampi(i as isize + t as isize - r, h) * w + j];
            }
            out[i * w + j] = s;
        }
    }
    out
}

/// FOTS's elastomer spreading: blur with each pyramid kernel, re-imposing the indentation in the
/// contact mask after each, then a final blur.
pub fn pyramid_smooth(cfg: &TactileConfig, indentation: &[f32]) -> Vec<f32> {
    let (w, h) = (cfg.image_width, cfg.image_height);
    let kernels = cfg.pyramid_kernels();
    let (last, levels) = kernels
        .split_last()
        .map(|(l, r)| (*l, r.to_vec()))
        .unwrap_or((3, vec![]));
    let mut z = indentation.to_vec();
    for k in levels {
        z = gaussian_blur(&z, w, h, k);
        for (zi, orig) in z.iter_mut().zip(indentation) {
            if *orig > 0.0 {
                *zi = *orig;
            }
        }
    }
    gaussian_blur(&z, w, h, last)
}

/// Lambertian shading of the smoothed indentation over the background.
fn shade(cfg: &TactileConfig, background: &[f32], depth_mm: &[f32]) -> Vec<f32> {
    let (w, h) = (cfg.image_width, cfg.image_height);
    let du = cfg.gel_width_mm / w as f32;
    let dv = cfg.gel_height_mm / h as f32;
    let elevation = 40f32.to_radians();
    let lights: Vec<Vec3> = [30f32, 150.0, 270.0]
        .iter()
        .map(|a| {
            let a = a.to_radians();
            Vec3::new(
                a.cos() * elevation.cos(),
                a.sin() * elevation.cos(),
                elevation.sin(),
            )
        })
        .collect();
    let flat = elevation.sin();
    let mut img = background.to_vec();
    for i in 0..h {
        for j in 0..w {
            let zl = depth_mm[i * w + j.saturating_sub(1)];
            let zr = depth_mm[i * w + (j + 1).min(w - 1)];
            let zu = depth_mm[i.saturating_sub(1) * w + j];
            let zd = depth_mm[(i + 1).min(h - 1) * w + j];
            let gx = (zr - zl) / (2.0 * du);
            let gy = (zd - zu) / (2.0 * dv);
            if gx == 0.0 && gy == 0.0 {
                continue;
            }
            let n = Vec3::new(-gx, -gy, 1.0).normalize();
            for (ch, l) in lights.iter().enumerate() {
                let v = &mut img[ch * w * h + i * w + j];
                *v = (*v + cfg.shading_gain * (n.dot(*l).max(0.0) - flat)).clamp(0.0, 1.0);
            }
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv};

    #[test]
    fn culled_height_map_equals_casting_every_pixel() {
        let config = EnvConfig::default();
        let mut env = SimEnv::new("plug-insert", config.clone()).unwrap();
        let mut obs = env.reset(11).unwrap();
        let plan = env.layout().unwrap().plan.clone();
        let mut expert = ScriptedExpert::new(plan, InHandKnowledge::Measured);
        let mut checked_far = false;
        while expert.phase_name() != "carry" {
            let action = expert.act(&obs);
            obs = env.step(&action).unwrap().0;
            let (scene, gripper) = (env.scene().unwrap(), env.gripper().unwrap());
            for side in [Side::Left, Side::Right] {
                let sensor = TactileSensor::new(config.tactile.clone(), side).unwrap();
                let gel = GelFrame::of_pad(&gripper.pad_pose(scene, side), side);
                let culled = sensor.height_map(scene, &gel, true);
                let full = sensor.height_map(scene, &gel, false);
                let differing = culled.iter().zip(&full).filter(|(a, b)| a != b).count();
                assert_eq!(differing, 0, "{side:?}: pixels differ");
                checked_far |= full.iter().all(|h| h.is_infinite());
            }
        }
        assert!(
            checked_far,
            "some steps had the plug out of the rays' reach"
        );
        let (scene, gripper) = (env.scene().unwrap(), env.gripper().unwrap());
        let sensor = TactileSensor::new(config.tactile.clone(), Side::Left).unwrap();
        let gel = GelFrame::of_pad(&gripper.pad_pose(scene, Side::Left), Side::Left);
        let held = sensor.height_map(scene, &gel, true);
        assert!(
            held.iter().filter(|h| h.is_finite()).count() > 10,
            "the held plug is within reach of the rays"
        );
    }
}
