//! Panda kinematics from Franka's published modified-DH (Craig) parameters: forward
//! kinematics, the geometric Jacobian, damped-least-squares IK with joint limits, and the
//! URDF generated from the same numbers (committed as `assets/panda.urdf`).

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

/// Modified-DH `a_{i-1}` (m).
pub const DH_A: [f64; 7] = [0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088];
/// Modified-DH `d_i` (m).
pub const DH_D: [f64; 7] = [0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0];
/// Modified-DH `alpha_{i-1}` (rad).
pub const DH_ALPHA: [f64; 7] = [
    0.0, -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2,
];
/// Flange offset along joint-7 z.
pub const FLANGE_D: f64 = 0.107;
/// Tool centre point beyond the flange (between the fingertips).
pub const TCP_D: f64 = 0.1034;
/// Hand rotation about the flange z.
pub const HAND_YAW: f64 = -FRAC_PI_4;
/// Height of the finger joints above the flange (Franka hand).
pub const FINGER_Z: f64 = 0.0584;
/// Joint limits (rad).
pub const Q_MIN: [f64; 7] = [
    -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
];
pub const Q_MAX: [f64; 7] = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];
/// Joint speed limits (rad/s).
pub const QD_MAX: [f64; 7] = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];
/// Finger travel (m, each).
pub const FINGER_MAX: f64 = 0.04;
/// Franka's "ready" configuration; tool pointing straight down.
pub const Q_HOME: [f64; 7] = [
    0.0,
    -FRAC_PI_4,
    0.0,
    -3.0 * FRAC_PI_4,
    0.0,
    FRAC_PI_2,
    FRAC_PI_4,
];

/// Homogeneous transform, row-major.
pub type M4 = [[f64; 4]; 4];

pub fn ident() -> M4 {
    let mut m = [[0.0; 4]; 4];
    for (i, r) in m.iter_mut().enumerate() {
        r[i] = 1.0;
    }
    m
}

pub fn mul(a: &M4, b: &M4) -> M4 {
    let mut m = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            m[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

pub fn rot_x(t: f64) -> M4 {
    let (s, c) = t.sin_cos();
    [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, c, -s, 0.0],
        [0.0, s, c, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

pub fn rot_z(t: f64) -> M4 {
    let (s, c) = t.sin_cos();
    [
        [c, -s, 0.0, 0.0],
        [s, c, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

pub fn trans(x: f64, y: f64, z: f64) -> M4 {
    let mut m = ident();
    m[0][3] = x;
    m[1][3] = y;
    m[2][3] = z;
    m
}

/// Craig's link transform `RotX(alpha) TransX(a) RotZ(theta) TransZ(d)`.
pub fn mdh(a: f64, alpha: f64, d: f64, theta: f64) -> M4 {
    mul(
        &mul(&rot_x(alpha), &trans(a, 0.0, 0.0)),
        &mul(&rot_z(theta), &trans(0.0, 0.0, d)),
    )
}

/// Frames of joints 1..7 (index 0..6), the flange (7), the hand (8) and the TCP (9).
pub fn fk_frames(q: &[f64; 7]) -> [M4; 10] {
    let mut out = [ident(); 10];
    let mut t = ident();
    for i in 0..7 {
        t = mul(&t, &mdh(DH_A[i], DH_ALPHA[i], DH_D[i], q[i]));
        out[i] = t;
    }
    t = mul(&t, &trans(0.0, 0.0, FLANGE_D));
    out[7] = t;
    t = mul(&t, &rot_z(HAND_YAW));
    out[8] = t;
    out[9] = mul(&t, &trans(0.0, 0.0, TCP_D));
    out
}

/// Tool-centre-point pose in the base frame.
pub fn fk_tcp(q: &[f64; 7]) -> M4 {
    fk_frames(q)[9]
}

pub fn pos(m: &M4) -> [f64; 3] {
    [m[0][3], m[1][3], m[2][3]]
}

fn col(m: &M4, j: usize) -> [f64; 3] {
    [m[0][j], m[1][j], m[2][j]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Top-down tool orientation: tool z pointing down, tool x at angle `yaw` in the table plane.
pub fn top_down(x: f64, y: f64, z: f64, yaw: f64) -> M4 {
    let (s, c) = yaw.sin_cos();
    // columns: x_t = (c, s, 0), y_t = (s, -c, 0), z_t = (0, 0, -1)
    [
        [c, s, 0.0, x],
        [s, -c, 0.0, y],
        [0.0, 0.0, -1.0, z],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// Position error and rotation error (axis-angle, world frame) from `cur` to `goal`.
pub fn pose_error(cur: &M4, goal: &M4) -> [f64; 6] {
    let p = sub(pos(goal), pos(cur));
    // R_err = R_goal R_cur^T ; small-angle vector = 0.5 * sum cross(c_i, g_i)
    let mut w = [0.0; 3];
    for j in 0..3 {
        let c = cross(col(cur, j), col(goal, j));
        for k in 0..3 {
            w[k] += 0.5 * c[k];
        }
    }
    [p[0], p[1], p[2], w[0], w[1], w[2]]
}

/// Geometric Jacobian of the TCP (6 x 7; linear rows first).
pub fn jacobian(q: &[f64; 7]) -> [[f64; 7]; 6] {
    let f = fk_frames(q);
    let pe = pos(&f[9]);
    let mut j = [[0.0; 7]; 6];
    for i in 0..7 {
        let z = col(&f[i], 2);
        let lin = cross(z, sub(pe, pos(&f[i])));
        for k in 0..3 {
            j[k][i] = lin[k];
            j[k + 3][i] = z[k];
        }
    }
    j
}

/// Solves `A x = b` for a small dense system (Gaussian elimination, partial pivoting).
fn solve6(mut a: [[f64; 6]; 6], mut b: [f64; 6]) -> [f64; 6] {
    for c in 0..6 {
        let p = (c..6)
            .max_by(|&i, &k| a[i][c].abs().total_cmp(&a[k][c].abs()))
            .unwrap_or(c);
        a.swap(c, p);
        b.swap(c, p);
        let d = a[c][c];
        for r in c + 1..6 {
            let f = a[r][c] / d;
            let pivot_row = a[c];
            for (x, p) in a[r][c..].iter_mut().zip(&pivot_row[c..]) {
                *x -= f * p;
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = [0.0; 6];
    for r in (0..6).rev() {
        let s: f64 = (r + 1..6).map(|k| a[r][k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    x
}

/// IK result.
#[derive(Clone, Debug)]
pub struct IkSolution {
    pub q: [f64; 7],
    pub pos_err: f64,
    pub rot_err: f64,
    pub iterations: usize,
}

/// Damped-least-squares IK from `q0`, clamped to the joint limits at every step, with a
/// weak null-space pull towards `Q_HOME` (keeps the elbow away from the limits).
pub fn ik_dls(goal: &M4, q0: &[f64; 7], max_iter: usize) -> IkSolution {
    let mut q = *q0;
    let lambda2 = 1e-4;
    let mut it = 0;
    let (mut pe, mut re) = (f64::MAX, f64::MAX);
    while it < max_iter {
        let e = pose_error(&fk_tcp(&q), goal);
        pe = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
        re = (e[3] * e[3] + e[4] * e[4] + e[5] * e[5]).sqrt();
        if pe < 1e-5 && re < 1e-4 {
            break;
        }
        let j = jacobian(&q);
        let mut jjt = [[0.0; 6]; 6];
        for r in 0..6 {
            for c in 0..6 {
                jjt[r][c] = (0..7).map(|k| j[r][k] * j[c][k]).sum();
            }
            jjt[r][r] += lambda2;
        }
        // limit the task-space step for robustness far from the goal
        let scale = (0.1 / pe.max(1e-12)).min(1.0).min(0.5 / re.max(1e-12));
        let es: [f64; 6] = std::array::from_fn(|k| e[k] * scale);
        let y = solve6(jjt, es);
        let mut dq: [f64; 7] = std::array::from_fn(|k| (0..6).map(|r| j[r][k] * y[r]).sum());
        // null-space pull: (I - J^+ J) * k (q_home - q), with J^+ the damped pseudo-inverse
        let z: [f64; 7] = std::array::from_fn(|k| 0.05 * (Q_HOME[k] - q[k]));
        let jz: [f64; 6] = std::array::from_fn(|r| (0..7).map(|k| j[r][k] * z[k]).sum());
        let yz = solve6(jjt, jz);
        for k in 0..7 {
            dq[k] += z[k] - (0..6).map(|r| j[r][k] * yz[r]).sum::<f64>();
        }
        for k in 0..7 {
            q[k] = (q[k] + dq[k]).clamp(Q_MIN[k], Q_MAX[k]);
        }
        it += 1;
    }
    IkSolution {
        q,
        pos_err: pe,
        rot_err: re,
        iterations: it,
    }
}

/// IK with restarts: tries `q0`, the home pose, and a few deterministic perturbations.
pub fn ik(goal: &M4, q0: &[f64; 7]) -> Option<IkSolution> {
    let mut best: Option<IkSolution> = None;
    let mut seeds = vec![*q0, Q_HOME];
    for s in 0..6u64 {
        let mut r = crate::rng::Rng::derive(s, 0x1c);
        seeds.push(std::array::from_fn(|k| {
            (Q_HOME[k] + r.uniform(-0.8, 0.8)).clamp(Q_MIN[k], Q_MAX[k])
        }));
    }
    for s in seeds {
        let sol = ik_dls(goal, &s, 300);
        let ok = sol.pos_err < 2e-4 && sol.rot_err < 2e-3;
        let better = best
            .as_ref()
            .is_none_or(|b| sol.pos_err + 0.1 * sol.rot_err < b.pos_err + 0.1 * b.rot_err);
        if better {
            best = Some(sol);
        }
        if ok {
            break;
        }
    }
    best.filter(|b| b.pos_err < 1e-3 && b.rot_err < 1e-2)
}

/// Wraps a grasp yaw into the range the wrist can reach comfortably: the two-finger hand
/// is symmetric under a half turn, so yaw and yaw + pi are the same grasp.
pub fn wrap_grasp_yaw(yaw: f64) -> f64 {
    let mut y = yaw;
    while y > FRAC_PI_2 {
        y -= PI;
    }
    while y <= -FRAC_PI_2 {
        y += PI;
    }
    y
}

// ---------------------------------------------------------------------------------------
// URDF

struct LinkGeom {
    mass: f64,
    /// (radius, length, z-offset of the cylinder centre along the link frame z).
    cyl: Option<(f64, f64, f64)>,
}

const LINK_GEOM: [LinkGeom; 8] = [
    LinkGeom {
        mass: 4.0,
        cyl: Some((0.07, 0.2, 0.1)),
    }, // link0 base
    LinkGeom {
        mass: 2.7,
        cyl: Some((0.06, 0.16, -0.12)),
    }, // link1
    LinkGeom {
        mass: 2.7,
        cyl: Some((0.06, 0.12, 0.0)),
    }, // link2
    LinkGeom {
        mass: 2.4,
        cyl: Some((0.055, 0.14, -0.07)),
    }, // link3
    LinkGeom {
        mass: 2.4,
        cyl: Some((0.055, 0.12, 0.0)),
    }, // link4
    LinkGeom {
        mass: 3.0,
        cyl: Some((0.05, 0.16, -0.17)),
    }, // link5
    LinkGeom {
        mass: 1.5,
        cyl: Some((0.045, 0.08, 0.0)),
    }, // link6
    LinkGeom {
        mass: 0.5,
        cyl: Some((0.045, 0.05, 0.06)),
    }, // link7
];

fn inertial(mass: f64) -> String {
    let i = mass * 0.004;
    format!(
        "    <inertial><origin xyz=\"0 0 0\" rpy=\"0 0 0\"/><mass value=\"{mass}\"/>\
<inertia ixx=\"{i}\" ixy=\"0\" ixz=\"0\" iyy=\"{i}\" iyz=\"0\" izz=\"{i}\"/></inertial>\n"
    )
}

fn f(x: f64) -> String {
    let r = (x * 1e9).round() / 1e9;
    if r == 0.0 {
        "0".into()
    } else {
        format!("{r}")
    }
}

/// The Panda URDF, generated from the modified-DH numbers above. A Craig link transform
/// `RotX(alpha) TransX(a) TransZ(d)` is the URDF origin `xyz = (a, -d sin alpha, d cos alpha)`,
/// `rpy = (alpha, 0, 0)` with the joint turning about the child's z.
pub fn panda_urdf() -> String {
    let mut s = String::new();
    s.push_str(
        "<?xml version=\"1.0\"?>\n<!-- Generated by firmware-sim (kin::panda_urdf) from \
        Franka's modified-DH parameters. Do not edit. -->\n<robot name=\"panda\">\n",
    );
    for (i, g) in LINK_GEOM.iter().enumerate() {
        s.push_str(&format!("  <link name=\"panda_link{i}\">\n"));
        s.push_str(&inertial(g.mass));
        if let Some((r, l, z)) = g.cyl {
            s.push_str(&format!(
                "    <collision><origin xyz=\"0 0 {}\" rpy=\"0 0 0\"/><geometry><cylinder \
                    radius=\"{r}\" length=\"{l}\"/></geometry></collision>\n",
                f(z)
            ));
        }
        s.push_str("  </link>\n");
    }
    for i in 0..7 {
        let (a, d, al) = (DH_A[i], DH_D[i], DH_ALPHA[i]);
        s.push_str(&format!(
            "  <joint name=\"panda_joint{}\" type=\"revolute\">\n    <parent \
                link=\"panda_link{}\"/><child link=\"panda_link{}\"/>\n    <origin xyz=\"{} {} \
                {}\" rpy=\"{} 0 0\"/><axis xyz=\"0 0 1\"/>\n    <limit lower=\"{}\" upper=\"{}\" \
                effort=\"87\" velocity=\"{}\"/>\n  </joint>\n",
            i + 1,
            i,
            i + 1,
            f(a),
            f(-d * al.sin()),
            f(d * al.cos()),
            f(al),
            Q_MIN[i],
            Q_MAX[i],
            QD_MAX[i]
        ));
    }
    // hand: palm box plus fingers
    s.push_str("  <link name=\"panda_hand\">\n");
    s.push_str(&inertial(0.73));
    s.push_str(
        "    <collision><origin xyz=\"0 0 0.03\" rpy=\"0 0 0\"/><geometry><box size=\"0.05 \
        0.2 0.05\"/></geometry></collision>\n  </link>\n",
    );
    s.push_str(&format!(
        "  <joint name=\"panda_hand_joint\" type=\"fixed\">\n    <parent \
            link=\"panda_link7\"/><child link=\"panda_hand\"/>\n    <origin xyz=\"0 0 {}\" \
            rpy=\"0 0 {}\"/>\n  </joint>\n",
        f(FLANGE_D),
        f(HAND_YAW)
    ));
    for (k, sign) in [(1, 1.0), (2, -1.0)] {
        s.push_str(&format!("  <link name=\"panda_leftfinger{k}\">\n"));
        s.push_str(&inertial(0.1));
        // finger pad, 2 cm wide (x), 1.2 cm thick (y, outward of the inner face), 5 cm tall,
        // as two 2.2 cm segments so that a round object is held at two heights (a single
        // line contact would let it pivot about the closing axis)
        for z in [0.015, 0.043] {
            s.push_str(&format!(
                "    <collision><origin xyz=\"0 {} {z}\" rpy=\"0 0 0\"/><geometry><box \
                    size=\"0.02 0.012 0.022\"/></geometry></collision>\n",
                f(sign * 0.006)
            ));
        }
        s.push_str("  </link>\n");
        s.push_str(&format!(
            "  <joint name=\"panda_finger_joint{k}\" type=\"prismatic\">\n    <parent \
                link=\"panda_hand\"/><child link=\"panda_leftfinger{k}\"/>\n    <origin xyz=\"0 0 \
                {}\" rpy=\"0 0 0\"/><axis xyz=\"0 {} 0\"/>\n    <limit lower=\"0\" upper=\"{}\" \
                effort=\"70\" velocity=\"0.2\"/>\n  </joint>\n",
            f(FINGER_Z),
            f(sign),
            FINGER_MAX
        ));
    }
    s.push_str("</robot>\n");
    s.replace("panda_leftfinger2", "panda_rightfinger")
        .replace("panda_leftfinger1", "panda_leftfinger")
}

/// The committed URDF.
pub const PANDA_URDF: &str = include_str!("../assets/panda.urdf");

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn rand_q(r: &mut Rng) -> [f64; 7] {
        std::array::from_fn(|k| r.uniform(Q_MIN[k], Q_MAX[k]))
    }

    #[test]
    fn committed_urdf_is_the_generated_one() {
        assert_eq!(
            PANDA_URDF,
            panda_urdf(),
            "regenerate with `firmware-sim urdf > assets/panda.urdf`"
        );
    }

    #[test]
    fn home_pose_points_down_at_known_position() {
        let t = fk_tcp(&Q_HOME);
        let p = pos(&t);
        // Franka "ready" pose: flange at (0.307, 0, 0.59), TCP 0.1034 m below it
        assert!((p[0] - 0.30702).abs() < 1e-3 && p[1].abs() < 1e-9, "{p:?}");
        assert!((p[2] - (0.5903 - TCP_D)).abs() < 2e-3, "{p:?}");
        assert!((t[2][2] + 1.0).abs() < 1e-9, "tool z must point down");
        // hand turned -pi/4 relative to q7 = pi/4: tool x along world x
        assert!((t[0][0] - 1.0).abs() < 1e-9, "{t:?}");
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let mut r = Rng::new(3);
        for _ in 0..5 {
            let q = rand_q(&mut r);
            let j = jacobian(&q);
            for k in 0..7 {
                let mut qp = q;
                qp[k] += 1e-6;
                let e = pose_error(&fk_tcp(&q), &fk_tcp(&qp));
                for row in 0..6 {
                    assert!(
                        (e[row] / 1e-6 - j[row][k]).abs() < 1e-4,
                        "row {row} col {k}"
                    );
                }
            }
        }
    }

    #[test]
    fn ik_reaches_random_top_down_poses_within_1mm() {
        let mut r = Rng::new(11);
        let mut q = Q_HOME;
        for i in 0..60 {
            let goal = top_down(
                r.uniform(0.3, 0.75),
                r.uniform(-0.35, 0.35),
                r.uniform(0.02, 0.35),
                r.uniform(-FRAC_PI_2, FRAC_PI_2),
            );
            let sol = ik(&goal, &q).unwrap_or_else(|| panic!("pose {i} unreachable: {goal:?}"));
            let p = pos(&fk_tcp(&sol.q));
            let g = pos(&goal);
            let err =
                ((p[0] - g[0]).powi(2) + (p[1] - g[1]).powi(2) + (p[2] - g[2]).powi(2)).sqrt();
            assert!(err < 1e-3, "pose {i}: {err}");
            for k in 0..7 {
                assert!(sol.q[k] >= Q_MIN[k] && sol.q[k] <= Q_MAX[k]);
            }
            q = sol.q;
        }
    }

    #[test]
    fn ik_rejects_unreachable_pose() {
        assert!(ik(&top_down(1.5, 0.0, 0.1, 0.0), &Q_HOME).is_none());
    }
}
