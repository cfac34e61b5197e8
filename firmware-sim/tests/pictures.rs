//! The demo's pictures: an episode recorded for pictures ends exactly as one that is not (the
//! renders only read the world), and the files written are what `demo` promises: 800 px
//! top views, the selected objects outlined, the footprints drawn, the verdict band coloured
//! by the outcome, and an animation of more than one frame.

use firmware_sim::eval::{run_episode, Config};
use firmware_sim::firmware::planner::{Oracle, Planner};
use firmware_sim::sim::camera::SEG_OBJECT0;
use firmware_sim::sim::pictures::{top_camera, write_all, Captions, Pictures, TOP_SIZE};
use firmware_sim::task::scene::{Scenario, StructureKind};
use firmware_sim::task::vocab::Vocab;

#[test]
fn pictures_change_nothing_and_show_the_plan_and_the_verdict() {
    let v = Vocab::project();
    let cfg = Config {
        cam_width: 160,
        cam_height: 120,
        ..Default::default()
    };
    let (kind, seed) = (StructureKind::Tower, 7104948020671887413u64);
    let mut oracle = |s: &Scenario| Box::new(Oracle::new(s)) as Box<dyn Planner>;
    let plain = run_episode(kind, seed, &cfg, &v, &mut oracle, None);
    let mut pics = Pictures {
        animate: true,
        ..Default::default()
    };
    let drawn = run_episode(kind, seed, &cfg, &v, &mut oracle, Some(&mut pics));
    assert_eq!(plain.sim_time_s, drawn.sim_time_s);
    assert_eq!(
        plain
            .objects
            .iter()
            .map(|o| (o.pos_err, o.yaw_err))
            .collect::<Vec<_>>(),
        drawn
            .objects
            .iter()
            .map(|o| (o.pos_err, o.yaw_err))
            .collect::<Vec<_>>()
    );
    assert!(drawn.success, "{:?}", drawn.failures);

    let plan = drawn.plan.as_ref().unwrap();
    assert_eq!(pics.footprints.len(), plan.moves.len());
    assert!(pics.frames.len() > 10, "{} frames", pics.frames.len());
    let out = std::env::temp_dir().join(format!("pictures_test_{}", std::process::id()));
    let tokens = drawn.selection_tokens.join(" ");
    let c = Captions {
        instruction: &drawn.instruction,
        tokens: &tokens,
        success: drawn.success,
        reasons: &drawn.failures,
    };
    let written = write_all(&out, &pics, &c).expect("pictures written");
    let names: Vec<String> = written
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        ["plan.png", "result.png", "summary.png", "execution.gif"]
    );

    let img = image::open(out.join("plan.png")).unwrap().to_rgb8();
    assert!(img.width() as usize >= TOP_SIZE && img.height() as usize > TOP_SIZE);
    // the header sits above the top view; find the view's offset from the picture's height
    // split: header + view + legend, the view TOP_SIZE tall. Every selected object's silhouette
    // edge is drawn in ink in the plan picture.
    let before = pics.before.as_ref().unwrap();
    let ink = |p: &image::Rgb<u8>| p.0.iter().all(|&c| c < 40);
    let header = (0..img.height() - TOP_SIZE as u32).find(|&y0| {
        // the view's first row matches the render's first row
        (0..TOP_SIZE as u32)
            .step_by(7)
            .all(|u| img.get_pixel(u, y0).0 == before.rgb[u as usize])
    });
    let y0 = header.expect("the top view is in the plan picture");
    for mv in &plan.moves {
        let id = SEG_OBJECT0 + mv.object as u16;
        let edge = (0..TOP_SIZE * TOP_SIZE)
            .filter(|&i| before.seg[i] == id)
            .filter(|&i| i % TOP_SIZE == 0 || before.seg[i - 1] != id)
            .collect::<Vec<_>>();
        assert!(!edge.is_empty(), "object {} seen from above", mv.object);
        let inked = edge
            .iter()
            .filter(|&&i| ink(img.get_pixel((i % TOP_SIZE) as u32, y0 + (i / TOP_SIZE) as u32)))
            .count();
        assert!(
            inked * 10 >= edge.len() * 9,
            "object {}: {inked} of {} edge pixels outlined",
            mv.object,
            edge.len()
        );
    }
    // the footprints: projected goal points fall on lightened or inked pixels of the view
    let cam = top_camera(TOP_SIZE);
    let raw = firmware_sim::sim::pictures::render(before);
    let changed = pics
        .footprints
        .iter()
        .flat_map(|f| f.to.iter())
        .filter_map(|&p| firmware_sim::sim::pictures::project(&cam, p))
        .filter(|&(x, y)| {
            x >= 0.0 && y >= 0.0 && (x as usize) < TOP_SIZE && (y as usize) < TOP_SIZE
        });
    let (mut n, mut differ) = (0, 0);
    for (x, y) in changed {
        n += 1;
        if img.get_pixel(x as u32, y0 + y as u32) != raw.get_pixel(x as u32, y as u32) {
            differ += 1;
        }
    }
    assert!(
        n > 0 && differ * 10 >= n * 9,
        "{differ} of {n} goal points drawn over"
    );

    // the verdict band at the bottom of the result is green for a success
    let res = image::open(out.join("result.png")).unwrap().to_rgb8();
    let band = res.get_pixel(3, res.height() - 3).0;
    assert!(band[1] > band[0] + 50 && band[1] > band[2] + 30, "{band:?}");
    // the animation decodes, frame after frame
    use image::AnimationDecoder;
    let gif = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(
        std::fs::File::open(out.join("execution.gif")).unwrap(),
    ))
    .unwrap();
    let frames = gif.into_frames().collect_frames().unwrap();
    assert_eq!(frames.len(), pics.frames.len());
    let _ = std::fs::remove_dir_all(&out);
}
