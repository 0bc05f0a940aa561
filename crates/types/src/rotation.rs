//! poco's one set of rotation maps, for poses, states and actions (PoCoDP3 eq. 3;
//! docs/methods.md §5): the simulator (through its glam adapters in `poco_sim::math`), the
//! data pipeline and the pose estimator all compute them here.
//!
//! - [`quat_log`] / [`quat_exp`]: the quaternion logarithm of eq. 3, the **half-angle** vector
//!   `log q = (θ/2) · v/‖v‖` of `q = (q0, v) = (cos θ/2, sin θ/2 · axis)`. Note that nalgebra's
//!   `UnitQuaternion::ln()` and `scaled_axis()` both return the full angle `θ · axis`
//!   ([`rotation_vector`]), twice this.
//! - [`rotation_to_6d`] / [`rotation_from_6d`]: the continuous 6-D representation (the first
//!   two columns of the rotation matrix, Gram–Schmidt back), used for actions and robot state.
//! - [`pose_to_vector`] / [`pose_from_vector`]: the 6-D pose `[t; log q]` the pose estimator
//!   regresses (eq. 2's `T̂_obj ∈ ℝ⁶`).
//! - [`rotation_angle`]: the angle of a rotation, from `atan2` as well.
//! - [`swing_twist`]: removes a rotation about an object axis that touch cannot observe (a
//!   cylinder spun about its axis) by keeping only the swing.
//!
//! Everything is generic over nalgebra's `RealField` (f64 for geometry, f32 for learning
//! vectors); the f32 path is accurate near θ = 0 because the angle comes from `atan2`.

use nalgebra::{
    Isometry3, Quaternion, RealField, Rotation3, Translation3, Unit, UnitQuaternion, Vector3,
};

use crate::error::RotationError;

type Result<T> = std::result::Result<T, RotationError>;

fn to_f64<T: RealField + Copy>(x: T) -> f64 {
    nalgebra::try_convert::<T, f64>(x).unwrap_or(f64::NAN)
}

fn constant<T: RealField + Copy>(x: f64) -> T {
    nalgebra::convert::<f64, T>(x)
}

// The arithmetic below is written out component by component, in the order (and with the
// multiplications by reciprocals, the divisions and the groupings) of the glam routines the
// simulator computed these maps with before they lived here, so the f32 results are those bits
// exactly (the simulator's tests compare against glam on random rotations).

/// `a · b`, left to right.
fn dot3<T: RealField + Copy>(a: &Vector3<T>, b: &Vector3<T>) -> T {
    (a.x * b.x) + (a.y * b.y) + (a.z * b.z)
}

/// `‖v‖ = √(v · v)`.
fn length3<T: RealField + Copy>(v: &Vector3<T>) -> T {
    dot3(v, v).sqrt()
}

/// `v / ‖v‖` as `v · (1 / ‖v‖)`, or `None` when that reciprocal is not finite and positive
/// (a zero, tiny, huge or non-finite vector).
fn try_normalize<T: RealField + Copy>(v: &Vector3<T>) -> Option<Vector3<T>> {
    let rcp = T::one() / length3(v);
    (rcp.is_finite() && rcp > T::zero()).then(|| v * rcp)
}

/// `a × b`.
fn cross<T: RealField + Copy>(a: &Vector3<T>, b: &Vector3<T>) -> Vector3<T> {
    Vector3::new(
        a.y * b.z - b.y * a.z,
        a.z * b.x - b.z * a.x,
        a.x * b.y - b.x * a.y,
    )
}

/// The quaternion log map of eq. 3: `log q = ac*(q0) · v/‖v‖`, zero when `v = 0`.
///
/// `ac*` is the paper's "modified arccos" (`arccos(q0)` for `q0 ≥ 0`, `arccos(q0) − π` for
/// `q0 < 0`), which is the same as taking the representative with `q0 ≥ 0` first, so `q` and
/// `−q` (the same rotation) give the same vector. The half angle is computed as
/// `atan2(‖v‖, q0)`, not `arccos(q0)`, which loses all precision near `θ = 0` in f32.
/// The result has norm `θ/2 ∈ [0, π/2]`. The map is discontinuous at `θ = π` (the axis flips).
///
/// ```
/// use nalgebra::{UnitQuaternion, Vector3};
/// use poco_types::rotation::quat_log;
/// let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
/// let l = quat_log(&q);
/// assert!((l - Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_4)).norm() < 1e-15);
/// ```
pub fn quat_log<T: RealField + Copy>(q: &UnitQuaternion<T>) -> Vector3<T> {
    let (mut w, mut v) = (q.w, q.imag());
    if w < T::zero() {
        w = -w;
        v = -v;
    }
    let n = length3(&v);
    if n == T::zero() {
        return Vector3::zeros();
    }
    v * (n.atan2(w) / n)
}

/// The inverse of [`quat_log`]: `exp(l) = (cos ‖l‖, sin ‖l‖ · l/‖l‖)`, for any `l` (a vector
/// longer than π/2 wraps around; `quat_log` of the result then returns the short
/// representative). The axis is `l / ‖l‖` and the angle `2‖l‖`, halved again for the sine
/// and cosine, as an axis–angle constructor computes them; the result is not renormalised.
pub fn quat_exp<T: RealField + Copy>(l: &Vector3<T>) -> UnitQuaternion<T> {
    let half_angle = length3(l);
    if half_angle == T::zero() {
        return UnitQuaternion::identity();
    }
    let axis = l / half_angle;
    let angle = constant::<T>(2.0) * half_angle;
    let half = angle * constant::<T>(0.5);
    let (s, c) = (half.sin(), half.cos());
    let v = axis * s;
    UnitQuaternion::new_unchecked(Quaternion::new(c, v.x, v.y, v.z))
}

/// The rotation vector `θ · axis` (full angle, `θ ∈ [0, π]`), i.e. `2 · log q`; equal to
/// nalgebra's `scaled_axis()`.
pub fn rotation_vector<T: RealField + Copy>(q: &UnitQuaternion<T>) -> Vector3<T> {
    quat_log(q) * constant::<T>(2.0)
}

/// The rotation of rotation vector `r` (full angle): `exp(r / 2)`.
pub fn from_rotation_vector<T: RealField + Copy>(r: &Vector3<T>) -> UnitQuaternion<T> {
    quat_exp(&(r * constant::<T>(0.5)))
}

/// The angle of a rotation, `θ = 2 · atan2(‖v‖, |q0|) ∈ [0, π]` (the norm of the rotation
/// vector, accurate near zero).
pub fn rotation_angle<T: RealField + Copy>(q: &UnitQuaternion<T>) -> T {
    let (mut w, mut v) = (q.w, q.imag());
    if w < T::zero() {
        w = -w;
        v = -v;
    }
    constant::<T>(2.0) * length3(&v).atan2(w)
}

/// The continuous 6-D representation (Zhou et al., 2019) of a rotation: its matrix's first two
/// columns, column-major `[r00, r10, r20, r01, r11, r21]`, as Diffusion Policy's
/// absolute-action pipeline stores it.
pub fn rotation_to_6d<T: RealField + Copy>(r: &Rotation3<T>) -> [T; 6] {
    let m = r.matrix();
    [
        m[(0, 0)],
        m[(1, 0)],
        m[(2, 0)],
        m[(0, 1)],
        m[(1, 1)],
        m[(2, 1)],
    ]
}

/// [`rotation_to_6d`] of a quaternion: the first two columns of its rotation matrix,
/// `[1 − 2(y² + z²), 2(xy + wz), 2(xz − wy), 2(xy − wz), 1 − 2(x² + z²), 2(yz + wx)]`.
pub fn quat_to_6d<T: RealField + Copy>(q: &UnitQuaternion<T>) -> [T; 6] {
    let (x, y, z, w) = (q.i, q.j, q.k, q.w);
    let (x2, y2, z2) = (x + x, y + y, z + z);
    let (xx, xy, xz) = (x * x2, x * y2, x * z2);
    let (yy, yz, zz) = (y * y2, y * z2, z * z2);
    let (wx, wy, wz) = (w * x2, w * y2, w * z2);
    let one = T::one();
    [
        one - (yy + zz),
        xy + wz,
        xz - wy,
        xy - wz,
        one - (xx + zz),
        yz + wx,
    ]
}

/// The rotation nearest in the Gram–Schmidt sense to a 6-D vector (e.g. a network output):
/// `b1 = a1/‖a1‖`, `b2 = (a2 − (b1·a2) b1)/‖·‖`, `b3 = b1 × b2`, columns `[b1 b2 b3]`.
///
/// Fails when a value is not finite or a column cannot be normalised (`a1` zero, or `a2`
/// parallel to `a1` so that nothing is left of it; `1/‖·‖` not finite and positive).
pub fn rotation_from_6d<T: RealField + Copy>(d: &[T; 6]) -> Result<Rotation3<T>> {
    let [b1, b2, b3] = orthonormal_basis(d)?;
    Ok(Rotation3::from_basis_unchecked(&[b1, b2, b3]))
}

/// The Gram–Schmidt columns of [`rotation_from_6d`].
fn orthonormal_basis<T: RealField + Copy>(d: &[T; 6]) -> Result<[Vector3<T>; 3]> {
    let degenerate = |reason| RotationError::DegenerateRotation {
        values: d.map(to_f64),
        reason,
    };
    if d.iter().any(|v| !v.is_finite()) {
        return Err(degenerate("a value is not finite"));
    }
    let a1 = Vector3::new(d[0], d[1], d[2]);
    let a2 = Vector3::new(d[3], d[4], d[5]);
    let b1 = try_normalize(&a1).ok_or_else(|| degenerate("the first column is zero"))?;
    let b2 = try_normalize(&(a2 - b1 * dot3(&b1, &a2)))
        .ok_or_else(|| degenerate("the second column is zero or parallel to the first"))?;
    let b3 = cross(&b1, &b2);
    Ok([b1, b2, b3])
}

/// [`rotation_from_6d`] as a unit quaternion (from the orthonormal columns by the branch on the
/// largest of `x², y², z², w²`, then normalised).
pub fn quat_from_6d<T: RealField + Copy>(d: &[T; 6]) -> Result<UnitQuaternion<T>> {
    let [c0, c1, c2] = orthonormal_basis(d)?;
    Ok(normalize4(quat_from_columns(&c0, &c1, &c2)))
}

/// The quaternion `(x, y, z, w)` of a rotation matrix given by its columns, branching on the
/// largest of `x², y², z², w²` for accuracy.
fn quat_from_columns<T: RealField + Copy>(
    c0: &Vector3<T>,
    c1: &Vector3<T>,
    c2: &Vector3<T>,
) -> [T; 4] {
    // `mij` is column i, row j.
    let (m00, m01, m02) = (c0.x, c0.y, c0.z);
    let (m10, m11, m12) = (c1.x, c1.y, c1.z);
    let (m20, m21, m22) = (c2.x, c2.y, c2.z);
    let (zero, one, half) = (T::zero(), T::one(), constant::<T>(0.5));
    if m22 <= zero {
        let dif10 = m11 - m00;
        let omm22 = one - m22;
        if dif10 <= zero {
            let four_xsq = omm22 - dif10;
            let inv = half / four_xsq.sqrt();
            [
                four_xsq * inv,
                (m01 + m10) * inv,
                (m02 + m20) * inv,
                (m12 - m21) * inv,
            ]
        } else {
            let four_ysq = omm22 + dif10;
            let inv = half / four_ysq.sqrt();
            [
                (m01 + m10) * inv,
                four_ysq * inv,
                (m12 + m21) * inv,
                (m20 - m02) * inv,
            ]
        }
    } else {
        let sum10 = m11 + m00;
        let opm22 = one + m22;
        if sum10 <= zero {
            let four_zsq = opm22 - sum10;
            let inv = half / four_zsq.sqrt();
            [
                (m02 + m20) * inv,
                (m12 + m21) * inv,
                four_zsq * inv,
                (m01 - m10) * inv,
            ]
        } else {
            let four_wsq = opm22 + sum10;
            let inv = half / four_wsq.sqrt();
            [
                (m12 - m21) * inv,
                (m20 - m02) * inv,
                (m01 - m10) * inv,
                four_wsq * inv,
            ]
        }
    }
}

/// `q / ‖q‖` for `q = (x, y, z, w)`, the squared norm summed as `(x² + z²) + (y² + w²)`.
fn normalize4<T: RealField + Copy>([x, y, z, w]: [T; 4]) -> UnitQuaternion<T> {
    let n = ((x * x + z * z) + (y * y + w * w)).sqrt();
    UnitQuaternion::new_unchecked(Quaternion::new(w / n, x / n, y / n, z / n))
}

/// The 6-D pose vector `[t; log q]` of an isometry (eq. 2's `T̂_obj`, translation in the
/// isometry's units, rotation as the half-angle log map of eq. 3).
///
/// ```
/// use nalgebra::{Isometry3, Vector3};
/// use poco_types::rotation::{pose_from_vector, pose_to_vector};
/// let pose = Isometry3::new(Vector3::new(0.01, 0.0, -0.02), Vector3::new(0.0, 0.3_f64, 0.0));
/// let v = pose_to_vector(&pose);
/// assert!((v[4] - 0.15).abs() < 1e-15); // half of the 0.3 rad rotation
/// let back = pose_from_vector(&v).unwrap();
/// assert!((back.to_homogeneous() - pose.to_homogeneous()).norm() < 1e-15);
/// ```
pub fn pose_to_vector<T: RealField + Copy>(pose: &Isometry3<T>) -> [T; 6] {
    let t = pose.translation.vector;
    let l = quat_log(&pose.rotation);
    [t.x, t.y, t.z, l.x, l.y, l.z]
}

/// The isometry of a 6-D pose vector `[t; log q]`; fails when a value is not finite.
pub fn pose_from_vector<T: RealField + Copy>(v: &[T; 6]) -> Result<Isometry3<T>> {
    if let Some(index) = v.iter().position(|x| !x.is_finite()) {
        return Err(RotationError::NonFinite {
            what: "pose vector",
            index,
        });
    }
    Ok(Isometry3::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        quat_exp(&Vector3::new(v[3], v[4], v[5])),
    ))
}

/// [`pose_to_vector`] of an f64 pose, as f32 (for learning targets).
pub fn pose_to_vector_f32(pose: &Isometry3<f64>) -> [f32; 6] {
    pose_to_vector(pose).map(|x| x as f32)
}

/// A rotation split as `q = swing · twist`, where `twist` is a rotation about the given axis
/// (expressed in the rotated body's own frame, i.e. applied first) and `swing` rotates about an
/// axis perpendicular to it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SwingTwist<T: RealField + Copy> {
    /// The part perpendicular to the axis: what remains observable.
    pub swing: UnitQuaternion<T>,
    /// The rotation about the axis.
    pub twist: UnitQuaternion<T>,
}

/// Swing–twist decomposition of `q` about `axis` (in the body frame of `q`): the twist is `q`'s
/// scalar part with its vector part projected onto the axis, normalised; the swing is
/// `q · twist⁻¹`. Since `q · R(axis, φ)` only changes the twist, the swing of an object pose is
/// unchanged by spinning the object about its axis: use it to remove an unobservable degree of
/// freedom (docs/methods.md §5) instead of zeroing one component of the log vector.
///
/// When `q` is a half turn about an axis perpendicular to `axis` the twist is undefined; the
/// identity is returned as the twist then (the swing is `q`).
pub fn swing_twist<T: RealField + Copy>(
    q: &UnitQuaternion<T>,
    axis: &Unit<Vector3<T>>,
) -> SwingTwist<T> {
    let v = q.imag();
    let p = axis.into_inner() * v.dot(axis);
    let raw = Quaternion::new(q.w, p.x, p.y, p.z);
    let n = raw.norm();
    let twist = if n <= T::default_epsilon() {
        UnitQuaternion::identity()
    } else {
        UnitQuaternion::new_unchecked(raw / n)
    };
    let swing = q * twist.inverse();
    SwingTwist { swing, twist }
}

/// The pose with the rotation about the object axis removed (swing kept, translation kept).
pub fn pose_without_twist<T: RealField + Copy>(
    pose: &Isometry3<T>,
    axis: &Unit<Vector3<T>>,
) -> Isometry3<T> {
    Isometry3::from_parts(pose.translation, swing_twist(&pose.rotation, axis).swing)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn angle_between(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
        a.angle_to(b)
    }

    /// Rotations spread over SO(3) from a fixed LCG (no crate dependency).
    fn rotations(count: usize) -> Vec<UnitQuaternion<f64>> {
        let mut s = 12345u64;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        (0..count)
            .map(|_| {
                UnitQuaternion::from_quaternion(Quaternion::new(next(), next(), next(), next()))
            })
            .collect()
    }

    #[test]
    fn log_exp_round_trip_recovers_the_rotation() {
        for q in rotations(500) {
            let back = quat_exp(&quat_log(&q));
            assert!(angle_between(&q, &back) < 1e-12);
            assert!(back.w >= 0.0);
            // exp(log(exp(l))) = l for l in the representative ball (‖l‖ < π/2).
            let l = quat_log(&q);
            assert!(l.norm() <= PI / 2.0 + 1e-15);
            assert!((quat_log(&quat_exp(&l)) - l).norm() < 1e-12);
        }
    }

    #[test]
    fn log_map_is_half_the_rotation_vector_and_matches_nalgebra() {
        for q in rotations(200) {
            let l = quat_log(&q);
            assert!((l.norm() - q.angle() / 2.0).abs() < 1e-12);
            assert!((rotation_vector(&q) - q.scaled_axis()).norm() < 1e-12);
            let r = from_rotation_vector(&q.scaled_axis());
            assert!(angle_between(&q, &r) < 1e-12);
        }
    }

    #[test]
    fn log_map_matches_eq3_modified_arccos_for_negative_q0() {
        // Eq. 3 written out: ac*(q0) = arccos(q0) for q0 ≥ 0, arccos(q0) − π for q0 < 0.
        for q in rotations(200) {
            let (q0, v) = (q.w, q.imag());
            let ac = if q0 >= 0.0 { q0.acos() } else { q0.acos() - PI };
            let expected = v / v.norm() * ac;
            assert!((quat_log(&q) - expected).norm() < 1e-9, "{q:?}");
        }
    }

    #[test]
    fn log_map_is_continuous_across_q_and_minus_q() {
        for q in rotations(200) {
            let neg = UnitQuaternion::new_unchecked(-q.into_inner());
            assert_eq!(quat_log(&q), quat_log(&neg));
        }
    }

    #[test]
    fn log_map_near_zero_angle_is_accurate_in_f32() {
        let axis = Unit::new_normalize(Vector3::new(0.3f32, -0.5, 0.8));
        for theta in [1e-7f32, 1e-5, 1e-4, 1e-3] {
            let q = UnitQuaternion::from_axis_angle(&axis, theta);
            let l = quat_log(&q);
            let rel = ((l.norm() - theta / 2.0) / (theta / 2.0)).abs();
            assert!(rel < 1e-5, "θ = {theta}: relative error {rel}");
            assert!((l.normalize() - axis.into_inner()).norm() < 1e-4);
            // arccos, by contrast, has lost the angle: cos(θ/2) rounds to 1 in f32.
            if theta <= 1e-4 {
                let naive = q.w.min(1.0).acos();
                assert!(((naive - theta / 2.0) / (theta / 2.0)).abs() > 0.1);
            }
        }
        assert_eq!(
            quat_log(&UnitQuaternion::<f32>::identity()),
            Vector3::zeros()
        );
    }

    #[test]
    fn log_map_near_pi_is_half_pi_long_and_flips_across_pi() {
        let axis = Unit::new_normalize(Vector3::new(1.0, 2.0, -0.5));
        let at_pi = UnitQuaternion::from_axis_angle(&axis, PI);
        let l = quat_log(&at_pi);
        assert!((l.norm() - PI / 2.0).abs() < 1e-12);
        assert!(angle_between(&quat_exp(&l), &at_pi) < 1e-12);
        let eps = 1e-6;
        let below = quat_log(&UnitQuaternion::from_axis_angle(&axis, PI - eps));
        let above = quat_log(&UnitQuaternion::from_axis_angle(&axis, PI + eps));
        // Just below π: ≈ (π/2)·axis. Just above: the same rotation as π − ε about −axis.
        assert!((below - axis.into_inner() * (PI - eps) / 2.0).norm() < 1e-9);
        assert!((above + axis.into_inner() * (PI - eps) / 2.0).norm() < 1e-9);
        assert!(((below - above).norm() - (PI - eps)).abs() < 1e-9);
        // Away from π the map is continuous: a small step in rotation, a small step in log.
        let a = quat_log(&UnitQuaternion::from_axis_angle(&axis, 2.0));
        let b = quat_log(&UnitQuaternion::from_axis_angle(&axis, 2.0 + eps));
        assert!((a - b).norm() < eps);
    }

    #[test]
    fn six_d_round_trip_and_layout() {
        assert_eq!(
            rotation_to_6d(&Rotation3::<f64>::identity()),
            [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]
        );
        let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), PI / 2.0);
        let d = rotation_to_6d(&rz);
        // First column of Rz(90°) is (0, 1, 0), second (−1, 0, 0).
        let expected = [0.0, 1.0, 0.0, -1.0, 0.0, 0.0];
        for k in 0..6 {
            assert!((d[k] - expected[k]).abs() < 1e-15);
        }
        for q in rotations(200) {
            let back = quat_from_6d(&quat_to_6d(&q)).unwrap();
            assert!(angle_between(&q, &back) < 1e-12);
        }
    }

    #[test]
    fn six_d_gram_schmidt_orthonormalises_noisy_columns() {
        let d = [2.0, 0.0, 0.0, 0.5, 3.0, 0.0];
        let r = rotation_from_6d(&d).unwrap();
        let m = r.matrix();
        assert!((m - nalgebra::Matrix3::identity()).norm() < 1e-15);
        let d = [0.3f32, -1.2, 0.4, 0.9, 0.1, 0.7];
        let r = rotation_from_6d(&d).unwrap();
        let m = r.matrix();
        assert!((m.transpose() * m - nalgebra::Matrix3::identity()).norm() < 1e-6);
        assert!((m.determinant() - 1.0).abs() < 1e-6);
        let a1 = Vector3::new(0.3f32, -1.2, 0.4).normalize();
        assert!((m.column(0) - a1).norm() < 1e-6);
    }

    #[test]
    fn six_d_rejects_degenerate_columns() {
        assert!(rotation_from_6d(&[0.0, 0.0, 0.0, 0.0, 1.0, 0.0]).is_err());
        assert!(rotation_from_6d(&[1.0, 0.0, 0.0, 2.0, 0.0, 0.0]).is_err());
        assert!(rotation_from_6d(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]).is_err());
        assert!(rotation_from_6d(&[f64::NAN, 0.0, 0.0, 0.0, 1.0, 0.0]).is_err());
    }

    #[test]
    fn pose_vector_of_a_hand_worked_pose() {
        let pose = Isometry3::from_parts(
            Translation3::new(1.0, 2.0, 3.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), PI / 2.0),
        );
        let v = pose_to_vector(&pose);
        let expected = [1.0, 2.0, 3.0, 0.0, 0.0, PI / 4.0];
        for k in 0..6 {
            assert!((v[k] - expected[k]).abs() < 1e-15);
        }
        let f = pose_to_vector_f32(&pose);
        assert!((f[5] - std::f32::consts::FRAC_PI_4).abs() < 1e-7);
        assert!(matches!(
            pose_from_vector(&[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0]),
            Err(RotationError::NonFinite { index: 1, .. })
        ));
    }

    #[test]
    fn swing_is_invariant_to_spinning_about_the_object_axis() {
        let axis = Unit::new_normalize(Vector3::new(0.2, -0.1, 1.0));
        for q in rotations(100) {
            let st = swing_twist(&q, &axis);
            assert!(angle_between(&(st.swing * st.twist), &q) < 1e-12);
            // The twist turns about the axis; the swing about a perpendicular one.
            if let Some((twist_axis, angle)) = st.twist.axis_angle()
                && angle > 1e-9
            {
                assert!(twist_axis.cross(&axis).norm() < 1e-9);
            }
            assert!(st.swing.imag().dot(&axis).abs() < 1e-12);
            for phi in [0.3, 1.7, -2.5, PI] {
                let spun = q * UnitQuaternion::from_axis_angle(&axis, phi);
                let s2 = swing_twist(&spun, &axis).swing;
                assert!(angle_between(&s2, &st.swing) < 1e-9);
            }
        }
    }

    #[test]
    fn pure_twist_has_identity_swing_and_pose_keeps_translation() {
        let axis = Vector3::z_axis();
        let q = UnitQuaternion::from_axis_angle(&axis, 1.1);
        let st = swing_twist(&q, &axis);
        assert!(st.swing.angle() < 1e-12);
        let pose = Isometry3::from_parts(Translation3::new(0.1, 0.2, 0.3), q);
        let p = pose_without_twist(&pose, &axis);
        assert_eq!(p.translation, pose.translation);
        assert!(p.rotation.angle() < 1e-12);
        // Half turn about a perpendicular axis: twist undefined, identity returned.
        let flip = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI);
        let st = swing_twist(&flip, &axis);
        assert!(angle_between(&st.swing, &flip) < 1e-12);
    }
}
