//! `firmware-sim plan` on a scene written as one PLY file per object: the clouds of a
//! simulated scene, saved as PLY, must give the selection and the moves the firmware computes
//! for the same clouds behind the link, with the instruction given as words; bad files and
//! bad words fail with exit status 2 and a message that names them.

use firmware_sim::eval::Config;
use firmware_sim::firmware::link::LinkPlanner;
use firmware_sim::firmware::model_planner::{ModelBytes, RuntimeFirmware};
use firmware_sim::firmware::planner::{Planner, Target};
use firmware_sim::task::observation::{observation_rng, observe, world_of};
use firmware_sim::task::scene::{generate, StructureKind};
use firmware_sim::task::user_plan::flags_for;
use firmware_sim::task::vocab::Vocab;
use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_firmware-sim");

fn model() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/default.sfw")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("plan_cli_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write_ply(path: &Path, xyz: &[[f32; 3]], rgb: &[[f32; 3]]) {
    firmware_sim::task::ply_scene::write_object(path, xyz, rgb).unwrap();
}

fn run(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(BIN)
        .arg("plan")
        .args(args)
        .output()
        .expect("run firmware-sim");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_scene_saved_as_ply_files_plans_as_the_firmware_does() {
    let v = Vocab::project();
    let bytes = ModelBytes::read(&model()).expect("models/default.sfw");
    let fw = RuntimeFirmware::new(bytes).expect("default model");
    let cfg = Config {
        num_pts: fw.num_pts(),
        ..Default::default()
    };
    let mut link = LinkPlanner::new(fw);
    // demo --seed 5: a line of "the objects with the same class as the cyan glass bag"
    for (kind, seed) in [(StructureKind::Line, 5u64), (StructureKind::Circle, 4)] {
        let s = generate(kind, seed, &v, false);
        let w = world_of(&s);
        let obs = observe(
            &w,
            &s,
            &cfg.scene_camera(),
            cfg.num_pts,
            &v,
            &mut observation_rng(kind, seed),
        );
        let dir = tmp(&format!("scene{seed}"));
        for (i, c) in obs.clouds.iter().enumerate() {
            write_ply(&dir.join(format!("object_{i:02}.ply")), &c.xyz, &c.rgb);
        }
        let flags = flags_for(&s.structured.selection);
        let model_path = model();
        let mut args: Vec<&str> = vec![
            dir.to_str().unwrap(),
            "--model",
            model_path.to_str().unwrap(),
        ];
        args.extend(flags.iter().map(|f| f.as_str()));
        let (code, stdout, stderr) = run(&args);
        assert_eq!(code, 0, "{args:?}: {stderr}");
        let doc: serde_json::Value = serde_json::from_str(&stdout).expect("one JSON document");
        // the scene's own English sentence gives the same answer as the flags
        let (code, english, stderr) = run(&[
            dir.to_str().unwrap(),
            "--model",
            model_path.to_str().unwrap(),
            "--instruction",
            &s.text,
        ]);
        assert_eq!(code, 0, "{}: {stderr}", s.text);
        assert_eq!(english, stdout, "{}", s.text);
        // the words gave the scene's own tokens
        let tokens: Vec<String> = doc["instruction"]["tokens"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t.as_str().unwrap().to_string())
            .collect();
        assert_eq!(tokens, s.structured.selection.to_vec(), "{flags:?}");
        // the same selection and moves as the firmware behind the link, bit for bit
        let plan = link.plan(&obs).expect("firmware plan");
        let selection: Vec<usize> = doc["selection"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(
            selection,
            plan.moves.iter().map(|m| m.object).collect::<Vec<_>>()
        );
        let mut sorted = selection.clone();
        sorted.sort_unstable();
        let mut want = plan.selection.clone();
        want.sort_unstable();
        assert_eq!(sorted, want);
        for (m, p) in plan.moves.iter().zip(doc["poses"].as_array().unwrap()) {
            let Target::Motion { from, to, yaw } = m.target else {
                panic!("a motion")
            };
            let num = |x: &serde_json::Value| x.as_f64().unwrap() as f32;
            let td = &p["top_down"];
            assert_eq!(
                td["from"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(num)
                    .collect::<Vec<_>>(),
                from.to_vec()
            );
            assert_eq!(
                td["to"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(num)
                    .collect::<Vec<_>>(),
                to.to_vec()
            );
            assert_eq!(num(&td["yaw_rad"]), yaw);
            assert!(p["file"]
                .as_str()
                .unwrap()
                .ends_with(&format!("object_{:02}.ply", m.object)));
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn bad_scenes_and_bad_words_exit_2_with_a_message_naming_them() {
    let dir = tmp("bad");
    let good = dir.join("good");
    std::fs::create_dir_all(&good).unwrap();
    let cube: Vec<[f32; 3]> = (0..64)
        .map(|i| {
            [
                0.5 + 0.01 * (i % 4) as f32,
                0.01 * (i / 4 % 4) as f32,
                0.01 * (i / 16) as f32,
            ]
        })
        .collect();
    write_ply(
        &good.join("a.ply"),
        &cube,
        &vec![[1.0, 0.0, 0.0]; cube.len()],
    );
    let text = dir.join("notes.ply");
    std::fs::write(&text, "these are not points").unwrap();
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let many = dir.join("many");
    std::fs::create_dir_all(&many).unwrap();
    for i in 0..12 {
        write_ply(
            &many.join(format!("o{i:02}.ply")),
            &cube,
            &vec![[0.0, 0.0, 1.0]; cube.len()],
        );
    }
    let nocolour = dir.join("nocolour.ply");
    let mut b = format!("ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n", cube.len());
    cube.iter()
        .for_each(|p| b.push_str(&format!("{} {} {}\n", p[0], p[1], p[2])));
    std::fs::write(&nocolour, b).unwrap();
    let m = model();
    let m = m.to_str().unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec![s(&dir.join("absent"))], "absent"),
        (vec![s(&text)], "notes.ply: not a readable PLY file"),
        (vec![s(&empty)], "no .ply files"),
        (vec![s(&many)], "12 objects"),
        (vec![s(&nocolour)], "nocolour.ply: no colours"),
        (
            vec![s(&good), "--shape".into(), "pyramid".into()],
            "--shape pyramid",
        ),
        (
            vec![s(&good), "--select".into(), "colour:blue".into()],
            "unknown type `colour`",
        ),
        (
            vec![s(&good), "--select".into(), "height:greater".into()],
            "needs --anchor",
        ),
        (
            vec![
                s(&good),
                "--instruction".into(),
                "put the blue things in a pyramid".into(),
            ],
            "pyramid",
        ),
        (
            vec![
                s(&good),
                "--instruction".into(),
                "put them in a circle".into(),
            ],
            "which objects",
        ),
    ];
    for (mut args, want) in cases {
        let english = args.iter().any(|a| a == "--instruction");
        if !english && !args.iter().any(|a| a == "--shape") {
            args.extend(["--shape".into(), "circle".into()]);
        }
        if !english && !args.iter().any(|a| a == "--select") {
            args.extend(["--select".into(), "color:red".into()]);
        }
        args.extend(["--model".into(), m.into()]);
        let (code, stdout, stderr) = run(&args.iter().map(|a| a.as_str()).collect::<Vec<_>>());
        assert_eq!(code, 2, "{args:?}: {stdout}{stderr}");
        assert!(
            stderr.contains(want),
            "{args:?}: wanted `{want}` in: {stderr}"
        );
        assert!(stdout.is_empty(), "no JSON on failure: {stdout}");
    }
    // the good file plans: one object, selected or not, and valid JSON
    let (code, stdout, stderr) = run(&[
        &s(&good),
        "--shape",
        "circle",
        "--select",
        "color:red",
        "--model",
        m,
    ]);
    assert_eq!(code, 0, "{stderr}");
    let doc: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(doc["objects"].as_array().unwrap().len(), 1);
    assert_eq!(
        doc["instruction"]["defaults_applied"]
            .as_array()
            .unwrap()
            .len(),
        4,
        "{doc}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
