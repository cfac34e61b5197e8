//! RGB-D camera: pinhole intrinsics, ray-cast depth through rapier's query pipeline, depth
//! noise, shaded color, instance segmentation, and per-object partial-view point clouds
//! resampled to `num_pts`.

use crate::rng::Rng;
use crate::sim::body::color_rgb;
use crate::sim::tag::ColliderTag;
use crate::sim::world::World;
use rapier3d::math::{Pose, Vector};
use rapier3d::prelude::*;

/// Segmentation labels: 0 nothing, 1 table, 2 arm, 3 + i object i.
pub const SEG_NONE: u16 = 0;
pub const SEG_TABLE: u16 = 1;
pub const SEG_ARM: u16 = 2;
pub const SEG_OBJECT0: u16 = 3;

#[derive(Clone, Debug)]
pub struct Camera {
    pub width: usize,
    pub height: usize,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    /// Camera-to-world pose; camera axes x right, y down, z forward (optical frame).
    pub pose: Pose,
    /// Depth noise: sigma = a + b * depth^2 (m).
    pub noise: (f32, f32),
    pub max_depth: f32,
}

/// Optical-frame pose looking from `eye` at `target` with world z up.
pub fn look_at(eye: Vector, target: Vector) -> Pose {
    let f = (target - eye).normalize();
    let r = f.cross(Vector::Z).normalize(); // camera x (right)
    let d = f.cross(r); // camera y (down)
    let m = Mat3::from_cols(r, d, f);
    Pose::from_parts(eye, Rotation::from_mat3(&m).normalize())
}

impl Camera {
    /// A pinhole camera of focal length `f` pixels, centred, at `pose`, seeing up to 3 m.
    fn pinhole(width: usize, height: usize, f: f32, pose: Pose, noise: (f32, f32)) -> Camera {
        Camera {
            width,
            height,
            fx: f,
            fy: f,
            cx: width as f32 / 2.0,
            cy: height as f32 / 2.0,
            pose,
            noise,
            max_depth: 3.0,
        }
    }

    /// The scene camera: opposite the robot, above the table, looking at the work area.
    pub fn scene(width: usize, height: usize) -> Camera {
        let pose = look_at(Vector::new(1.15, 0.0, 0.75), Vector::new(0.5, 0.0, 0.0));
        Camera::pinhole(width, height, 0.9 * width as f32, pose, (0.0005, 0.001))
    }

    /// A top-down view of the table (for pictures).
    pub fn top_down(width: usize, height: usize) -> Camera {
        let eye = Vector::new(0.5, 0.0, 1.6);
        let m = Mat3::from_cols(
            Vector::new(0.0, -1.0, 0.0),
            Vector::new(-1.0, 0.0, 0.0),
            Vector::new(0.0, 0.0, -1.0),
        );
        let pose = Pose::from_parts(eye, Rotation::from_mat3(&m).normalize());
        Camera::pinhole(width, height, 1.0 * width as f32, pose, (0.0, 0.0))
    }

    pub fn ray_dir_cam(&self, u: usize, v: usize) -> Vector {
        Vector::new(
            (u as f32 + 0.5 - self.cx) / self.fx,
            (v as f32 + 0.5 - self.cy) / self.fy,
            1.0,
        )
    }
}

/// One RGB-D frame.
#[derive(Clone, Debug)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    /// Depth along the optical axis (m); 0 where nothing was hit.
    pub depth: Vec<f32>,
    pub rgb: Vec<[u8; 3]>,
    pub seg: Vec<u16>,
    /// Back-projected (noisy) points in the world frame.
    pub points: Vec<[f32; 3]>,
}

/// How a surface's material looks: plastic is matte, metal is darker and desaturated with a
/// sharp highlight, glass is pale (the bright background shows through) with a faint diffuse
/// term. Without this a material instruction ("the metal objects") could not be seen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Finish {
    Matte,
    Plastic,
    Metal,
    Glass,
}

impl Finish {
    pub fn of_material(m: &str) -> Finish {
        match m {
            "metal" => Finish::Metal,
            "glass" => Finish::Glass,
            _ => Finish::Plastic,
        }
    }
}

/// Shaded color of a surface of color `base` and finish `f` with normal `normal`, seen along
/// the ray direction `view` (unit). Every term mixes the base color with grey or white, so the
/// order of its channels, and with it the color's hue, is kept.
fn shade(base: [u8; 3], f: Finish, normal: Vector, view: Vector) -> [u8; 3] {
    let light = Vector::new(-0.3, 0.2, 1.0).normalize();
    let diffuse = normal.dot(light).abs();
    // Blinn-Phong half vector between the light and the eye
    let half = (light - view).normalize();
    let spec = normal.dot(half).abs();
    let b = base.map(|c| c as f32);
    let (body, white) = match f {
        Finish::Matte | Finish::Plastic => {
            let k = 0.45 + 0.55 * diffuse;
            let hl = if f == Finish::Plastic {
                0.25 * spec.powi(20)
            } else {
                0.0
            };
            (b.map(|c| c * k), hl)
        }
        Finish::Metal => {
            let k = 0.3 + 0.5 * diffuse;
            (
                b.map(|c| (0.55 * c + 0.45 * 110.0) * k),
                0.6 * spec.powi(12),
            )
        }
        Finish::Glass => {
            let k = 0.75 + 0.25 * diffuse;
            (b.map(|c| 0.45 * c * k + 0.55 * 228.0), 0.5 * spec.powi(60))
        }
    };
    body.map(|c| (c + (255.0 - c) * white).clamp(0.0, 255.0) as u8)
}

/// Renders a frame. `rng` drives the depth noise (None: noiseless).
pub fn capture(world: &World, cam: &Camera, mut rng: Option<&mut Rng>) -> Frame {
    let n = cam.width * cam.height;
    let mut fr = Frame {
        width: cam.width,
        height: cam.height,
        depth: vec![0.0; n],
        rgb: vec![[235, 235, 240]; n],
        seg: vec![SEG_NONE; n],
        points: vec![[0.0; 3]; n],
    };
    let rays = world.rays();
    for v in 0..cam.height {
        for u in 0..cam.width {
            let i = v * cam.width + u;
            let dc = cam.ray_dir_cam(u, v);
            let dir = cam.pose.rotation * dc;
            let ray = Ray::new(cam.pose.translation, dir);
            let Some((tag, hit)) = rays.cast_with_normal(&ray, cam.max_depth) else {
                continue;
            };
            let (seg, base, finish) = match tag {
                Some(ColliderTag::Table) => (SEG_TABLE, [150, 120, 90], Finish::Matte),
                Some(ColliderTag::Arm(_)) => (SEG_ARM, [200, 200, 205], Finish::Matte),
                Some(ColliderTag::Object(idx)) => {
                    let spec = &world.objects[idx].spec;
                    (
                        SEG_OBJECT0 + idx as u16,
                        color_rgb(&spec.color),
                        Finish::of_material(&spec.material),
                    )
                }
                None => (SEG_NONE, [0, 0, 0], Finish::Matte),
            };
            // depth along the optical axis (dc.z = 1)
            let mut z = hit.time_of_impact;
            if let Some(r) = rng.as_deref_mut() {
                let s = cam.noise.0 + cam.noise.1 * z * z;
                z += s * r.normal() as f32;
            }
            fr.depth[i] = z;
            fr.seg[i] = seg;
            fr.rgb[i] = shade(base, finish, hit.normal, dir.normalize());
            let p = cam.pose.translation + dir * z;
            fr.points[i] = [p.x, p.y, p.z];
        }
    }
    fr
}

/// A segmented object's point cloud.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObjectCloud {
    pub xyz: Vec<[f32; 3]>,
    pub rgb: Vec<[f32; 3]>,
    /// Pixels seen before resampling.
    pub observed: usize,
}

/// Per-object clouds for objects `0..n_objects`, each resampled to `num_pts` (random subset
/// without replacement when enough pixels were seen, with replacement otherwise). Objects
/// not seen at all get an empty cloud.
pub fn object_clouds(
    fr: &Frame,
    n_objects: usize,
    num_pts: usize,
    rng: &mut Rng,
) -> Vec<ObjectCloud> {
    let mut idx: Vec<Vec<usize>> = vec![Vec::new(); n_objects];
    for (i, &s) in fr.seg.iter().enumerate() {
        if s >= SEG_OBJECT0 && ((s - SEG_OBJECT0) as usize) < n_objects {
            idx[(s - SEG_OBJECT0) as usize].push(i);
        }
    }
    idx.into_iter()
        .map(|mut ids| {
            let observed = ids.len();
            if ids.is_empty() {
                return ObjectCloud::default();
            }
            let chosen: Vec<usize> = if ids.len() >= num_pts {
                rng.shuffle(&mut ids);
                ids.truncate(num_pts);
                ids
            } else {
                (0..num_pts).map(|_| ids[rng.below(ids.len())]).collect()
            };
            ObjectCloud {
                xyz: chosen.iter().map(|&i| fr.points[i]).collect(),
                rgb: chosen
                    .iter()
                    .map(|&i| fr.rgb[i].map(|c| c as f32 / 255.0))
                    .collect(),
                observed,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kin;
    use crate::sim::world::pose_xyz_yaw;

    #[test]
    fn materials_look_different_and_keep_the_hue() {
        let cam = Camera::scene(160, 120);
        for color in crate::task::objects::COLORS {
            let base = color_rgb(color);
            let top = (0..3).max_by_key(|&c| base[c]).unwrap();
            let mut means = Vec::new();
            for material in crate::task::objects::MATERIALS {
                let mut w = World::new(&kin::Q_HOME);
                let b = crate::task::objects::make("Box", color, material, &mut Rng::new(2));
                let i = w.add_object(&b, pose_xyz_yaw(0.55, -0.1, 0.0, 0.4));
                w.step();
                let cl = &object_clouds(&capture(&w, &cam, None), 1, 256, &mut Rng::new(1))[i];
                assert!(
                    cl.rgb.iter().all(|p| (0..3).all(|c| p[top] >= p[c])),
                    "{color} {material}: hue lost"
                );
                means.push(
                    [0, 1, 2]
                        .map(|c| cl.rgb.iter().map(|p| p[c]).sum::<f32>() / cl.rgb.len() as f32),
                );
            }
            for a in 0..3 {
                for b in a + 1..3 {
                    let d = (0..3)
                        .map(|c| (means[a][c] - means[b][c]).abs())
                        .fold(0.0, f32::max);
                    assert!(
                        d > 0.1,
                        "{color}: materials {a} and {b} look alike ({:?} vs {:?})",
                        means[a],
                        means[b]
                    );
                }
            }
        }
    }

    #[test]
    fn depth_of_the_bare_table_matches_geometry_and_objects_are_segmented() {
        let mut w = World::new(&kin::Q_HOME);
        let b = crate::task::objects::make("Box", "green", "plastic", &mut Rng::new(2));
        let i = w.add_object(&b, pose_xyz_yaw(0.55, -0.1, 0.0, 0.0));
        w.step();
        let cam = Camera::scene(160, 120);
        let fr = capture(&w, &cam, None);
        // table pixels back-project onto z = 0
        let mut n_table = 0;
        for (k, &s) in fr.seg.iter().enumerate() {
            if s == SEG_TABLE {
                assert!(fr.points[k][2].abs() < 1e-3, "{:?}", fr.points[k]);
                n_table += 1;
            }
        }
        assert!(n_table > 1000);
        let clouds = object_clouds(&fr, 1, 256, &mut Rng::new(1));
        assert!(clouds[i].observed > 30, "{}", clouds[i].observed);
        assert_eq!(clouds[i].xyz.len(), 256);
        let top = clouds[i].xyz.iter().map(|p| p[2]).fold(f32::MIN, f32::max);
        assert!((top - b.height).abs() < 3e-3, "top {top} vs {}", b.height);
        let c: [f32; 2] = [0, 1].map(|a| clouds[i].xyz.iter().map(|p| p[a]).sum::<f32>() / 256.0);
        assert!(
            (c[0] - 0.55).abs() < 0.04 && (c[1] + 0.1).abs() < 0.04,
            "{c:?}"
        );
        assert!(
            clouds[i].rgb.iter().all(|p| p[1] > p[0] && p[1] > p[2]),
            "green object"
        );
        // noise is deterministic per seed and actually perturbs depth
        let a = capture(&w, &cam, Some(&mut Rng::new(9)));
        let a2 = capture(&w, &cam, Some(&mut Rng::new(9)));
        assert_eq!(a.depth, a2.depth);
        assert!(a
            .depth
            .iter()
            .zip(&fr.depth)
            .any(|(x, y)| (x - y).abs() > 1e-4));
    }
}
