//! A StructFormer prediction for one object as the relative arm motion the firmware sends
//! (`ArmCommand::MoveBy`). contract §5: the object's points move as
//! `p' = T_s (R_k (p - c_k) + t_k)`, so the centroid `c_k` goes to `T_s t_k` and the object
//! turns by the yaw of `R_s R_k` (tilts cannot be placed top-down).
//!
//! Rotations go through unit quaternions (the predicted matrices are orthonormal only up to
//! rounding; the quaternion's normalisation projects them onto rotations) in plain scalar
//! f32 with `libm`, so the host and the Cortex-M firmware get the same bits.

type Quat = [f32; 4]; // x, y, z, w

/// Quaternion of the rotation matrix in `p[3..12]` (row-major), normalised.
fn quat_of(p: &[f32; 12]) -> Quat {
    // columns of R: x axis (m00, m01, m02) = (R00, R10, R20), ...
    let (m00, m01, m02) = (p[3], p[6], p[9]);
    let (m10, m11, m12) = (p[4], p[7], p[10]);
    let (m20, m21, m22) = (p[5], p[8], p[11]);
    // the branch on the largest component keeps the square root away from zero
    let q = if m22 <= 0.0 {
        let dif10 = m11 - m00;
        let omm22 = 1.0 - m22;
        if dif10 <= 0.0 {
            let f = omm22 - dif10;
            let s = 0.5 / libm::sqrtf(f);
            [f * s, (m01 + m10) * s, (m02 + m20) * s, (m12 - m21) * s]
        } else {
            let f = omm22 + dif10;
            let s = 0.5 / libm::sqrtf(f);
            [(m01 + m10) * s, f * s, (m12 + m21) * s, (m20 - m02) * s]
        }
    } else {
        let sum10 = m11 + m00;
        let opm22 = 1.0 + m22;
        if sum10 <= 0.0 {
            let f = opm22 - sum10;
            let s = 0.5 / libm::sqrtf(f);
            [(m02 + m20) * s, (m12 + m21) * s, f * s, (m01 - m10) * s]
        } else {
            let f = opm22 + sum10;
            let s = 0.5 / libm::sqrtf(f);
            [(m12 - m21) * s, (m20 - m02) * s, (m01 - m10) * s, f * s]
        }
    };
    let n = 1.0 / libm::sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    [q[0] * n, q[1] * n, q[2] * n, q[3] * n]
}

fn mul(a: Quat, b: Quat) -> Quat {
    let [ax, ay, az, aw] = a;
    let [bx, by, bz, bw] = b;
    [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]
}

/// `q v q*` for a unit quaternion.
fn rotate(q: Quat, v: [f32; 3]) -> [f32; 3] {
    let [x, y, z, w] = q;
    // t = 2 (q_v x v); v' = v + w t + q_v x t
    let t = [
        2.0 * (y * v[2] - z * v[1]),
        2.0 * (z * v[0] - x * v[2]),
        2.0 * (x * v[1] - y * v[0]),
    ];
    [
        v[0] + w * t[0] + (y * t[2] - z * t[1]),
        v[1] + w * t[1] + (z * t[0] - x * t[2]),
        v[2] + w * t[2] + (x * t[1] - y * t[0]),
    ]
}

/// The motion for one object: `(from, to, yaw)` with `from` the observed centroid `c_k`,
/// `to = T_s t_k` and `yaw` the heading of `R_s R_k`'s x axis (radians, world frame).
pub fn move_by(
    structure: &[f32; 12],
    object: &[f32; 12],
    centroid: [f32; 3],
) -> ([f32; 3], [f32; 3], f32) {
    let qs = quat_of(structure);
    let qk = quat_of(object);
    let r = rotate(qs, [object[0], object[1], object[2]]);
    let to = [
        r[0] + structure[0],
        r[1] + structure[1],
        r[2] + structure[2],
    ];
    let x = rotate(mul(qs, qk), [1.0, 0.0, 0.0]);
    (centroid, to, libm::atan2f(x[1], x[0]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(t: [f32; 3], yaw: f32) -> [f32; 12] {
        let (s, c) = (libm::sinf(yaw), libm::cosf(yaw));
        [t[0], t[1], t[2], c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0]
    }

    #[test]
    fn the_centroid_goes_to_the_structure_frame_place_and_yaws_add() {
        // structure frame at (0.5, 0.1, 0) turned 90 degrees; object at (0.1, 0, 0.02) in it, turned 30 degrees
        let sp = pose([0.5, 0.1, 0.0], core::f32::consts::FRAC_PI_2);
        let op = pose([0.1, 0.0, 0.02], core::f32::consts::FRAC_PI_6);
        let (from, to, yaw) = move_by(&sp, &op, [0.3, -0.2, 0.01]);
        assert_eq!(from, [0.3, -0.2, 0.01]);
        assert!(
            (to[0] - 0.5).abs() < 1e-6 && (to[1] - 0.2).abs() < 1e-6 && (to[2] - 0.02).abs() < 1e-6,
            "{to:?}"
        );
        let want = core::f32::consts::FRAC_PI_2 + core::f32::consts::FRAC_PI_6;
        assert!((yaw - want).abs() < 1e-5, "{yaw} vs {want}");
    }

    #[test]
    fn every_quaternion_branch_recovers_the_rotation() {
        // half turns about x, y, z and the identity take the four branches
        let mats: [[f32; 9]; 4] = [
            [1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0],
            [-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0],
            [-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0],
            [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        ];
        for m in mats {
            let mut p = [0.0; 12];
            p[3..].copy_from_slice(&m);
            let q = quat_of(&p);
            for (k, axis) in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
                .into_iter()
                .enumerate()
            {
                let v = rotate(q, axis);
                for (row, got) in v.iter().enumerate() {
                    assert!(
                        (got - m[row * 3 + k]).abs() < 1e-6,
                        "{m:?}: column {k} row {row}: {got}"
                    );
                }
            }
        }
    }
}
