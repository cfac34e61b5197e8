//! What the world is told about an object: its primitives (boxes, upright or lying
//! cylinders, balls) in the object frame, its color and its material, and what those make of
//! it physically ([`material_props`]) and on camera ([`color_rgb`]). Object frame: origin at
//! the centre of the footprint on the support surface, z up. The procedural library that
//! builds these for the vocabulary's classes is [`crate::task::objects`].

use serde::{Deserialize, Serialize};

/// RGB of each color name.
pub fn color_rgb(c: &str) -> [u8; 3] {
    match c {
        "blue" => [40, 70, 220],
        "cyan" => [40, 210, 220],
        "green" => [50, 190, 60],
        "magenta" => [210, 50, 200],
        "red" => [220, 40, 40],
        _ => [230, 210, 40],
    }
}

/// Density (kg/m^3), friction, restitution of each material. The solids stand in for
/// hollow objects, so densities are those of the object as a whole, not of the bulk material.
pub fn material_props(m: &str) -> (f32, f32, f32) {
    match m {
        "glass" => (600.0, 0.7, 0.05),
        "metal" => (900.0, 0.8, 0.02),
        _ => (350.0, 0.9, 0.05),
    }
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub enum Shape {
    /// Half extents.
    Cuboid {
        hx: f32,
        hy: f32,
        hz: f32,
    },
    /// Upright cylinder (axis z), radius and half height.
    Cylinder {
        r: f32,
        hh: f32,
    },
    /// Cylinder lying along x.
    LyingCylinder {
        r: f32,
        hh: f32,
    },
    Ball {
        r: f32,
    },
}

/// One primitive of an object, centred at `offset` (object frame), turned `yaw` about z.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct Part {
    pub shape: Shape,
    pub offset: [f32; 3],
    pub yaw: f32,
}

impl Part {
    /// A primitive at `(x, y, z)`, not turned.
    pub fn at(shape: Shape, x: f32, y: f32, z: f32) -> Self {
        Part {
            shape,
            offset: [x, y, z],
            yaw: 0.0,
        }
    }
    pub fn volume(&self) -> f32 {
        use std::f32::consts::PI;
        match self.shape {
            Shape::Cuboid { hx, hy, hz } => 8.0 * hx * hy * hz,
            Shape::Cylinder { r, hh } | Shape::LyingCylinder { r, hh } => PI * r * r * 2.0 * hh,
            Shape::Ball { r } => 4.0 / 3.0 * PI * r * r * r,
        }
    }
    /// Local axis-aligned half extents (before yaw).
    pub fn half_extents(&self) -> [f32; 3] {
        match self.shape {
            Shape::Cuboid { hx, hy, hz } => [hx, hy, hz],
            Shape::Cylinder { r, hh } => [r, r, hh],
            Shape::LyingCylinder { r, hh } => [hh, r, r],
            Shape::Ball { r } => [r, r, r],
        }
    }
    pub fn top(&self) -> f32 {
        self.offset[2] + self.half_extents()[2]
    }
}

/// An object instance.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ObjectSpec {
    pub class: String,
    pub color: String,
    pub material: String,
    pub parts: Vec<Part>,
    /// Height above the support (m).
    pub height: f32,
    /// Volume (m^3, sum of the primitives; parts overlap little by construction).
    pub volume: f32,
    /// Whether the top is a flat face large enough to stack on.
    pub flat_top: bool,
    /// Rotational symmetry order about z used by the success criteria (0 = continuous).
    pub symmetry: u32,
}

impl ObjectSpec {
    /// An object made of `parts`; its height and volume are computed from them.
    pub fn from_parts(
        class: &str,
        color: &str,
        material: &str,
        parts: Vec<Part>,
        flat_top: bool,
        symmetry: u32,
    ) -> Self {
        let height = parts.iter().map(|p| p.top()).fold(0.0, f32::max);
        let volume = parts.iter().map(|p| p.volume()).sum();
        ObjectSpec {
            class: class.into(),
            color: color.into(),
            material: material.into(),
            parts,
            height,
            volume,
            flat_top,
            symmetry,
        }
    }

    /// Whether turning the object about its x axis leaves its shape unchanged: every part a
    /// cylinder lying along x on one common axis (a pen, a marker). Such an object put down
    /// rolled is not tipped over.
    pub fn rolls_about_x(&self) -> bool {
        let axis = |p: &Part| match p.shape {
            Shape::LyingCylinder { r, .. } if p.yaw == 0.0 && p.offset[1] == 0.0 => {
                Some((r, p.offset[2]))
            }
            _ => None,
        };
        let first = self.parts.first().and_then(axis);
        first.is_some() && self.parts.iter().all(|p| axis(p) == first)
    }

    /// Footprint radius (bounding circle of the parts in the plane).
    pub fn footprint_radius(&self) -> f32 {
        self.parts
            .iter()
            .map(|p| {
                let e = p.half_extents();
                (p.offset[0].hypot(p.offset[1])) + e[0].hypot(e[1])
            })
            .fold(0.0, f32::max)
    }

    /// Half extents of the planar bounding box in the object frame (x, y).
    pub fn planar_half_extents(&self) -> [f32; 2] {
        let mut m = [0f32; 2];
        for p in &self.parts {
            let e = p.half_extents();
            let (s, c) = p.yaw.sin_cos();
            let ex = (c * e[0]).abs() + (s * e[1]).abs();
            let ey = (s * e[0]).abs() + (c * e[1]).abs();
            m[0] = m[0].max(p.offset[0].abs() + ex);
            m[1] = m[1].max(p.offset[1].abs() + ey);
        }
        m
    }
}
