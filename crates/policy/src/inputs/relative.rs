//! Relative action chunks (`action.representation = "relative"`): every action of a chunk
//! expressed against the TCP pose `(p, R)` of the newest observation.
//!
//! For an absolute action `(p_k, [a_k; b_k], g_k)` — position, the first two columns of its
//! rotation matrix (the continuous 6-D representation) and the gripper command — the relative
//! one is `(p_k − p, [Rᵀ a_k; Rᵀ b_k], g_k)`: the translation in the base frame, the rotation
//! `Rᵀ R_k` by its two columns (linear in them, so no re-orthonormalisation is needed and the
//! map is exactly invertible), the gripper unchanged. The current rotation `R` comes from the
//! state's 6-D by Gram–Schmidt.

use poco_data::ACTION_DIM;
use poco_sim::math::{Mat3, Vec3, rotation_from_6d};

use crate::error::{EvalError, Result};

/// The TCP pose `(p, R)` in a robot-state vector (`[p; 6-D rotation; opening]`).
fn tcp_of(state: &[f32]) -> Result<(Vec3, Mat3)> {
    if state.len() < 9 {
        return Err(EvalError::Input {
            what: "relative actions",
            message: format!("the state has {} values, the TCP pose needs 9", state.len()),
        });
    }
    let mut r6 = [0.0; 6];
    r6.copy_from_slice(&state[3..9]);
    let q = rotation_from_6d(&r6).ok_or_else(|| EvalError::Input {
        what: "relative actions",
        message: format!("the state's TCP rotation {r6:?} is not a rotation"),
    })?;
    Ok((Vec3::new(state[0], state[1], state[2]), Mat3::from_quat(q)))
}

fn check_chunk(chunk: &[f32]) -> Result<()> {
    if chunk.is_empty() || !chunk.len().is_multiple_of(ACTION_DIM) {
        return Err(EvalError::Input {
            what: "relative actions",
            message: format!(
                "a chunk of {} values is not a whole number of {ACTION_DIM}-value actions",
                chunk.len()
            ),
        });
    }
    Ok(())
}

/// Rewrites absolute actions (`[H·ACTION_DIM]`) relative to the TCP pose in `state`.
pub fn to_relative(chunk: &mut [f32], state: &[f32]) -> Result<()> {
    check_chunk(chunk)?;
    let (p, r) = tcp_of(state)?;
    let rt = r.transpose();
    for a in chunk.chunks_exact_mut(ACTION_DIM) {
        for (i, c) in p.to_array().iter().enumerate() {
            a[i] -= c;
        }
        let x = rt * Vec3::new(a[3], a[4], a[5]);
        let y = rt * Vec3::new(a[6], a[7], a[8]);
        a[3..6].copy_from_slice(&x.to_array());
        a[6..9].copy_from_slice(&y.to_array());
    }
    Ok(())
}

/// Undoes [`to_relative`] for the TCP pose in `state`.
pub fn to_absolute(chunk: &mut [f32], state: &[f32]) -> Result<()> {
    check_chunk(chunk)?;
    let (p, r) = tcp_of(state)?;
    for a in chunk.chunks_exact_mut(ACTION_DIM) {
        for (i, c) in p.to_array().iter().enumerate() {
            a[i] += c;
        }
        let x = r * Vec3::new(a[3], a[4], a[5]);
        let y = r * Vec3::new(a[6], a[7], a[8]);
        a[3..6].copy_from_slice(&x.to_array());
        a[6..9].copy_from_slice(&y.to_array());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use poco_sim::math::{Quat, rotation_to_6d};

    fn state(p: [f32; 3], q: Quat) -> Vec<f32> {
        let mut s = p.to_vec();
        s.extend_from_slice(&rotation_to_6d(q));
        s.push(0.04);
        s
    }

    #[test]
    fn hand_worked_quarter_turn() {
        // TCP at (1, 2, 3) turned 90° about z: R maps x → y, y → −x.
        let s = state(
            [1.0, 2.0, 3.0],
            Quat::from_rotation_z(std::f32::consts::FRAC_PI_2),
        );
        // An action at (1.5, 2, 3) with the same rotation and gripper 0.7.
        let mut a = vec![1.5, 2.0, 3.0];
        a.extend_from_slice(&rotation_to_6d(Quat::from_rotation_z(
            std::f32::consts::FRAC_PI_2,
        )));
        a.push(0.7);
        to_relative(&mut a, &s).unwrap();
        // Translation in the base frame; the relative rotation is the identity: columns
        // (1, 0, 0) and (0, 1, 0).
        let want = [0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.7];
        for (g, w) in a.iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "{a:?}");
        }
    }

    #[test]
    fn round_trip_and_identity_at_the_current_pose() {
        let q =
            Quat::from_rotation_x(3.0) * Quat::from_rotation_y(0.2) * Quat::from_rotation_z(-1.1);
        let s = state([0.47, -0.1, 0.2], q);
        let mut chunk = Vec::new();
        for k in 0..4 {
            let qk = Quat::from_rotation_y(0.1 * k as f32) * q;
            chunk.extend_from_slice(&[0.47 + 0.01 * k as f32, -0.1, 0.2 - 0.005 * k as f32]);
            chunk.extend_from_slice(&rotation_to_6d(qk));
            chunk.push(k as f32 / 3.0);
        }
        let original = chunk.clone();
        to_relative(&mut chunk, &s).unwrap();
        // The first action is the current pose: zero translation, identity rotation.
        for (g, w) in chunk[..9]
            .iter()
            .zip([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
        {
            assert!((g - w).abs() < 1e-5, "{:?}", &chunk[..9]);
        }
        to_absolute(&mut chunk, &s).unwrap();
        for (g, w) in chunk.iter().zip(&original) {
            assert!((g - w).abs() < 1e-5);
        }
    }

    #[test]
    fn bad_inputs_are_named() {
        let s = state([0.0; 3], Quat::IDENTITY);
        let err = to_relative(&mut [0.0; 7], &s).unwrap_err().to_string();
        assert!(err.contains("whole number"), "{err}");
        let err = to_absolute(&mut [0.0; 10], &[0.0; 4])
            .unwrap_err()
            .to_string();
        assert!(err.contains("needs 9"), "{err}");
        let mut bad = s.clone();
        bad[3..9].fill(f32::NAN);
        let err = to_relative(&mut [0.0; 10], &bad).unwrap_err().to_string();
        assert!(err.contains("not a rotation"), "{err}");
    }
}
