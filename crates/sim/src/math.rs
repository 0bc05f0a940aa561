//! Rigid-body math at rapier's boundary (glam types) and the pose encodings poco's records use.
//!
//! - 6-D rotation (docs/methods.md §5): the first two columns of the rotation matrix, column-major
//!   `[r00, r10, r20, r01, r11, r21]`; decoded by Gram–Schmidt.
//! - In-hand pose vector (paper eq. 3): `[t (m); log q (rad)]` with the quaternion log map
//!   `log q = θ/2 · v/‖v‖` of the representative with `q0 ≥ 0`, the angle taken as
//!   `atan2(‖v‖, q0)` for f32 precision near zero.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use poco_types::rotation;

pub use rapier3d::math::{Mat3, Pose3 as Pose, Rot3 as Quat, Vec3};

/// A glam quaternion as nalgebra's (a copy of the four components, no arithmetic).
pub fn to_na_quat(q: Quat) -> UnitQuaternion<f32> {
    UnitQuaternion::new_unchecked(Quaternion::new(q.w, q.x, q.y, q.z))
}

/// An nalgebra quaternion as glam's (a copy of the four components).
pub fn from_na_quat(q: &UnitQuaternion<f32>) -> Quat {
    Quat::from_xyzw(q.i, q.j, q.k, q.w)
}

fn to_na_vec(v: Vec3) -> Vector3<f32> {
    Vector3::new(v.x, v.y, v.z)
}

fn from_na_vec(v: &Vector3<f32>) -> Vec3 {
    Vec3::new(v.x, v.y, v.z)
}

/// The 6-D representation of a rotation: its matrix's first two columns, column-major
/// ([`poco_types::rotation::quat_to_6d`]).
pub fn rotation_to_6d(q: Quat) -> [f32; 6] {
    rotation::quat_to_6d(&to_na_quat(q))
}

/// The rotation closest to a 6-D representation (Gram–Schmidt on the two columns,
/// [`poco_types::rotation::quat_from_6d`]); `None` when the columns are not finite or
/// (nearly) parallel.
pub fn rotation_from_6d(r: &[f32; 6]) -> Option<Quat> {
    rotation::quat_from_6d(r).ok().map(|q| from_na_quat(&q))
}

/// The quaternion log map of paper eq. 3 (half the rotation vector), on the `q0 ≥ 0` side
/// ([`poco_types::rotation::quat_log`]).
pub fn quat_log(q: Quat) -> Vec3 {
    from_na_vec(&rotation::quat_log(&to_na_quat(q)))
}

/// The inverse of [`quat_log`] ([`poco_types::rotation::quat_exp`]).
pub fn quat_exp(l: Vec3) -> Quat {
    from_na_quat(&rotation::quat_exp(&to_na_vec(l)))
}

/// The 6-D pose vector `[t; log q]` of a relative pose.
pub fn pose_to_vector(p: &Pose) -> [f32; 6] {
    let l = quat_log(p.rotation);
    [
        p.translation.x,
        p.translation.y,
        p.translation.z,
        l.x,
        l.y,
        l.z,
    ]
}

/// The relative pose of a 6-D pose vector (not checked for finiteness: a NaN stays a NaN).
pub fn pose_from_vector(v: &[f32; 6]) -> Pose {
    Pose::from_parts(
        Vec3::new(v[0], v[1], v[2]),
        quat_exp(Vec3::new(v[3], v[4], v[5])),
    )
}

/// Angle of a rotation, radians in `[0, π]` ([`poco_types::rotation::rotation_angle`]).
pub fn rotation_angle(q: Quat) -> f32 {
    rotation::rotation_angle(&to_na_quat(q))
}

/// Array form of a vector.
pub fn arr(v: Vec3) -> [f32; 3] {
    [v.x, v.y, v.z]
}

/// Quaternion as `(x, y, z, w)`.
pub fn quat_arr(q: Quat) -> [f32; 4] {
    [q.x, q.y, q.z, q.w]
}

/// Rotation about the world z axis followed by nothing else.
pub fn yaw(angle: f32) -> Quat {
    Quat::from_rotation_z(angle)
}

/// The gripper's nominal "pointing down" orientation: TCP z along −Z (approach), TCP y (the
/// closing axis) along +X, so the front camera looks along the closing axis and the front
/// finger hides the grasped part; then rotated by `yaw` about the world vertical.
pub fn tcp_down(yaw_angle: f32) -> Quat {
    let m = Mat3::from_cols(Vec3::Y, Vec3::X, -Vec3::Z);
    (Quat::from_rotation_z(yaw_angle) * Quat::from_mat3(&m)).normalize()
}

/// Wrap an angle to `(-π, π]`.
pub fn wrap_angle(a: f32) -> f32 {
    let mut a = a % std::f32::consts::TAU;
    if a > std::f32::consts::PI {
        a -= std::f32::consts::TAU;
    } else if a <= -std::f32::consts::PI {
        a += std::f32::consts::TAU;
    }
    a
}

/// The representative of an angle modulo `period` closest to zero.
pub fn wrap_symmetric(a: f32, period: f32) -> f32 {
    let r = a - period * (a / period).round();
    if r.is_finite() { r } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The glam implementations the simulator used before the maps moved to poco-types: the
    /// reference the adapters must reproduce bit for bit.
    mod glam_reference {
        use super::super::{Mat3, Quat, Vec3};

        /// The 6-D representation of a rotation: its matrix's first two columns, column-major.
        pub(super) fn rotation_to_6d(q: Quat) -> [f32; 6] {
            let m = Mat3::from_quat(q);
            [
                m.x_axis.x, m.x_axis.y, m.x_axis.z, m.y_axis.x, m.y_axis.y, m.y_axis.z,
            ]
        }

        /// The rotation closest to a 6-D representation (Gram–Schmidt on the two columns); `None` when
        /// the columns are not finite or (nearly) parallel.
        pub(super) fn rotation_from_6d(r: &[f32; 6]) -> Option<Quat> {
            if r.iter().any(|v| !v.is_finite()) {
                return None;
            }
            let a = Vec3::new(r[0], r[1], r[2]);
            let b = Vec3::new(r[3], r[4], r[5]);
            let x = a.try_normalize()?;
            let y = (b - x * x.dot(b)).try_normalize()?;
            let z = x.cross(y);
            Some(Quat::from_mat3(&Mat3::from_cols(x, y, z)).normalize())
        }

        /// The quaternion log map of paper eq. 3 (half the rotation vector), on the `q0 ≥ 0` side.
        pub(super) fn quat_log(q: Quat) -> Vec3 {
            let q = if q.w < 0.0 { -q } else { q };
            let v = Vec3::new(q.x, q.y, q.z);
            let n = v.length();
            if n == 0.0 {
                return Vec3::ZERO;
            }
            let half_angle = n.atan2(q.w);
            v * (half_angle / n)
        }

        /// The inverse of [`quat_log`].
        pub(super) fn quat_exp(l: Vec3) -> Quat {
            let half_angle = l.length();
            if half_angle == 0.0 {
                return Quat::IDENTITY;
            }
            let axis = l / half_angle;
            Quat::from_axis_angle(axis, 2.0 * half_angle)
        }

        /// Angle of a rotation, radians in `[0, π]`.
        pub(super) fn rotation_angle(q: Quat) -> f32 {
            let q = if q.w < 0.0 { -q } else { q };
            2.0 * Vec3::new(q.x, q.y, q.z).length().atan2(q.w)
        }
    }

    /// Random unit quaternions and 6-D vectors from a fixed LCG.
    fn lcg(seed: u64) -> impl FnMut() -> f32 {
        let mut s = seed;
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        }
    }

    #[test]
    fn adapters_reproduce_the_glam_maps_bit_for_bit() {
        let mut next = lcg(99);
        let bits = |q: Quat| [q.x, q.y, q.z, q.w].map(f32::to_bits);
        let vbits = |v: Vec3| [v.x, v.y, v.z].map(f32::to_bits);
        for i in 0..200_000 {
            let raw = Quat::from_xyzw(next(), next(), next(), next());
            if raw.length() < 1e-3 {
                continue;
            }
            let q = raw.normalize();
            assert_eq!(
                vbits(quat_log(q)),
                vbits(glam_reference::quat_log(q)),
                "log {q:?}"
            );
            assert_eq!(
                rotation_to_6d(q).map(f32::to_bits),
                glam_reference::rotation_to_6d(q).map(f32::to_bits),
                "6d {q:?}"
            );
            assert_eq!(
                rotation_angle(q).to_bits(),
                glam_reference::rotation_angle(q).to_bits()
            );
            // Vectors of any length, including past the π/2 ball and tiny ones.
            let scale = [1e-6, 0.3, 1.0, 2.5][i % 4];
            let l = Vec3::new(next(), next(), next()) * scale;
            assert_eq!(
                bits(quat_exp(l)),
                bits(glam_reference::quat_exp(l)),
                "exp {l:?}"
            );
            let v = [next(), next(), next(), l.x, l.y, l.z];
            let pose = pose_from_vector(&v);
            assert_eq!(bits(pose.rotation), bits(glam_reference::quat_exp(l)));
            let back = pose_to_vector(&pose);
            let log = glam_reference::quat_log(pose.rotation);
            assert_eq!(
                back.map(f32::to_bits),
                [v[0], v[1], v[2], log.x, log.y, log.z].map(f32::to_bits)
            );
            // 6-D vectors: noisy, unnormalised columns, as a policy outputs them.
            let r = [next(), next(), next(), next(), next(), next()];
            match (rotation_from_6d(&r), glam_reference::rotation_from_6d(&r)) {
                (Some(a), Some(b)) => assert_eq!(bits(a), bits(b), "from 6d {r:?}"),
                (None, None) => {}
                (a, b) => panic!("from 6d {r:?}: {a:?} vs {b:?}"),
            }
            let clean = rotation_to_6d(q);
            assert_eq!(
                rotation_from_6d(&clean).map(bits),
                glam_reference::rotation_from_6d(&clean).map(bits)
            );
        }
        assert_eq!(quat_exp(Vec3::ZERO), glam_reference::quat_exp(Vec3::ZERO));
        assert_eq!(
            quat_log(Quat::IDENTITY),
            glam_reference::quat_log(Quat::IDENTITY)
        );
        for r in [
            [0.0; 6],
            [1.0, 0.0, 0.0, 2.0, 0.0, 0.0],
            [f32::INFINITY, 0.0, 0.0, 0.0, 1.0, 0.0],
        ] {
            assert_eq!(rotation_from_6d(&r), glam_reference::rotation_from_6d(&r));
        }
    }

    #[test]
    fn rotation_6d_round_trips() {
        let q = Quat::from_euler(glam_euler(), 0.3, -1.2, 2.5);
        let back = rotation_from_6d(&rotation_to_6d(q)).unwrap();
        assert!(rotation_angle(back.inverse() * q) < 1e-5);
    }

    fn glam_euler() -> rapier3d::math::glamx::EulerRot {
        rapier3d::math::glamx::EulerRot::XYZ
    }

    #[test]
    fn quat_log_is_half_the_rotation_vector() {
        // A rotation by θ = 0.8 rad about z: log q = (0, 0, 0.4) (hand-worked).
        let l = quat_log(Quat::from_rotation_z(0.8));
        assert!((l - Vec3::new(0.0, 0.0, 0.4)).length() < 1e-6);
        // The q0 < 0 representative maps to the same vector.
        let l2 = quat_log(-Quat::from_rotation_z(0.8));
        assert!((l2 - l).length() < 1e-6);
        let q = quat_exp(Vec3::new(0.1, -0.2, 0.3));
        assert!((quat_log(q) - Vec3::new(0.1, -0.2, 0.3)).length() < 1e-6);
    }

    #[test]
    fn tcp_down_points_down_and_closes_along_x() {
        let m = Mat3::from_quat(tcp_down(0.0));
        assert!((m.z_axis - (-Vec3::Z)).length() < 1e-6);
        assert!((m.y_axis - Vec3::X).length() < 1e-6);
        assert!((m.determinant() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn degenerate_6d_is_rejected() {
        assert!(rotation_from_6d(&[1.0, 0.0, 0.0, 2.0, 0.0, 0.0]).is_none());
        assert!(rotation_from_6d(&[f32::NAN, 0.0, 0.0, 0.0, 1.0, 0.0]).is_none());
    }
}
