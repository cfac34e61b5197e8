//! Contract §5: 6D rotation representation (Zhou et al. 2019) to a rotation matrix, and poses.

/// A pose as the network uses it: `[x, y, z, R00, R01, R02, R10, R11, R12, R20, R21, R22]`.
pub type Pose12 = [f32; POSE_LEN];

/// Numbers in a [`Pose12`]: the translation, then the rotation row by row.
pub(crate) const POSE_LEN: usize = 12;

fn norm3(v: &[f32; 3]) -> f32 {
    libm::sqrtf((v[0] * v[0] + v[1] * v[1]) + v[2] * v[2])
}

fn cross(a: &[f32; 3], b: &[f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// `e1 = a/max(|a|,1e-8)`, `e3 = normalize(e1 x b)`, `e2 = e3 x e1`; `R = [e1 e2 e3]` (columns),
/// returned row-major.
pub fn rotation_from_6d(a: [f32; 3], b: [f32; 3]) -> [[f32; 3]; 3] {
    let na = norm3(&a).max(1e-8);
    let e1 = [a[0] / na, a[1] / na, a[2] / na];
    let e3r = cross(&e1, &b);
    let n3 = norm3(&e3r).max(1e-8);
    let e3 = [e3r[0] / n3, e3r[1] / n3, e3r[2] / n3];
    let e2 = cross(&e3, &e1);
    [
        [e1[0], e2[0], e3[0]],
        [e1[1], e2[1], e3[1]],
        [e1[2], e2[2], e3[2]],
    ]
}

/// Network head output `[x, y, z, a(3), b(3)]` to a 12-number pose.
pub fn pose_from_output(o: &[f32; 9]) -> Pose12 {
    let r = rotation_from_6d([o[3], o[4], o[5]], [o[6], o[7], o[8]]);
    [
        o[0], o[1], o[2], r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1],
        r[2][2],
    ]
}

/// A rigid transform `p' = R p + t` (rotation row-major).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Transform {
    pub rotation: [[f32; 3]; 3],
    pub translation: [f32; 3],
}

impl Transform {
    pub fn from_pose(p: &Pose12) -> Self {
        Transform {
            rotation: [[p[3], p[4], p[5]], [p[6], p[7], p[8]], [p[9], p[10], p[11]]],
            translation: [p[0], p[1], p[2]],
        }
    }
    fn rot(&self, v: &[f32; 3]) -> [f32; 3] {
        let r = &self.rotation;
        [
            (r[0][0] * v[0] + r[0][1] * v[1]) + r[0][2] * v[2],
            (r[1][0] * v[0] + r[1][1] * v[1]) + r[1][2] * v[2],
            (r[2][0] * v[0] + r[2][1] * v[1]) + r[2][2] * v[2],
        ]
    }
    /// `R p + t`.
    pub fn apply(&self, p: &[f32; 3]) -> [f32; 3] {
        let q = self.rot(p);
        [
            q[0] + self.translation[0],
            q[1] + self.translation[1],
            q[2] + self.translation[2],
        ]
    }
    /// World motion of an object's points: `p' = T_s (R_k (p - c_k) + t_k)`
    /// = `(R_s R_k) p + R_s (t_k - R_k c_k) + t_s`.
    pub fn world_motion(structure: &Pose12, object: &Pose12, centroid: &[f32; 3]) -> Self {
        let ts = Transform::from_pose(structure);
        let tk = Transform::from_pose(object);
        let mut rot = [[0.0f32; 3]; 3];
        for (i, row) in rot.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (ts.rotation[i][0] * tk.rotation[0][j]
                    + ts.rotation[i][1] * tk.rotation[1][j])
                    + ts.rotation[i][2] * tk.rotation[2][j];
            }
        }
        let rc = tk.rot(centroid);
        let local = [
            tk.translation[0] - rc[0],
            tk.translation[1] - rc[1],
            tk.translation[2] - rc[2],
        ];
        let t = ts.apply(&local);
        Transform {
            rotation: rot,
            translation: t,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_and_orthonormal() {
        let r = rotation_from_6d([2.0, 0.0, 0.0], [0.0, 3.0, 0.0]);
        assert_eq!(r, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        let r = rotation_from_6d([0.3, -1.2, 0.5], [0.7, 0.1, -0.4]);
        for i in 0..3 {
            for j in 0..3 {
                let d: f32 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
                let e = if i == j { 1.0 } else { 0.0 };
                assert!((d - e).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn world_motion_matches_composition() {
        let s = pose_from_output(&[0.5, -0.1, 0.02, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0]);
        let o = pose_from_output(&[0.1, 0.2, 0.0, 1.0, 0.2, 0.0, 0.0, 1.0, 0.3]);
        let c = [0.3, 0.4, 0.05];
        let t = Transform::world_motion(&s, &o, &c);
        let p = [0.35, 0.38, 0.07];
        let direct = {
            let tk = Transform::from_pose(&o);
            let q = tk.apply(&[p[0] - c[0], p[1] - c[1], p[2] - c[2]]);
            Transform::from_pose(&s).apply(&q)
        };
        let via = t.apply(&p);
        for k in 0..3 {
            assert!((direct[k] - via[k]).abs() < 1e-6);
        }
    }
}
