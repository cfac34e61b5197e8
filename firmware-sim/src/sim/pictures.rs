//! Annotated demo pictures: the plan drawn over a top-down view before execution (selected
//! objects outlined and numbered in decoding order, each predicted goal footprint with an
//! arrow to it), the outcome after execution with the verdict, and an animated GIF of the
//! arm carrying the plan out.
//!
//! Everything is drawn from what the episode recorded ([`Pictures`]): rendered
//! frames with their segmentation, and the planner's own clouds moved by its moves, so a
//! footprint shows exactly where the plan sends the points the firmware saw.

use crate::sim::camera::{capture, Camera, Frame, SEG_OBJECT0};
use crate::sim::world::World;
use crate::sim::SimError;
use ab_glyph::{FontRef, PxScale};
use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_filled_circle_mut, draw_polygon_mut, draw_text_mut, text_size};
use imageproc::point::Point;
use rapier3d::math::Vector;
use std::path::{Path, PathBuf};

/// What an episode records for its pictures (drawn by [`write_all`]): top-down frames before
/// and after, the plan's moves as footprints and, with `animate`, animation frames.
#[derive(Default)]
pub struct Pictures {
    /// Record the animation (costs a render per frame).
    pub animate: bool,
    pub before: Option<Frame>,
    pub after: Option<Frame>,
    pub footprints: Vec<Footprint>,
    pub frames: Vec<(RgbImage, String)>,
}

/// Side of the top-down pictures (px).
pub const TOP_SIZE: usize = 800;
/// Size of the animation's frames (px).
pub const GIF_SIZE: (usize, usize) = (480, 360);
/// Simulated time between two animation frames (s).
pub const GIF_EVERY_S: f32 = 1.0;

const INK: Rgb<u8> = Rgb([20, 20, 24]);
const PAPER: Rgb<u8> = Rgb([255, 255, 255]);
const GREY: Rgb<u8> = Rgb([95, 95, 105]);
const GOOD: Rgb<u8> = Rgb([22, 128, 60]);
const BAD: Rgb<u8> = Rgb([190, 30, 30]);

/// A font that ships inside a crates.io package (egui's defaults), so nothing is loaded from
/// the system.
fn font() -> FontRef<'static> {
    FontRef::try_from_slice(epaint_default_fonts::HACK_REGULAR).expect("the bundled font parses")
}

/// The top-down camera of the pictures: straight down over the table centre, 0.8 m of table
/// across (the reachable work area and a margin); the robot below the bottom edge, the table's
/// far side ("top" in instructions) at the top, its left on the left.
pub fn top_camera(size: usize) -> Camera {
    let mut c = Camera::top_down(size, size);
    c.fx = 2.0 * size as f32;
    c.fy = c.fx;
    c
}

/// Pixel coordinates of the world point `p` in `cam`, or `None` behind the camera.
pub fn project(cam: &Camera, p: [f32; 3]) -> Option<(f32, f32)> {
    let q = cam.pose.inverse() * Vector::new(p[0], p[1], p[2]);
    (q.z > 1e-3).then(|| {
        (
            cam.fx * q.x / q.z + cam.cx - 0.5,
            cam.fy * q.y / q.z + cam.cy - 0.5,
        )
    })
}

/// One planned move, as drawn: the object's cloud where the planner saw it, and the same
/// points carried by the move (the predicted goal).
#[derive(Clone, Debug)]
pub struct Footprint {
    pub object: usize,
    /// Place in the decoding order (0-based; drawn as k + 1).
    pub order: usize,
    /// "red plastic Mug".
    pub label: String,
    pub from: Vec<[f32; 3]>,
    pub to: Vec<[f32; 3]>,
}

/// Renders frames of the world from a fixed camera every `every` physics steps, each with
/// the caption current at that time ([`Recorder::caption`]). Installed in
/// [`World::recorder`]; rendering only reads the world, so it changes nothing in it.
pub struct Recorder {
    pub every: u64,
    pub cam: Camera,
    pub caption: String,
    pub frames: Vec<(RgbImage, String)>,
}

impl Recorder {
    pub fn new(cam: Camera, every: u64) -> Self {
        Recorder {
            every: every.max(1),
            cam,
            caption: String::new(),
            frames: Vec::new(),
        }
    }

    /// Called by [`World::step`] after each step.
    pub fn on_step(&mut self, w: &World) {
        if w.steps.is_multiple_of(self.every) {
            self.frames
                .push((render(&capture(w, &self.cam, None)), self.caption.clone()));
        }
    }
}

/// A frame's colours as an image.
pub fn render(fr: &Frame) -> RgbImage {
    RgbImage::from_fn(fr.width as u32, fr.height as u32, |u, v| {
        Rgb(fr.rgb[v as usize * fr.width + u as usize])
    })
}

/// Words of `text` wrapped to lines no wider than `width` px.
fn wrap(text: &str, scale: f32, width: u32) -> Vec<String> {
    let f = font();
    let mut lines = Vec::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        let candidate = if line.is_empty() {
            word.to_string()
        } else {
            format!("{line} {word}")
        };
        if !line.is_empty() && text_size(PxScale::from(scale), &f, &candidate).0 > width {
            lines.push(std::mem::replace(&mut line, word.to_string()));
        } else {
            line = candidate;
        }
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

/// A band of wrapped text lines (`(text, size, colour)`, each wrapped) on `bg`.
fn text_band(width: u32, items: &[(&str, f32, Rgb<u8>)], bg: Rgb<u8>) -> RgbImage {
    let f = font();
    let pad = 12u32;
    let laid: Vec<(String, f32, Rgb<u8>)> = items
        .iter()
        .flat_map(|&(t, s, c)| {
            wrap(t, s, width - 2 * pad)
                .into_iter()
                .map(move |l| (l, s, c))
        })
        .collect();
    let height = pad * 2
        + laid
            .iter()
            .map(|(_, s, _)| (s * 1.3).ceil() as u32)
            .sum::<u32>();
    let mut img = RgbImage::from_pixel(width, height, bg);
    let mut y = pad as f32;
    for (l, s, c) in &laid {
        draw_text_mut(&mut img, *c, pad as i32, y as i32, PxScale::from(*s), &f, l);
        y += (s * 1.3).ceil();
    }
    img
}

/// Stacks images vertically (width of the first; narrower ones are centred on white).
fn vstack(parts: &[RgbImage]) -> RgbImage {
    let w = parts.iter().map(|p| p.width()).max().unwrap_or(1);
    let h = parts.iter().map(|p| p.height()).sum::<u32>().max(1);
    let mut out = RgbImage::from_pixel(w, h, PAPER);
    let mut y = 0;
    for p in parts {
        image::imageops::replace(&mut out, p, ((w - p.width()) / 2) as i64, y as i64);
        y += p.height();
    }
    out
}

/// Places images side by side with a white gap.
fn hstack(parts: &[RgbImage], gap: u32) -> RgbImage {
    let h = parts.iter().map(|p| p.height()).max().unwrap_or(1);
    let w =
        parts.iter().map(|p| p.width()).sum::<u32>() + gap * parts.len().saturating_sub(1) as u32;
    let mut out = RgbImage::from_pixel(w.max(1), h, PAPER);
    let mut x = 0;
    for p in parts {
        image::imageops::replace(&mut out, p, x as i64, 0);
        x += p.width() + gap;
    }
    out
}

fn thick_line(img: &mut RgbImage, a: (f32, f32), b: (f32, f32), r: i32, c: Rgb<u8>) {
    let n = ((b.0 - a.0).hypot(b.1 - a.1) / (r.max(1) as f32 * 0.5))
        .ceil()
        .max(1.0) as usize;
    for i in 0..=n {
        let t = i as f32 / n as f32;
        draw_filled_circle_mut(
            img,
            (
                (a.0 + t * (b.0 - a.0)) as i32,
                (a.1 + t * (b.1 - a.1)) as i32,
            ),
            r,
            c,
        );
    }
}

/// An arrow from `a` to `b` with its head at `b`.
fn arrow(img: &mut RgbImage, a: (f32, f32), b: (f32, f32), c: Rgb<u8>) {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len = dx.hypot(dy);
    if len < 4.0 {
        return;
    }
    let (ux, uy) = (dx / len, dy / len);
    let head = 14.0f32.min(len * 0.5);
    let base = (b.0 - ux * head, b.1 - uy * head);
    thick_line(img, a, base, 1, c);
    let tri = [
        Point::new(b.0 as i32, b.1 as i32),
        Point::new(
            (base.0 - uy * head * 0.5) as i32,
            (base.1 + ux * head * 0.5) as i32,
        ),
        Point::new(
            (base.0 + uy * head * 0.5) as i32,
            (base.1 - ux * head * 0.5) as i32,
        ),
    ];
    if tri[0] != tri[1] && tri[1] != tri[2] && tri[0] != tri[2] {
        draw_polygon_mut(img, &tri, c);
    }
}

/// A numbered disc.
fn badge(img: &mut RgbImage, at: (f32, f32), n: usize, r: i32, fill: Rgb<u8>, ink: Rgb<u8>) {
    let f = font();
    // kept inside the picture, whole
    let (x, y) = (
        (at.0 as i32).clamp(r + 2, img.width() as i32 - r - 3),
        (at.1 as i32).clamp(r + 2, img.height() as i32 - r - 3),
    );
    draw_filled_circle_mut(img, (x, y), r + 2, ink);
    draw_filled_circle_mut(img, (x, y), r, fill);
    let s = PxScale::from(r as f32 * 1.5);
    let t = (n + 1).to_string();
    let (w, _) = text_size(s, &f, &t);
    draw_text_mut(
        img,
        ink,
        x - w as i32 / 2,
        y - (r as f32 * 0.8) as i32,
        s,
        &f,
        &t,
    );
}

/// The convex hull of the projected points (image coordinates), at least a triangle.
fn hull(cam: &Camera, pts: &[[f32; 3]]) -> Option<Vec<Point<f32>>> {
    let img: Vec<Point<i32>> = pts
        .iter()
        .filter_map(|&p| project(cam, p))
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .map(|(x, y)| Point::new(x.round() as i32, y.round() as i32))
        .collect();
    let h = imageproc::geometry::convex_hull(img);
    (h.len() >= 3).then(|| {
        h.into_iter()
            .map(|p| Point::new(p.x as f32, p.y as f32))
            .collect()
    })
}

fn centre(poly: &[Point<f32>]) -> (f32, f32) {
    let n = poly.len().max(1) as f32;
    (
        poly.iter().map(|p| p.x).sum::<f32>() / n,
        poly.iter().map(|p| p.y).sum::<f32>() / n,
    )
}

/// A footprint: the hull lightened (filled) or only outlined, with its number.
fn draw_footprint(
    img: &mut RgbImage,
    poly: &[Point<f32>],
    order: usize,
    filled: bool,
    badge_r: i32,
) {
    if filled {
        let ip: Vec<Point<i32>> = poly
            .iter()
            .map(|p| Point::new(p.x as i32, p.y as i32))
            .collect();
        let mut mask = image::GrayImage::new(img.width(), img.height());
        if ip.first() != ip.last() {
            draw_polygon_mut(&mut mask, &ip, image::Luma([255]));
        }
        for (m, p) in mask.pixels().zip(img.pixels_mut()) {
            if m.0[0] > 0 {
                p.0 = p.0.map(|c| (c as f32 * 0.35 + 255.0 * 0.65) as u8);
            }
        }
    }
    // dashed outline: the goal is a place, not an object
    let w = if filled { 2 } else { 1 };
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        let len = (b.x - a.x).hypot(b.y - a.y);
        let n = (len / 6.0).ceil().max(1.0) as usize;
        for k in (0..n).step_by(2) {
            let t0 = k as f32 / n as f32;
            let t1 = ((k + 1) as f32 / n as f32).min(1.0);
            thick_line(
                img,
                (a.x + t0 * (b.x - a.x), a.y + t0 * (b.y - a.y)),
                (a.x + t1 * (b.x - a.x), a.y + t1 * (b.y - a.y)),
                w,
                INK,
            );
        }
    }
    badge(img, centre(poly), order, badge_r, PAPER, INK);
}

/// Outlines the segmented object `object` of `fr` (drawn on `img`, the frame's picture) and
/// returns the top-left corner of its silhouette.
fn outline_object(img: &mut RgbImage, fr: &Frame, object: usize, r: i32) -> Option<(f32, f32)> {
    let id = SEG_OBJECT0 + object as u16;
    let (w, h) = (fr.width, fr.height);
    let mut corner: Option<(usize, usize)> = None;
    let mut edge = Vec::new();
    for v in 0..h {
        for u in 0..w {
            if fr.seg[v * w + u] != id {
                continue;
            }
            corner = Some(corner.map_or((u, v), |c| (c.0.min(u), c.1.min(v))));
            let inside = |du: isize, dv: isize| {
                let (x, y) = (u as isize + du, v as isize + dv);
                x >= 0
                    && y >= 0
                    && (x as usize) < w
                    && (y as usize) < h
                    && fr.seg[y as usize * w + x as usize] == id
            };
            if !(inside(1, 0) && inside(-1, 0) && inside(0, 1) && inside(0, -1)) {
                edge.push((u as i32, v as i32));
            }
        }
    }
    for (u, v) in edge {
        draw_filled_circle_mut(img, (u, v), r, INK);
    }
    corner.map(|(u, v)| (u as f32, v as f32))
}

/// What the annotated pictures say besides the frames.
pub struct Captions<'a> {
    pub instruction: &'a str,
    /// The structured tokens the firmware was given.
    pub tokens: &'a str,
    pub success: bool,
    pub reasons: &'a [String],
}

fn header(c: &Captions, what: &str, width: u32) -> RgbImage {
    text_band(
        width,
        &[
            (what, 15.0, GREY),
            (c.instruction, 24.0, INK),
            (c.tokens, 13.0, GREY),
        ],
        PAPER,
    )
}

fn verdict_band(c: &Captions, width: u32) -> RgbImage {
    let title = if c.success {
        "SUCCESS".to_string()
    } else {
        "FAILURE".to_string()
    };
    let mut items: Vec<(&str, f32, Rgb<u8>)> = vec![(title.as_str(), 26.0, PAPER)];
    let shown: Vec<&String> = c.reasons.iter().take(4).collect();
    for r in &shown {
        items.push((r.as_str(), 14.0, PAPER));
    }
    let more = format!("... and {} more", c.reasons.len().saturating_sub(4));
    if c.reasons.len() > 4 {
        items.push((more.as_str(), 14.0, PAPER));
    }
    text_band(width, &items, if c.success { GOOD } else { BAD })
}

fn legend(fps: &[Footprint], width: u32) -> RgbImage {
    let mut lines = vec![
        "Thick outline: object the firmware selected, numbered in decoding \
        order. Dashed, lightened: its predicted goal footprint (the points it saw, moved by the \
        plan); arrow: the move."
            .to_string(),
    ];
    let list: Vec<String> = fps
        .iter()
        .map(|f| format!("{}: object {} ({})", f.order + 1, f.object, f.label))
        .collect();
    if list.is_empty() {
        lines.push("No object selected.".into());
    } else {
        lines.push(list.join("   "));
    }
    let items: Vec<(&str, f32, Rgb<u8>)> = lines.iter().map(|l| (l.as_str(), 14.0, GREY)).collect();
    text_band(width, &items, PAPER)
}

/// Before execution: the scene from above, the selection outlined, the goal footprints and
/// the moves drawn.
pub fn plan_picture(before: &Frame, cam: &Camera, fps: &[Footprint], c: &Captions) -> RgbImage {
    let mut img = render(before);
    let mut corners = Vec::new();
    for f in fps {
        corners.push(outline_object(&mut img, before, f.object, 2));
    }
    let mut polys = Vec::new();
    for f in fps {
        let goal = hull(cam, &f.to);
        if let Some(p) = &goal {
            draw_footprint(&mut img, p, f.order, true, 10);
        }
        polys.push(goal);
    }
    for (f, p) in fps.iter().zip(&polys) {
        let from = hull(cam, &f.from).map(|h| centre(&h));
        if let (Some(a), Some(p)) = (from, p) {
            arrow(&mut img, a, centre(p), INK);
        }
    }
    for (f, corner) in fps.iter().zip(&corners) {
        if let Some(k) = corner {
            badge(&mut img, (k.0 - 4.0, k.1 - 4.0), f.order, 12, INK, PAPER);
        }
    }
    let w = img.width();
    vstack(&[
        header(
            c,
            "PLAN, before execution (top view; robot at the bottom)",
            w,
        ),
        img,
        legend(fps, w),
    ])
}

/// After execution: the scene from above, the predicted footprints outlined, and the verdict.
pub fn result_picture(after: &Frame, cam: &Camera, fps: &[Footprint], c: &Captions) -> RgbImage {
    let mut img = render(after);
    for f in fps {
        if let Some(p) = hull(cam, &f.to) {
            draw_footprint(&mut img, &p, f.order, false, 9);
        }
    }
    let w = img.width();
    vstack(&[
        header(
            c,
            "RESULT, after execution (dashed: the predicted goal footprints)",
            w,
        ),
        img,
        verdict_band(c, w),
    ])
}

/// The plan and the result side by side.
pub fn summary_picture(plan: &RgbImage, result: &RgbImage) -> RgbImage {
    hstack(&[plan.clone(), result.clone()], 16)
}

/// Writes the animation: each recorded frame with the goal footprints outlined, the
/// instruction above and the frame's caption below; the last frame, held, carries the verdict.
pub fn write_gif(
    path: &Path,
    frames: &[(RgbImage, String)],
    cam: &Camera,
    fps: &[Footprint],
    c: &Captions,
) -> Result<(), SimError> {
    use image::codecs::gif::{GifEncoder, Repeat};
    use image::{Delay, Frame as GifFrame};
    let file = std::fs::File::create(path).map_err(|source| SimError::CreateFile {
        path: path.to_path_buf(),
        source,
    })?;
    let gif_error = |source| SimError::EncodeGif {
        path: path.to_path_buf(),
        source,
    };
    let mut enc = GifEncoder::new_with_speed(std::io::BufWriter::new(file), 10);
    enc.set_repeat(Repeat::Infinite).map_err(gif_error)?;
    let polys: Vec<(usize, Vec<Point<f32>>)> = fps
        .iter()
        .filter_map(|f| hull(cam, &f.to).map(|p| (f.order, p)))
        .collect();
    let w = frames.first().map_or(GIF_SIZE.0 as u32, |f| f.0.width());
    let top = text_band(w, &[(c.instruction, 15.0, INK)], PAPER);
    let verdict = {
        let t = if c.success {
            "SUCCESS".to_string()
        } else {
            format!("FAILURE: {}", c.reasons.first().map_or("", |s| s.as_str()))
        };
        text_band(
            w,
            &[(t.as_str(), 14.0, PAPER)],
            if c.success { GOOD } else { BAD },
        )
    };
    for (i, (img, caption)) in frames.iter().enumerate() {
        let mut img = img.clone();
        for (order, p) in &polys {
            draw_footprint(&mut img, p, *order, false, 7);
        }
        let last = i + 1 == frames.len();
        let bottom = if last {
            verdict.clone()
        } else {
            text_band(w, &[(caption.as_str(), 14.0, GREY)], PAPER)
        };
        let full = vstack(&[top.clone(), img, bottom]);
        let rgba = image::DynamicImage::ImageRgb8(full).to_rgba8();
        let delay = Delay::from_numer_denom_ms(if last { 4000 } else { 150 }, 1);
        enc.encode_frame(GifFrame::from_parts(rgba, 0, 0, delay))
            .map_err(gif_error)?;
    }
    Ok(())
}

/// Writes `plan.png`, `result.png`, `summary.png` and (with frames) `execution.gif` into
/// `out`; returns the paths written.
pub fn write_all(out: &Path, pics: &Pictures, c: &Captions) -> Result<Vec<PathBuf>, SimError> {
    std::fs::create_dir_all(out).map_err(|source| SimError::CreateDir {
        path: out.to_path_buf(),
        source,
    })?;
    let cam = top_camera(TOP_SIZE);
    let mut written = Vec::new();
    let save = |img: &RgbImage, name: &str, written: &mut Vec<PathBuf>| -> Result<(), SimError> {
        let p = out.join(name);
        img.save(&p).map_err(|source| SimError::SaveImage {
            path: p.clone(),
            source,
        })?;
        written.push(p);
        Ok(())
    };
    let plan = pics
        .before
        .as_ref()
        .map(|b| plan_picture(b, &cam, &pics.footprints, c));
    let result = pics
        .after
        .as_ref()
        .map(|a| result_picture(a, &cam, &pics.footprints, c));
    if let Some(p) = &plan {
        save(p, "plan.png", &mut written)?;
    }
    if let Some(r) = &result {
        save(r, "result.png", &mut written)?;
    }
    if let (Some(p), Some(r)) = (&plan, &result) {
        save(&summary_picture(p, r), "summary.png", &mut written)?;
    }
    if !pics.frames.is_empty() {
        let p = out.join("execution.gif");
        write_gif(&p, &pics.frames, &gif_camera(), &pics.footprints, c)?;
        written.push(p);
    }
    Ok(written)
}

/// The animation's camera: from the far side of the table, a little to the robot's right,
/// close over the work area so the arm and the objects fill the frame.
pub fn gif_camera() -> Camera {
    let mut c = Camera::scene(GIF_SIZE.0, GIF_SIZE.1);
    c.pose =
        crate::sim::camera::look_at(Vector::new(1.0, -0.35, 0.62), Vector::new(0.45, 0.0, 0.05));
    c.fx = 1.05 * GIF_SIZE.0 as f32;
    c.fy = c.fx;
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_inverts_the_camera_rays() {
        // the ray through a pixel's centre lands back on that pixel
        for cam in [top_camera(200), Camera::scene(160, 120)] {
            for (u, v) in [(0usize, 0usize), (37, 81), (cam.width - 1, cam.height - 1)] {
                let d = cam.pose.rotation * cam.ray_dir_cam(u, v);
                let p = cam.pose.translation + d * 0.9;
                let (x, y) = project(&cam, [p.x, p.y, p.z]).expect("in front");
                assert!(
                    (x - u as f32).abs() < 1e-2 && (y - v as f32).abs() < 1e-2,
                    "{u},{v} -> {x},{y}"
                );
            }
        }
        // the table centre is straight below the top camera, the robot side at the bottom
        let cam = top_camera(200);
        let (x, y) = project(&cam, [0.5, 0.0, 0.0]).unwrap();
        assert!((x - 99.5).abs() < 0.5 && (y - 99.5).abs() < 0.5, "{x},{y}");
        let (_, y_near) = project(&cam, [0.2, 0.0, 0.0]).unwrap();
        assert!(y_near > y);
        assert!(
            project(&cam, [0.5, 0.0, 2.0]).is_none(),
            "behind the camera"
        );
    }

    #[test]
    fn wrapping_keeps_every_word_within_the_width() {
        let t = "Put the objects with the same material as the magenta plastic cap in a large \
            circle in the middle left of the table, facing north.";
        let lines = wrap(t, 20.0, 300);
        assert!(lines.len() > 2);
        assert_eq!(lines.join(" "), t);
        for l in &lines {
            assert!(
                text_size(PxScale::from(20.0), &font(), l).0 <= 300 || !l.contains(' '),
                "{l}"
            );
        }
    }
}
