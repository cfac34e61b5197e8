//! `plan`: the firmware's computation on a user's own segmented scene. The instruction comes as
//! structured words ([`PlanInstruction`]), becomes the 9-token selection sentence of
//! `docs/contract.md` §6, and the runtime selects the objects and predicts their poses; the
//! answer is one JSON document (`docs/plan.md`).

use crate::task::ply_scene::{resample, UserObject};
use crate::task::scene::{ROT_WORDS, SIZE_WORDS, X_WORDS, Y_WORDS};
use crate::task::vocab::Vocab;
use crate::task::TaskError;
use firmware_proto::motion::move_by;
use serde_json::{json, Value};
use structformer_runtime::into_slice;
use structformer_runtime::{Model, ObjectCloud, PoseOutput, Sampling, MAX_OBJECTS};

/// The instruction as words; `None` fields take the defaults of [`PlanInstruction::tokens`],
/// which reports each one it applied.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlanInstruction {
    /// circle, line, tower, dinner (the table setting).
    pub shape: String,
    /// small, medium, large (circles and lines only).
    pub size: Option<String>,
    /// Along x (away from the robot): bottom, middle, top.
    pub x: Option<String>,
    /// Along y: right, center, left.
    pub y: Option<String>,
    /// north, east, south, west.
    pub facing: Option<String>,
    /// Which objects: `color:blue`, `material:metal`, `class:Mug`; `same:color` (or
    /// `same:material`, `same:class`) for the same feature as the anchor; `height:greater`,
    /// `height:less`, `height:equal`, `volume:...` for a comparison with it.
    pub select: String,
    /// The anchor's features (`class:Mug`, `color:red`, `material:plastic`; any subset), for
    /// `same:` and comparisons.
    pub anchor: Vec<String>,
}

impl PlanInstruction {
    /// The words an English sentence gives (`structformer_runtime::language::parse`); the
    /// fields it leaves unsaid stay `None`, so [`PlanInstruction::tokens`] applies and reports
    /// the same defaults as for flags.
    pub fn from_english(text: &str) -> Result<Self, TaskError> {
        let p = structformer_runtime::language::parse(text)
            .map_err(|e| TaskError::Instruction(e.to_string()))?;
        let shape = p.shape.ok_or_else(|| {
            TaskError::Instruction(
                "the sentence names no structure (circle, line, tower or table setting)".into(),
            )
        })?;
        let query = p.query.ok_or_else(|| {
            TaskError::Instruction("the sentence does not say which objects to move".into())
        })?;
        let select = match query.token().split_once(':') {
            Some((ty, "MASK")) => format!("same:{ty}"),
            _ => query.token().to_string(),
        };
        let word = |words: &[&str], b: Option<u8>| {
            b.and_then(|b| words.get(b as usize)).map(|w| w.to_string())
        };
        let a = p.anchor;
        let anchor = [
            a.class.map(|c| c.token()),
            a.color.map(|c| c.token()),
            a.material.map(|m| m.token()),
        ]
        .into_iter()
        .flatten()
        .map(String::from)
        .collect();
        Ok(PlanInstruction {
            shape: shape.name().to_string(),
            size: word(&SIZE_WORDS, p.radius),
            x: word(&X_WORDS, p.position_x),
            y: word(&Y_WORDS, p.position_y),
            facing: word(&ROT_WORDS, p.rotation),
            select,
            anchor,
        })
    }
}

/// The sentence the firmware gets and what was filled in.
#[derive(Clone, Debug, PartialEq)]
pub struct Tokens {
    pub selection: [String; 9],
    /// "position_x:1 (middle: not given)", one per default applied.
    pub defaults: Vec<String>,
}

fn word_bin(
    field: &str,
    given: &Option<String>,
    words: &[&str],
    default: &str,
    defaults: &mut Vec<String>,
) -> Result<usize, TaskError> {
    let w = given
        .as_deref()
        .map(str::to_lowercase)
        .unwrap_or_else(|| default.to_string());
    let b = words.iter().position(|x| *x == w).ok_or_else(|| {
        TaskError::Instruction(format!(
            "--{field} {w}: expected one of {}",
            words.join(", ")
        ))
    })?;
    if given.is_none() {
        defaults.push(format!("{field} {default} (not given)"));
    }
    Ok(b)
}

impl PlanInstruction {
    /// The selection sentence as vocabulary tokens; errors name the flag and the choices.
    pub fn tokens(&self, v: &Vocab) -> Result<Tokens, TaskError> {
        let mut defaults = Vec::new();
        let shape = match self.shape.to_lowercase().as_str() {
            "circle" | "ring" => "circle",
            "line" | "row" => "line",
            "tower" | "stack" => "tower",
            "dinner" | "table-setting" | "table_setting" => "dinner",
            s => {
                return Err(TaskError::Instruction(format!(
                    "--shape {s}: expected circle, line, tower or dinner (the table setting)"
                )))
            }
        };
        let radius = if matches!(shape, "circle" | "line") {
            format!(
                "radius:{}",
                word_bin("size", &self.size, &SIZE_WORDS, "medium", &mut defaults)?
            )
        } else if let Some(s) = &self.size {
            return Err(TaskError::Instruction(format!(
                "--size {s}: a {shape} has no size (only circles and lines do)"
            )));
        } else {
            "PAD".to_string()
        };
        let x = word_bin("x", &self.x, &X_WORDS, "middle", &mut defaults)?;
        let y = word_bin("y", &self.y, &Y_WORDS, "center", &mut defaults)?;
        let rot = word_bin("facing", &self.facing, &ROT_WORDS, "north", &mut defaults)?;
        let (ty, value) = self.select.split_once(':').ok_or_else(|| {
            TaskError::Instruction(format!(
                "--select {}: expected TYPE:VALUE, e.g. color:blue, class:Mug, same:color, \
                 height:greater",
                self.select
            ))
        })?;
        let ty = if ty == "volume" { "volumn" } else { ty };
        let (query, needs_anchor) = match ty {
            "color" | "material" | "class" => (format!("{ty}:{value}"), false),
            "same" if ["color", "material", "class"].contains(&value) => {
                (format!("{value}:MASK"), true)
            }
            "same" => {
                return Err(TaskError::Instruction(format!(
                    "--select same:{value}: expected same:color, same:material or same:class"
                )))
            }
            "height" | "volumn" if ["less", "greater", "equal"].contains(&value) => {
                (format!("{ty}:{value}"), true)
            }
            "height" | "volumn" => {
                return Err(TaskError::Instruction(format!(
                    "--select {}: expected less, greater or equal",
                    self.select
                )))
            }
            _ => {
                return Err(TaskError::Instruction(format!(
                "--select {}: unknown type `{ty}` (color, material, class, same, height, volume)",
                self.select
            )))
            }
        };
        if v.id(&query).is_none() || query.ends_with(":MASK") && !needs_anchor {
            return Err(TaskError::Instruction(format!(
                "--select {}: `{value}` is not in the vocabulary{}",
                self.select,
                choices(v, ty)
            )));
        }
        let mut anchor = ["PAD".to_string(), "PAD".to_string(), "PAD".to_string()];
        if needs_anchor {
            if self.anchor.is_empty() {
                return Err(TaskError::Instruction(format!(
                    "--select {}: needs --anchor (e.g. --anchor class:Mug,color:red)",
                    self.select
                )));
            }
            for (k, ty) in ["class", "color", "material"].iter().enumerate() {
                anchor[k] = format!("{ty}:MASK");
            }
            for a in &self.anchor {
                let (aty, aval) = a.split_once(':').ok_or_else(|| {
                    TaskError::Instruction(format!("--anchor {a}: expected TYPE:VALUE"))
                })?;
                let k = ["class", "color", "material"]
                    .iter()
                    .position(|t| *t == aty)
                    .ok_or_else(|| {
                        TaskError::Instruction(format!(
                            "--anchor {a}: the anchor is described by class, color and material"
                        ))
                    })?;
                if v.id(a).is_none() || aval == "MASK" {
                    return Err(TaskError::Instruction(format!(
                        "--anchor {a}: `{aval}` is not in the vocabulary{}",
                        choices(v, aty)
                    )));
                }
                anchor[k] = a.clone();
            }
        } else if !self.anchor.is_empty() {
            return Err(TaskError::Instruction(format!(
                "--anchor: `--select {}` names the objects \
                directly; an anchor belongs to same: and comparisons",
                self.select
            )));
        }
        let selection = [
            format!("shape:{shape}"),
            format!("rotation:{rot}"),
            format!("position_x:{x}"),
            format!("position_y:{y}"),
            radius,
            query,
            anchor[0].clone(),
            anchor[1].clone(),
            anchor[2].clone(),
        ];
        Ok(Tokens {
            selection,
            defaults,
        })
    }
}

/// The `plan` flags that say what a 9-token selection sentence says (the inverse of
/// [`PlanInstruction::tokens`] for the sentences the generator writes).
pub fn flags_for(tokens: &[String; 9]) -> Vec<String> {
    let bin = |t: &str| {
        t.split(':')
            .nth(1)
            .and_then(|b| b.parse::<usize>().ok())
            .unwrap_or(0)
    };
    let word = |words: &[&str], t: &str| words.get(bin(t)).copied().unwrap_or("?").to_string();
    let mut f = vec![
        "--shape".into(),
        tokens[0].trim_start_matches("shape:").to_string(),
    ];
    if tokens[4] != "PAD" {
        f.extend(["--size".into(), word(&SIZE_WORDS, &tokens[4])]);
    }
    f.extend([
        "--x".into(),
        word(&X_WORDS, &tokens[2]),
        "--y".into(),
        word(&Y_WORDS, &tokens[3]),
        "--facing".into(),
        word(&ROT_WORDS, &tokens[1]),
    ]);
    let select = match tokens[5].split_once(':') {
        Some((t, "MASK")) => format!("same:{t}"),
        Some(("volumn", c)) => format!("volume:{c}"),
        _ => tokens[5].clone(),
    };
    f.extend(["--select".into(), select]);
    let anchor: Vec<&str> = tokens[6..]
        .iter()
        .filter(|t| *t != "PAD" && !t.ends_with(":MASK"))
        .map(|t| t.as_str())
        .collect();
    if !anchor.is_empty() {
        f.extend(["--anchor".into(), anchor.join(",")]);
    }
    f
}

fn choices(v: &Vocab, ty: &str) -> String {
    match v.types.iter().find(|(t, _)| t == ty) {
        Some((_, crate::task::vocab::TypeDef::Discrete(values))) => {
            format!(" (one of {})", values.join(", "))
        }
        _ => String::new(),
    }
}

/// Runs the model on the scene and builds the JSON answer. `seed` drives the resampling of
/// clouds to the model's point count.
pub fn plan(
    model_bytes: &[u8],
    objects: &[UserObject],
    tokens: &Tokens,
    seed: u64,
) -> Result<Value, TaskError> {
    let model =
        Model::load(model_bytes).map_err(|e| TaskError::Model(format!("model file: {e}")))?;
    let (Some(sc), Some(pc)) = (model.selection_config(), model.pose_config()) else {
        return Err(TaskError::Model(
            "model file: `plan` needs both networks (selection and pose) in one .sfw".into(),
        ));
    };
    if sc.num_pts != pc.num_pts {
        return Err(TaskError::Model(format!(
            "model file: the networks take different clouds ({} and {} points)",
            sc.num_pts, pc.num_pts
        )));
    }
    if objects.len() > MAX_OBJECTS {
        return Err(TaskError::Model(format!(
            "{} objects: the model takes at most {MAX_OBJECTS} (the selection network's maximum)",
            objects.len()
        )));
    }
    let num_pts = sc.num_pts as usize;
    let needs_rgb = sc.use_rgb;
    if let Some(o) = objects.iter().find(|o| needs_rgb && o.rgb.is_none()) {
        return Err(TaskError::Model(format!(
            "{}: no colours (red, green, blue), which the selection network needs",
            o.file.display()
        )));
    }
    let clouds: Vec<crate::sim::camera::ObjectCloud> = objects
        .iter()
        .enumerate()
        .map(|(i, o)| resample(o, num_pts, seed, i))
        .collect();
    // ids from the model file's own vocabulary (a model trained elsewhere may number them
    // differently from models/type_vocabs.json)
    let tok = model
        .tokenizer()
        .map_err(|e| TaskError::Model(format!("model file: {e}")))?;
    let mut sentence = [0u32; 9];
    for (k, t) in tokens.selection.iter().enumerate() {
        if let Some((ty, value)) = t.split_once(':') {
            sentence[k] = tok.lookup(ty, value).map_err(|_| {
                TaskError::Model(format!("the model's vocabulary has no token {t}"))
            })?;
        }
    }
    let inputs: Vec<ObjectCloud> = clouds
        .iter()
        .map(|c| ObjectCloud {
            xyz: &c.xyz,
            rgb: if c.rgb.is_empty() { None } else { Some(&c.rgb) },
        })
        .collect();
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut poses = [PoseOutput::default()];
    let out = model
        .rearrange(
            &mut arena,
            &inputs,
            &sentence,
            Sampling::Deterministic,
            poses.len(),
            &mut into_slice(&mut poses),
        )
        .map_err(|e| TaskError::Model(format!("runtime: {e}")))?;
    let pose = &poses[0];
    let name = |i: usize| objects[i].file.display().to_string();
    let per_object: Vec<Value> = objects
        .iter()
        .enumerate()
        .map(|(i, o)| {
            json!({
                "index": i,
                "file": name(i),
                "points": o.xyz.len(),
                "colour": o.rgb.is_some(),
                "logit": out.selection.logits[i],
                "selected": out.selection.selected[i],
            })
        })
        .collect();
    let moves: Vec<Value> = out
        .query
        .iter()
        .enumerate()
        .map(|(k, &q)| {
            let q = q as usize;
            // the firmware's top-down motion for this prediction (host and Cortex-M)
            let (from, to, yaw) = move_by(&pose.structure, &pose.objects[k], pose.centroids[k]);
            let w = &pose.world[k];
            json!({
                "order": k,
                "object": q,
                "file": name(q),
                "centroid": pose.centroids[k],
                "pose_in_structure": pose.objects[k],
                "world_motion": { "rotation": w.rotation, "translation": w.translation },
                "top_down": { "from": from, "to": to, "yaw_rad": yaw },
            })
        })
        .collect();
    let doc = json!({
        "instruction": { "tokens": tokens.selection, "defaults_applied": tokens.defaults },
        "num_pts": num_pts,
        "objects": per_object,
        "selection": out.query.iter().map(|&q| q as usize).collect::<Vec<_>>(),
        "structure_pose": pose.structure,
        "poses": moves,
    });
    // the runtime guarantees finite outputs; a JSON number cannot be anything else
    Ok(doc)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ins(shape: &str, select: &str, anchor: &[&str]) -> PlanInstruction {
        PlanInstruction {
            shape: shape.into(),
            select: select.into(),
            anchor: anchor.iter().map(|s| s.to_string()).collect(),
            ..Default::default()
        }
    }

    #[test]
    fn words_become_the_generator_tokens_with_defaults_reported() {
        let v = Vocab::project();
        let t = PlanInstruction {
            size: Some("large".into()),
            x: Some("top".into()),
            y: Some("left".into()),
            facing: Some("west".into()),
            ..ins("circle", "color:blue", &[])
        }
        .tokens(&v)
        .unwrap();
        assert_eq!(
            t.selection,
            [
                "shape:circle",
                "rotation:3",
                "position_x:2",
                "position_y:2",
                "radius:2",
                "color:blue",
                "PAD",
                "PAD",
                "PAD"
            ]
            .map(String::from)
        );
        assert!(t.defaults.is_empty());
        let t = ins("tower", "height:greater", &["class:Mug", "color:red"])
            .tokens(&v)
            .unwrap();
        assert_eq!(
            t.selection,
            [
                "shape:tower",
                "rotation:2",
                "position_x:1",
                "position_y:1",
                "PAD",
                "height:greater",
                "class:Mug",
                "color:red",
                "material:MASK"
            ]
            .map(String::from)
        );
        assert_eq!(t.defaults.len(), 3, "{:?}", t.defaults);
        let t = ins("line", "same:material", &["material:glass"])
            .tokens(&v)
            .unwrap();
        assert_eq!(t.selection[5], "material:MASK");
        assert_eq!(t.selection[4], "radius:1");
        assert_eq!(
            ins("dinner", "volume:less", &["class:Plate"])
                .tokens(&v)
                .unwrap()
                .selection[5],
            "volumn:less"
        );
        // every token is one the vocabulary has
        for tok in &t.selection {
            assert!(tok == "PAD" || v.id(tok).is_some(), "{tok}");
        }
    }

    #[test]
    fn english_gives_the_same_tokens_as_the_flags() {
        let v = Vocab::project();
        let flags = PlanInstruction {
            size: Some("large".into()),
            y: Some("left".into()),
            ..ins("circle", "color:blue", &[])
        };
        let english = PlanInstruction::from_english(
            "Please put the blue objects in a large circle on the left",
        )
        .unwrap();
        assert_eq!(english, flags);
        assert_eq!(english.tokens(&v).unwrap(), flags.tokens(&v).unwrap());
        let t =
            PlanInstruction::from_english("stack the objects taller than the red mug into a tower")
                .unwrap()
                .tokens(&v)
                .unwrap();
        assert_eq!(
            t.selection[5..],
            ["height:greater", "class:Mug", "color:red", "material:MASK"].map(String::from)
        );
        let t = PlanInstruction::from_english(
            "line up the things made of the same material as the glass bowl, facing west",
        )
        .unwrap()
        .tokens(&v)
        .unwrap();
        assert_eq!(
            t.selection[..6],
            [
                "shape:line",
                "rotation:3",
                "position_x:1",
                "position_y:1",
                "radius:1",
                "material:MASK"
            ]
            .map(String::from)
        );
        assert!(PlanInstruction::from_english("put the blue objects somewhere").is_err());
        assert!(PlanInstruction::from_english("make a circle")
            .unwrap_err()
            .to_string()
            .contains("which objects"));
    }

    #[test]
    fn bad_words_name_the_flag_and_the_choices() {
        let v = Vocab::project();
        let cases: Vec<(PlanInstruction, &str)> = vec![
            (ins("pyramid", "color:blue", &[]), "--shape pyramid"),
            (
                PlanInstruction {
                    size: Some("huge".into()),
                    ..ins("circle", "color:blue", &[])
                },
                "small, medium, large",
            ),
            (
                PlanInstruction {
                    size: Some("large".into()),
                    ..ins("tower", "color:blue", &[])
                },
                "no size",
            ),
            (
                PlanInstruction {
                    facing: Some("up".into()),
                    ..ins("line", "color:blue", &[])
                },
                "south, east, north, west",
            ),
            (ins("line", "color:purple", &[]), "blue, cyan"),
            (ins("line", "class:mug", &[]), "Mug"),
            (ins("line", "blue", &[]), "TYPE:VALUE"),
            (ins("line", "same:size", &[]), "same:color"),
            (ins("line", "height:more", &[]), "less, greater or equal"),
            (ins("line", "height:greater", &[]), "needs --anchor"),
            (
                ins("line", "color:blue", &["class:Mug"]),
                "names the objects directly",
            ),
            (
                ins("line", "same:color", &["shape:circle"]),
                "class, color and material",
            ),
            (
                ins("line", "same:color", &["color:MASK"]),
                "not in the vocabulary",
            ),
            (ins("line", "color:MASK", &[]), "not in the vocabulary"),
        ];
        for (i, want) in cases {
            let e = i.tokens(&v).expect_err(want);
            assert!(e.to_string().contains(want), "{e} (wanted {want})");
        }
    }
}
