//! Episodes and their verdicts.
//!
//! Success criteria (all must hold):
//! - selection: the planner selected exactly the query objects;
//! - placement, by [`Config::criteria`]: [`Criteria::Instruction`] checks the instructed
//!   structure to the resolution of its tokens ([`crate::task::criteria`], for learned planners);
//!   [`Criteria::Goal`] (the oracle's) checks each query object against its goal (the
//!   generator's settled goal pose):
//!   circle / line / dinner: planar position within [`POS_TOL`] (3 cm) and yaw within
//!   [`YAW_TOL`] (15 degrees; modulo the object's symmetry: none for rotationally symmetric
//!   objects, a half turn for two-fold ones); tower: planar position within [`TOWER_POS_TOL`]
//!   (2.5 cm), height within [`TOWER_Z_TOL`] (1.5 cm, i.e. stacked in order), same yaw rule;
//! - physical validity, over every object after a 1 s wait: settled (below 2 cm/s and
//!   0.2 rad/s), upright (tilt below 10 degrees: nothing knocked over), on the table,
//!   no interpenetration deeper than 5 mm.
//!
//! Distractors (and the anchor) that moved more than 1 cm are counted and reported; they
//! fail the episode only if knocked over or pushed off the table.

use crate::firmware::planner::{Plan, PlanError, Planner};
use crate::frames::over_table;
use crate::kin;
use crate::rng::Rng;
use crate::robot::arm::{
    blocking_neighbour, grasp_from_cloud, pick_and_place, Controller, PickPlace, SkillError,
};
use crate::robot::execution::{aside_offset, clear_shift, execution_order, planar, ON_TABLE_Z};
use crate::sim::camera::{capture, Camera, ObjectCloud};
use crate::sim::pictures::Pictures;
use crate::sim::world::{object_tilt, yaw_error, yaw_of, World, DT};
use crate::task::observation::{observation_rng, observe, world_of, Observation, SCENE_CAMERA};
use crate::task::scene::{Scenario, StructureKind};
use crate::task::vocab::Vocab;
use serde::Serialize;
use std::f32::consts::PI;

pub const POS_TOL: f32 = 0.03;
pub const TOWER_POS_TOL: f32 = 0.025;
pub const TOWER_Z_TOL: f32 = 0.015;
pub const YAW_TOL: f32 = 15.0 * PI / 180.0;
pub const TILT_TOL: f32 = 10.0 * PI / 180.0;
pub const MOVED_TOL: f32 = 0.01;
/// The arm's reach for a command's target: the Panda's 855 mm, measured in the plane from the
/// base axis (the host refuses a target further out before the arm moves).
pub const REACH: f32 = 0.855;
/// Heights a command's target may have above the table (m).
pub const TARGET_Z: (f32, f32) = (-0.05, 0.5);

/// Why the host refuses one command of a plan before the arm moves ([`check_move`]).
#[derive(Clone, Debug, PartialEq)]
pub enum BadMove {
    UnknownObject { object: usize, objects: usize },
    NonFinite,
    NonFiniteTarget,
    OffTable { x: f32, y: f32 },
    Height(f32),
    OutOfReach { x: f32, y: f32 },
}

impl std::fmt::Display for BadMove {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            BadMove::UnknownObject { object, objects } => {
                write!(f, "unknown object {object} (the scene has {objects})")
            }
            BadMove::NonFinite => f.write_str("non-finite numbers"),
            BadMove::NonFiniteTarget => f.write_str("a non-finite target"),
            BadMove::OffTable { x, y } => write!(f, "target ({x:.3}, {y:.3}) outside the table"),
            BadMove::Height(z) => write!(f, "target height {z:.3} m outside {TARGET_Z:?}"),
            BadMove::OutOfReach { x, y } => write!(
                f,
                "target ({x:.3}, {y:.3}) beyond the arm's reach ({REACH} m)"
            ),
        }
    }
}

impl std::error::Error for BadMove {}

/// Checks one command of a plan before the arm moves: a known object, finite numbers, a
/// target over the table, at a sane height and within reach. `observed`: every object's pose
/// when the plan's observation was taken (relative motions apply to it).
pub fn check_move(
    mv: &crate::firmware::planner::Move,
    observed: &[rapier3d::math::Pose],
) -> Result<(), BadMove> {
    let Some(at) = observed.get(mv.object) else {
        return Err(BadMove::UnknownObject {
            object: mv.object,
            objects: observed.len(),
        });
    };
    if !mv.is_finite() {
        return Err(BadMove::NonFinite);
    }
    let t = mv.target(at).translation;
    if ![t.x, t.y, t.z].iter().all(|v| v.is_finite()) {
        return Err(BadMove::NonFiniteTarget);
    }
    if !over_table(t.x, t.y) {
        return Err(BadMove::OffTable { x: t.x, y: t.y });
    }
    if !(TARGET_Z.0..=TARGET_Z.1).contains(&t.z) {
        return Err(BadMove::Height(t.z));
    }
    if t.x.hypot(t.y) > REACH {
        return Err(BadMove::OutOfReach { x: t.x, y: t.y });
    }
    Ok(())
}

#[derive(Clone, Debug)]
pub struct Config {
    pub num_pts: usize,
    /// Which placement criteria decide success (both are always reported).
    pub criteria: Criteria,
    /// Which dimension band objects are drawn from (`Test`: the held-out novel objects).
    pub band: crate::task::objects::DimBand,
    pub cam_width: usize,
    pub cam_height: usize,
    pub original_comparators: bool,
    /// Closed-loop placement: after each object is placed, observe again and have the
    /// planner decode the remaining objects with the placed ones where they are
    /// ([`Planner::replan`]); planners that plan once ignore it.
    pub closed_loop: bool,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            num_pts: 1024,
            criteria: Criteria::Goal,
            band: crate::task::objects::DimBand::Any,
            cam_width: SCENE_CAMERA.0,
            cam_height: SCENE_CAMERA.1,
            original_comparators: false,
            closed_loop: false,
        }
    }
}

impl Config {
    /// The scene camera at this configuration's resolution.
    pub fn scene_camera(&self) -> Camera {
        Camera::scene(self.cam_width, self.cam_height)
    }
}

/// Placement criteria.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Criteria {
    /// Every query object at the generator's goal (positions and yaw within the tolerances
    /// above): the oracle's test, since it is given those goals.
    Goal,
    /// The structure the instruction names, to the resolution of its tokens
    /// ([`crate::task::criteria`]): the test for a learned planner, which sees only the tokens.
    Instruction,
}

/// A neighbour moved out of the way before a pick it blocked.
#[derive(Clone, Debug, Serialize)]
pub struct MovedAside {
    pub object: usize,
    /// The object whose pick it blocked.
    pub before: usize,
    /// Planar offset it was moved by (m).
    pub offset: [f32; 2],
    /// Why its pick and place failed, if it did.
    pub error: Option<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct ObjectResult {
    pub object: usize,
    pub class: String,
    pub pos_err: f32,
    pub z_err: f32,
    pub yaw_err: f32,
    pub tilt: f32,
    pub ok: bool,
}

#[derive(Clone, Debug, Serialize)]
pub struct EpisodeResult {
    pub structure: String,
    pub seed: u64,
    pub instruction: String,
    pub structure_tokens: Vec<String>,
    pub selection_tokens: Vec<String>,
    pub success: bool,
    pub selection_correct: bool,
    /// Every query object at its generator goal ([`Criteria::Goal`]).
    pub goals_reached: bool,
    /// The instructed structure was built ([`Criteria::Instruction`]); reasons if not.
    pub structure_built: bool,
    pub instruction_failures: Vec<String>,
    /// Physically valid: nothing unsettled, knocked over, off the table or interpenetrating.
    pub physically_valid: bool,
    pub failures: Vec<String>,
    pub objects: Vec<ObjectResult>,
    pub distractors_moved: usize,
    /// Picks repeated after a missed grasp or a slip.
    pub retries: usize,
    /// Objects in the order their moves were executed ([`crate::robot::execution`]).
    pub execution_order: Vec<usize>,
    /// Places shifted clear of an object already there ([`crate::robot::execution::clear_shift`]):
    /// (object, planar shift in m), one per placement attempt.
    pub place_shifts: Vec<(usize, [f32; 2])>,
    /// Neighbours moved out of the way of a pick first ([`crate::robot::arm::blocking_neighbour`]).
    pub moved_aside: Vec<MovedAside>,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    /// Wall time of the one planner call (observation in, plan out; for the model planner
    /// the firmware's whole inference, critic included).
    pub plan_time_s: f64,
    /// Closed loop: the wall time of each replan after a placement (observation in, the
    /// remaining moves out), in order.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub replan_times_s: Vec<f64>,
    pub plan: Option<Plan>,
    /// Best-of-B planning only: the candidate carried out (0: the deterministic plan) and
    /// every candidate's critic score.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub critic: Option<CriticReport>,
    /// Commands of the plan the host refused before the arm moved ([`check_move`]); a
    /// refusal ends the episode without a motion.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub refused: Vec<Refusal>,
    /// Planners over a firmware link: what the link went through for this episode.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub link: Option<LinkReport>,
}

/// A command the host refused.
#[derive(Clone, Debug, Serialize)]
pub struct Refusal {
    /// Its position in the plan's moves.
    pub command: usize,
    pub object: usize,
    pub reason: String,
}

/// The link's record of one episode.
#[derive(Clone, Debug, Serialize)]
pub struct LinkReport {
    pub injected: crate::firmware::link::Injected,
    pub frames_rejected: u64,
    pub retries: u64,
    pub resets: u64,
    /// Arm commands from the firmware the host carried out.
    pub commands_executed: usize,
}

/// The critic's verdicts of one best-of-B planner call.
#[derive(Clone, Debug, Serialize)]
pub struct CriticReport {
    pub chosen: u32,
    /// Per candidate `[table, collision, support, structure, total]` (m).
    pub scores: Vec<[f32; 5]>,
}

/// Renders the world from `cam` into an RGB image.
pub fn picture(w: &World, cam: &Camera) -> image::RgbImage {
    let fr = capture(w, cam, None);
    image::RgbImage::from_fn(cam.width as u32, cam.height as u32, |u, v| {
        image::Rgb(fr.rgb[v as usize * cam.width + u as usize])
    })
}

/// Runs one episode with the planner `make_planner` builds for its scenario.
pub fn run_episode(
    kind: StructureKind,
    seed: u64,
    cfg: &Config,
    vocab: &Vocab,
    make_planner: &mut dyn FnMut(&Scenario) -> Box<dyn Planner>,
    pictures: Option<&mut Pictures>,
) -> EpisodeResult {
    let t_wall = std::time::Instant::now();
    let s =
        crate::task::scene::generate_with(kind, seed, vocab, cfg.original_comparators, cfg.band);
    run_scenario(&s, t_wall, cfg, vocab, make_planner, pictures)
}

/// The critic's choice in episode `seed` of `kind` under best-of-B planning, without carrying
/// the plan out: the scene, observation and planner of [`run_episode`] (`Ok(None)`: the
/// planner reports no scores). An episode whose choice is candidate 0 executes the
/// deterministic plan bit for bit, so it is the deterministic run's episode; `eval --choices`
/// lists the others. A failed plan is returned as the error: that episode is not the
/// deterministic run's either.
pub fn plan_choice(
    kind: StructureKind,
    seed: u64,
    cfg: &Config,
    vocab: &Vocab,
    make_planner: &mut dyn FnMut(&Scenario) -> Box<dyn Planner>,
) -> Result<Option<u32>, PlanError> {
    let s =
        crate::task::scene::generate_with(kind, seed, vocab, cfg.original_comparators, cfg.band);
    let (_, _, obs, mut planner) = start(&s, cfg, vocab, make_planner);
    planner.plan(&obs)?;
    Ok(planner.last_scores().map(|(chosen, _)| chosen))
}

/// How every episode of `s` starts: its world, the observation the planner is given (the
/// first draw of the episode's observation noise, which goes on during execution) and the
/// planner. Shared by [`run_scenario`] and [`plan_choice`], so that both plan from the same bits.
fn start(
    s: &Scenario,
    cfg: &Config,
    vocab: &Vocab,
    make_planner: &mut dyn FnMut(&Scenario) -> Box<dyn Planner>,
) -> (World, Rng, Observation, Box<dyn Planner>) {
    let w = world_of(s);
    let mut rng = observation_rng(s.instruction.structure.kind, s.seed);
    let obs = observe(&w, s, &cfg.scene_camera(), cfg.num_pts, vocab, &mut rng);
    let planner = make_planner(s);
    (w, rng, obs, planner)
}

/// Moves object `b`, which blocks the pick of `blocked`, out of the way: by the nearest
/// offset that keeps it clear of `keep` and of the other objects' `clouds`, within the arm's
/// easy reach ([`aside_offset`]). `None` where there is no such spot or no grasp of `b`.
fn move_aside(
    ctl: &mut Controller,
    w: &mut World,
    b: usize,
    blocked: usize,
    clouds: &[ObjectCloud],
    keep: &[[f32; 2]],
    max_top: f32,
) -> Option<MovedAside> {
    let occupied: Vec<[f32; 2]> = clouds
        .iter()
        .enumerate()
        .filter(|&(i, _)| i != b)
        .flat_map(|(_, c)| planar(&c.xyz))
        .collect();
    let fp: Vec<[f32; 2]> = planar(&clouds[b].xyz).collect();
    let now = w.object_pose(b);
    let easy = |d: [f32; 2]| {
        let (x, y) = (now.translation.x + d[0], now.translation.y + d[1]);
        (0.32..0.68).contains(&x.hypot(y)) && over_table(x, y)
    };
    let d = aside_offset(&fp, keep, &occupied, easy)?;
    let grasp = grasp_from_cloud(&clouds[b].xyz)?;
    // a move by `d` without a turn: the in-hand pose is measured, so only the offset matters
    let target = rapier3d::math::Pose::from_parts(
        now.translation + rapier3d::math::Vector::new(d[0], d[1], 0.0),
        now.rotation,
    );
    let safe_z = (max_top + grasp.z + 0.05).max(0.22);
    let r = pick_and_place(
        ctl,
        w,
        &PickPlace {
            object: b,
            grasp,
            target,
            safe_z,
        },
    );
    Some(MovedAside {
        object: b,
        before: blocked,
        offset: d,
        error: r.err().map(|e| e.to_string()),
    })
}

/// Runs the episode of a given scenario (e.g. one built for a typed instruction,
/// [`crate::task::instructed_scene`]); `t_wall`: when its wall time started.
/// The planar footprint of an object's observed points carried by its move.
fn carried(
    mv: &crate::firmware::planner::Move,
    observed: &[rapier3d::math::Pose],
    obs: &Observation,
) -> Vec<[f32; 2]> {
    let carry = mv.target(&observed[mv.object]) * observed[mv.object].inverse();
    obs.clouds[mv.object]
        .xyz
        .iter()
        .map(|p| carry.rotation * rapier3d::math::Vector::new(p[0], p[1], p[2]) + carry.translation)
        .map(|q| [q.x, q.y])
        .collect()
}

pub fn run_scenario(
    s: &Scenario,
    t_wall: std::time::Instant,
    cfg: &Config,
    vocab: &Vocab,
    make_planner: &mut dyn FnMut(&Scenario) -> Box<dyn Planner>,
    mut pictures: Option<&mut Pictures>,
) -> EpisodeResult {
    let (kind, seed) = (s.instruction.structure.kind, s.seed);
    let (mut w, mut rng, obs, mut planner) = start(s, cfg, vocab, make_planner);
    if let Some(p) = pictures.as_deref_mut() {
        p.before = Some(capture(
            &w,
            &crate::sim::pictures::top_camera(crate::sim::pictures::TOP_SIZE),
            None,
        ));
    }
    // object poses when the plan's observation was taken: relative motions apply to these
    let observed: Vec<rapier3d::math::Pose> =
        (0..w.objects.len()).map(|i| w.object_pose(i)).collect();
    let mut failures = Vec::new();
    let t_plan = std::time::Instant::now();
    let planned = planner.plan(&obs);
    let plan_time_s = t_plan.elapsed().as_secs_f64();
    let critic = planner
        .last_scores()
        .map(|(chosen, scores)| CriticReport { chosen, scores });
    let link = planner.link_record();
    let plan = match planned {
        Ok(p) => Some(p),
        Err(e) => {
            failures.push(format!("planner: {e}"));
            None
        }
    };
    let mut sel = plan
        .as_ref()
        .map(|p| p.selection.clone())
        .unwrap_or_default();
    sel.sort_unstable();
    let mut want = s.query.clone();
    want.sort_unstable();
    let selection_correct = sel == want;
    if !selection_correct {
        failures.push(format!("selection {sel:?} != {want:?}"));
    }
    // every command is checked before the arm moves; one refused, none runs
    let refused: Vec<Refusal> = plan
        .iter()
        .flat_map(|p| p.moves.iter().enumerate())
        .filter_map(|(k, mv)| {
            check_move(mv, &observed).err().map(|reason| Refusal {
                command: k,
                object: mv.object,
                reason: reason.to_string(),
            })
        })
        .collect();
    for r in &refused {
        failures.push(format!(
            "command refused: move {} of object {}: {}",
            r.command, r.object, r.reason
        ));
    }
    let mut ctl = Controller::new(&w);
    let mut ex = Execution::default();
    if let Some(plan) = plan.as_ref().filter(|_| refused.is_empty()) {
        let run = Run {
            s,
            cfg,
            vocab,
            obs: &obs,
            observed: &observed,
        };
        ex = execute(
            &run,
            &mut w,
            &mut rng,
            &mut ctl,
            &mut *planner,
            plan,
            pictures.as_deref_mut(),
            &mut failures,
        );
    }
    settle(&mut ctl, &mut w, pictures.as_deref_mut());
    let v = verdict(s, vocab, &w);
    let physically_valid = v.physics_failures.is_empty();
    let goals_reached = v.goal_failures.is_empty();
    let structure_built = v.instruction_failures.is_empty();
    failures.extend(v.physics_failures);
    match cfg.criteria {
        Criteria::Goal => failures.extend(v.goal_failures),
        Criteria::Instruction => failures.extend(
            v.instruction_failures
                .iter()
                .map(|f| format!("instruction: {f}")),
        ),
    }
    if let Some(p) = pictures {
        p.after = Some(capture(
            &w,
            &crate::sim::pictures::top_camera(crate::sim::pictures::TOP_SIZE),
            None,
        ));
    }
    EpisodeResult {
        structure: kind.name().into(),
        seed,
        instruction: s.text.clone(),
        structure_tokens: s.structured.structure.to_vec(),
        selection_tokens: s.structured.selection.to_vec(),
        success: failures.is_empty(),
        selection_correct,
        goals_reached,
        structure_built,
        instruction_failures: v.instruction_failures,
        physically_valid,
        failures,
        objects: v.objects,
        distractors_moved: v.distractors_moved,
        retries: ex.retries,
        place_shifts: ex.place_shifts,
        moved_aside: ex.moved_aside,
        sim_time_s: w.time,
        wall_time_s: t_wall.elapsed().as_secs_f64(),
        plan_time_s,
        replan_times_s: ex.replan_times_s,
        link: link.map(|l| LinkReport {
            injected: l.injected,
            frames_rejected: l.frames_rejected,
            retries: l.retries,
            resets: l.resets,
            commands_executed: ex.executed.len(),
        }),
        execution_order: ex.executed,
        plan,
        critic,
        refused,
    }
}

/// What the episode's execution leaves for the result.
#[derive(Default)]
struct Execution {
    retries: usize,
    executed: Vec<usize>,
    place_shifts: Vec<(usize, [f32; 2])>,
    moved_aside: Vec<MovedAside>,
    replan_times_s: Vec<f64>,
}

/// What an episode runs on, fixed once its plan is made.
#[derive(Clone, Copy)]
struct Run<'r> {
    s: &'r Scenario,
    cfg: &'r Config,
    vocab: &'r Vocab,
    /// The plan's observation and the object poses when it was taken (relative motions
    /// apply to these).
    obs: &'r Observation,
    observed: &'r [rapier3d::math::Pose],
}

/// The moves not yet carried out and their goal footprints, updated by a closed-loop replan.
struct Remaining<'m> {
    moves: &'m mut [crate::firmware::planner::Move],
    goal: &'m mut [Vec<[f32; 2]>],
}

/// Carries out `plan` (every move already checked): in the execution order, each object
/// perceived where it is now, picked and placed, with one retry and a neighbour moved aside
/// where the hand cannot clear it; with closed-loop placement, a replan after each placement.
#[allow(clippy::too_many_arguments)]
fn execute(
    run: &Run<'_>,
    w: &mut World,
    rng: &mut Rng,
    ctl: &mut Controller,
    planner: &mut dyn Planner,
    plan: &Plan,
    pictures: Option<&mut Pictures>,
    failures: &mut Vec<String>,
) -> Execution {
    let Run {
        s,
        cfg,
        vocab,
        obs,
        observed,
    } = *run;
    let mut ex = Execution::default();
    let mut moves: Vec<crate::firmware::planner::Move> = plan.moves.clone();
    // footprints from the planner's observation: where each object stands, and the same
    // points carried by its move
    let now: Vec<Vec<[f32; 2]>> = moves
        .iter()
        .map(|mv| planar(&obs.clouds[mv.object].xyz).collect())
        .collect();
    let mut goal: Vec<Vec<[f32; 2]>> = moves.iter().map(|mv| carried(mv, observed, obs)).collect();
    if let Some(p) = pictures {
        p.footprints = moves
            .iter()
            .enumerate()
            .map(|(k, mv)| {
                let carry = mv.target(&observed[mv.object]) * observed[mv.object].inverse();
                let from = obs.clouds[mv.object].xyz.clone();
                let to = from
                    .iter()
                    .map(|p| carry * rapier3d::math::Vector::new(p[0], p[1], p[2]))
                    .map(|q| [q.x, q.y, q.z])
                    .collect();
                let o = &w.objects[mv.object].spec;
                crate::sim::pictures::Footprint {
                    object: mv.object,
                    order: k,
                    label: format!("{} {} {}", o.color, o.material, o.class),
                    from,
                    to,
                }
            })
            .collect();
        if p.animate {
            let every = (crate::sim::pictures::GIF_EVERY_S / DT).round() as u64;
            w.recorder = Some(crate::sim::pictures::Recorder::new(
                crate::sim::pictures::gif_camera(),
                every,
            ));
        }
    }
    let order = execution_order(&now, &goal);
    let mut placed_ok = Vec::new();
    for (n, &k) in order.iter().enumerate() {
        let mv = moves[k];
        ex.executed.push(mv.object);
        if let Some(r) = w.recorder.as_mut() {
            let o = &w.objects[mv.object].spec;
            r.caption = format!(
                "move {} of {}: goal {}, object {} ({} {} {})",
                n + 1,
                order.len(),
                k + 1,
                mv.object,
                o.color,
                o.material,
                o.class
            );
        }
        // perceive the object where it is now, pick and place it; one retry (perceiving
        // again) when the grasp missed or the object slipped out
        let (mut attempt, mut aside_tried) = (0, false);
        while attempt < 2 {
            let mut clouds: Vec<ObjectCloud> =
                observe(w, s, &cfg.scene_camera(), cfg.num_pts, vocab, rng).clouds;
            if clouds[mv.object].observed < 20 {
                let _ = ctl.move_linear(w, 0.35, 0.0, 0.45, 0.0, crate::robot::arm::TRANSIT_SPEED);
                clouds = observe(w, s, &cfg.scene_camera(), cfg.num_pts, vocab, rng).clouds;
            }
            let Some(grasp) = grasp_from_cloud(&clouds[mv.object].xyz) else {
                failures.push(format!("object {} not visible", mv.object));
                break;
            };
            let max_top = (0..w.objects.len())
                .map(|i| w.object_pose(i).translation.z + w.objects[i].spec.height)
                .fold(0.0, f32::max);
            let safe_z = (max_top + grasp.z + 0.05).max(0.22);
            let mut target = mv.target(&observed[mv.object]);
            if target.translation.z < ON_TABLE_Z {
                // a place on the table that something already covers: shift it clear
                let others: Vec<[f32; 2]> = clouds
                    .iter()
                    .enumerate()
                    .filter(|&(i, _)| i != mv.object)
                    .flat_map(|(_, c)| planar(&c.xyz))
                    .collect();
                if let Some(d) = clear_shift(&goal[k], &others).filter(|d| *d != [0.0, 0.0]) {
                    target.translation.x += d[0];
                    target.translation.y += d[1];
                    ex.place_shifts.push((mv.object, d));
                }
            }
            let pp = PickPlace {
                object: mv.object,
                grasp,
                target,
                safe_z,
            };
            if !aside_tried {
                aside_tried = true;
                // a neighbour the hand cannot clear at this pick goes out of the way
                // first, unless it is already in its place: then look again
                let placed = &ex.executed[..ex.executed.len() - 1];
                if let Some(b) = blocking_neighbour(w, &pp).filter(|b| !placed.contains(b)) {
                    // keep clear of the places still to be filled and of the blocked object
                    let keep: Vec<[f32; 2]> = order[n..]
                        .iter()
                        .flat_map(|&k| goal[k].iter().copied())
                        .chain(planar(&clouds[mv.object].xyz))
                        .collect();
                    if let Some(m) = move_aside(ctl, w, b, mv.object, &clouds, &keep, max_top) {
                        ex.moved_aside.push(m);
                        continue;
                    }
                }
            }
            attempt += 1;
            match pick_and_place(ctl, w, &pp) {
                Ok(()) => {
                    placed_ok.push(mv.object);
                    break;
                }
                Err(e) => {
                    let upright =
                        object_tilt(&w.object_pose(mv.object), &w.objects[mv.object].spec)
                            < TILT_TOL;
                    let retry = attempt == 1
                        && upright
                        && matches!(e, SkillError::GraspMissed | SkillError::Dropped);
                    if retry {
                        ex.retries += 1;
                    } else {
                        failures.push(format!(
                            "object {} ({}): {e}",
                            mv.object, w.objects[mv.object].spec.class
                        ));
                        break;
                    }
                }
            }
        }
        let last = placed_ok.last() == Some(&mv.object);
        if cfg.closed_loop && last && n + 1 < order.len() {
            let mut rest = Remaining {
                moves: &mut moves,
                goal: &mut goal,
            };
            replan_rest(
                run, w, rng, planner, &placed_ok, &mut rest, &mut ex, failures,
            );
        }
    }
    ex
}

/// Closed loop, after a placement: observes the table again and asks the planner for the
/// remaining moves with the placed objects (`placed`, in the order placed) where they are;
/// each new move replaces the old one if it passes [`check_move`].
#[allow(clippy::too_many_arguments)]
fn replan_rest(
    run: &Run<'_>,
    w: &World,
    rng: &mut Rng,
    planner: &mut dyn Planner,
    placed: &[usize],
    rest: &mut Remaining<'_>,
    ex: &mut Execution,
    failures: &mut Vec<String>,
) {
    let now = observe(
        w,
        run.s,
        &run.cfg.scene_camera(),
        run.cfg.num_pts,
        run.vocab,
        rng,
    );
    let motions: Vec<(usize, rapier3d::math::Pose)> = placed
        .iter()
        .map(|&i| (i, w.object_pose(i) * run.observed[i].inverse()))
        .collect();
    let t = std::time::Instant::now();
    match planner.replan(&now, &motions) {
        Some(Ok(p)) => {
            ex.replan_times_s.push(t.elapsed().as_secs_f64());
            for m in p.moves {
                let Some(j) = rest.moves.iter().position(|x| x.object == m.object) else {
                    continue;
                };
                match check_move(&m, run.observed) {
                    Ok(()) => {
                        rest.goal[j] = carried(&m, run.observed, run.obs);
                        rest.moves[j] = m;
                    }
                    Err(reason) => failures.push(format!(
                        "closed-loop move of object {} refused, the first plan's kept: {reason}",
                        m.object
                    )),
                }
            }
        }
        Some(Err(e)) => failures.push(format!("closed-loop replan: {e}")),
        None => {}
    }
}

/// Back home, then a second for everything to settle (the animation's frames kept).
fn settle(ctl: &mut Controller, w: &mut World, pictures: Option<&mut Pictures>) {
    let tcp = kin::pos(&kin::fk_tcp(&ctl.q_cmd));
    let _ = ctl.move_linear(
        w,
        tcp[0] as f32,
        tcp[1] as f32,
        (tcp[2] as f32).max(0.35),
        0.0,
        crate::robot::arm::APPROACH_SPEED,
    );
    if let Some(r) = w.recorder.as_mut() {
        r.caption = "back home, settling".into();
    }
    ctl.move_joints(w, &kin::Q_HOME);
    w.run((1.0 / DT) as usize);
    if let (Some(r), Some(p)) = (w.recorder.take(), pictures) {
        p.frames = r.frames;
    }
}

/// The verdict after the world settled: each query object against its goal, the
/// instruction's criteria, and the physical checks of every object.
struct Verdict {
    objects: Vec<ObjectResult>,
    goal_failures: Vec<String>,
    instruction_failures: Vec<String>,
    physics_failures: Vec<String>,
    distractors_moved: usize,
}

fn verdict(s: &Scenario, vocab: &Vocab, w: &World) -> Verdict {
    let kind = s.instruction.structure.kind;
    let mut failures = Vec::new();
    let mut goal_failures = Vec::new();
    let mut objects = Vec::new();
    for (k, (&i, g)) in s.query.iter().zip(&s.goals).enumerate() {
        let p = w.object_pose(i);
        let spec = &w.objects[i].spec;
        let pos_err = (p.translation.truncate() - g.translation.truncate()).length();
        let z_err = (p.translation.z - g.translation.z).abs();
        let yaw_err = yaw_error(yaw_of(&p), yaw_of(g), spec.symmetry);
        let tilt = object_tilt(&p, spec);
        let ok = if kind == StructureKind::Tower {
            pos_err < TOWER_POS_TOL && z_err < TOWER_Z_TOL
        } else {
            pos_err < POS_TOL
        } && yaw_err < YAW_TOL
            && tilt < TILT_TOL;
        if !ok {
            goal_failures.push(format!(
                "query object {k} ({}) off goal: pos {pos_err:.3} m, z \
                {z_err:.3} m, yaw {:.1} deg, tilt {:.1} deg",
                spec.class,
                yaw_err.to_degrees(),
                tilt.to_degrees()
            ));
        }
        objects.push(ObjectResult {
            object: i,
            class: spec.class.clone(),
            pos_err,
            z_err,
            yaw_err,
            tilt,
            ok,
        });
    }
    let placed: Vec<(&crate::sim::body::ObjectSpec, rapier3d::math::Pose)> = s
        .query
        .iter()
        .map(|&i| (&w.objects[i].spec, w.object_pose(i)))
        .collect();
    let instruction_failures =
        crate::task::criteria::instruction_failures(kind, &s.structured.structure, vocab, &placed);
    let mut distractors_moved = 0;
    for i in 0..w.objects.len() {
        let p = w.object_pose(i);
        let name = &w.objects[i].spec.class;
        let (v, av) = w.object_speed(i);
        if v > 0.02 || av > 0.2 {
            failures.push(format!("object {i} ({name}) not settled"));
        }
        if !over_table(p.translation.x, p.translation.y) || p.translation.z < -0.02 {
            failures.push(format!("object {i} ({name}) off the table"));
        }
        if object_tilt(&p, &w.objects[i].spec) > TILT_TOL {
            failures.push(format!(
                "object {i} ({name}) {}",
                if s.query.contains(&i) {
                    "tipped over"
                } else {
                    "knocked over"
                }
            ));
        }
        let pen = w.max_penetration(i);
        if pen > 0.005 {
            failures.push(format!(
                "object {i} ({name}) interpenetrates ({:.1} mm)",
                pen * 1000.0
            ));
        }
        if !s.query.contains(&i) && (p.translation - s.initial[i].translation).length() > MOVED_TOL
        {
            distractors_moved += 1;
        }
    }
    Verdict {
        objects,
        goal_failures,
        instruction_failures,
        physics_failures: failures,
        distractors_moved,
    }
}

/// Seed of episode `k` of an evaluation with seed `seed`.
pub fn episode_seed(seed: u64, k: u64) -> u64 {
    crate::rng::mix64(seed ^ crate::rng::mix64(k + 1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::firmware::planner::Oracle;

    fn oracle(s: &Scenario) -> Box<dyn Planner> {
        Box::new(Oracle::new(s))
    }

    #[test]
    fn oracle_succeeds_on_one_scene_of_every_structure_deterministically() {
        let v = Vocab::project();
        let cfg = Config {
            cam_width: 160,
            cam_height: 120,
            ..Default::default()
        };
        let cases = [
            (StructureKind::Circle, 13382970043324668455u64),
            (StructureKind::Line, 13382970043324668455),
            (StructureKind::Tower, 7104948020671887413),
            (StructureKind::Dinner, 13382970043324668455),
        ];
        for (kind, seed) in cases {
            let a = run_episode(kind, seed, &cfg, &v, &mut oracle, None);
            eprintln!(
                "{kind:?}: {:?} sim {:.1}s wall {:.2}s",
                a.failures, a.sim_time_s, a.wall_time_s
            );
            assert!(a.success, "{kind:?}: {:?}", a.failures);
            assert!(a.objects.iter().all(|o| o.ok) && a.selection_correct);
            // every move executed once, whatever the order
            let mut done = a.execution_order.clone();
            done.sort_unstable();
            let mut planned: Vec<usize> = a
                .plan
                .as_ref()
                .unwrap()
                .moves
                .iter()
                .map(|m| m.object)
                .collect();
            planned.sort_unstable();
            assert_eq!(done, planned);
            if kind == StructureKind::Tower {
                // bit-identical outcome for the same seed
                let b = run_episode(kind, seed, &cfg, &v, &mut oracle, None);
                assert_eq!(a.sim_time_s, b.sim_time_s);
                let ea: Vec<f32> = a.objects.iter().map(|o| o.pos_err).collect();
                let eb: Vec<f32> = b.objects.iter().map(|o| o.pos_err).collect();
                assert_eq!(ea, eb);
            }
        }
    }

    #[test]
    fn a_bottle_in_the_way_of_a_pick_is_moved_aside_first() {
        // seed 7012's circle episode 99 (novel objects): the hand, lowered onto a lying object,
        // knocked a bottle over until the host learnt to move the bottle out of the way
        let v = Vocab::project();
        let cfg = Config {
            band: crate::task::objects::DimBand::Test,
            ..Default::default()
        };
        let r = run_episode(
            StructureKind::Circle,
            18200738460533598801,
            &cfg,
            &v,
            &mut oracle,
            None,
        );
        assert!(!r.moved_aside.is_empty(), "{:?}", r.failures);
        assert!(
            r.moved_aside
                .iter()
                .all(|m| m.error.is_none()
                    && !r.plan.as_ref().unwrap().selection.contains(&m.object)),
            "{:?}",
            r.moved_aside
        );
        assert!(r.success, "{:?}", r.failures);
    }

    #[test]
    fn a_move_onto_an_object_still_in_place_waits_for_it() {
        // a plan that first puts query object a where query object b still stands, then b at
        // its goal: the host moves b first, and a lands upright where b stood
        struct Swap(Plan);
        impl Planner for Swap {
            fn name(&self) -> &str {
                "swap"
            }
            fn plan(&mut self, _: &Observation) -> Result<Plan, PlanError> {
                Ok(self.0.clone())
            }
        }
        let v = Vocab::project();
        let cfg = Config {
            cam_width: 160,
            cam_height: 120,
            ..Default::default()
        };
        let seed = 13382970043324668455u64;
        let s = crate::task::scene::generate_with(StructureKind::Line, seed, &v, false, cfg.band);
        let (a, b) = (s.query[0], s.query[1]);
        let pose = |p: &rapier3d::math::Pose| crate::firmware::planner::Target::Pose {
            x: p.translation.x,
            y: p.translation.y,
            z: p.translation.z,
            yaw: yaw_of(p),
        };
        let moves = vec![
            crate::firmware::planner::Move {
                object: a,
                target: pose(&s.initial[b]),
            },
            crate::firmware::planner::Move {
                object: b,
                target: pose(&s.goals[1]),
            },
        ];
        let plan = Plan {
            selection: vec![a, b],
            moves,
        };
        let r = run_episode(
            StructureKind::Line,
            seed,
            &cfg,
            &v,
            &mut |_: &Scenario| Box::new(Swap(plan.clone())) as Box<dyn Planner>,
            None,
        );
        assert_eq!(r.execution_order, vec![b, a], "{:?}", r.failures);
        let (oa, ob) = (&r.objects[0], &r.objects[1]);
        assert!(ob.pos_err < POS_TOL && ob.tilt < TILT_TOL, "{ob:?}");
        // a is judged against its own goal, which it was not sent to; it is upright
        assert!(oa.tilt < TILT_TOL, "{oa:?} {:?}", r.failures);
        assert!(
            !r.failures
                .iter()
                .any(|f| f.contains("tipped") || f.contains("knocked")),
            "{:?}",
            r.failures
        );
    }

    #[test]
    fn a_plan_with_an_unsafe_command_is_refused_before_the_arm_moves() {
        use crate::firmware::planner::{Move, PlanError, Target};
        struct Fixed(Plan);
        impl Planner for Fixed {
            fn name(&self) -> &str {
                "fixed"
            }
            fn plan(&mut self, _: &Observation) -> Result<Plan, PlanError> {
                Ok(self.0.clone())
            }
        }
        let v = Vocab::project();
        let cfg = Config {
            cam_width: 80,
            cam_height: 60,
            ..Default::default()
        };
        let seed = 13382970043324668455u64;
        let s = crate::task::scene::generate_with(StructureKind::Line, seed, &v, false, cfg.band);
        let goal = |k: usize| Target::Pose {
            x: s.goals[k].translation.x,
            y: s.goals[k].translation.y,
            z: s.goals[k].translation.z,
            yaw: yaw_of(&s.goals[k]),
        };
        let good = Move {
            object: s.query[0],
            target: goal(0),
        };
        let bad = [
            (
                Move {
                    object: 99,
                    target: goal(1),
                },
                "unknown object 99",
            ),
            (
                Move {
                    object: s.query[1],
                    target: Target::Pose {
                        x: f32::NAN,
                        y: 0.0,
                        z: 0.0,
                        yaw: 0.0,
                    },
                },
                "non-finite",
            ),
            (
                Move {
                    object: s.query[1],
                    target: Target::Pose {
                        x: 0.5,
                        y: 0.7,
                        z: 0.0,
                        yaw: 0.0,
                    },
                },
                "outside the table",
            ),
            (
                Move {
                    object: s.query[1],
                    target: Target::Pose {
                        x: 0.95,
                        y: 0.45,
                        z: 0.0,
                        yaw: 0.0,
                    },
                },
                "beyond the arm's reach",
            ),
            (
                Move {
                    object: s.query[1],
                    target: Target::Pose {
                        x: 0.5,
                        y: 0.0,
                        z: 0.9,
                        yaw: 0.0,
                    },
                },
                "height",
            ),
            (
                Move {
                    object: s.query[1],
                    target: Target::Motion {
                        from: [0.0; 3],
                        to: [f32::MAX, 0.0, 0.0],
                        yaw: 0.0,
                    },
                },
                "outside the table",
            ),
        ];
        for (mv, why) in bad {
            let plan = Plan {
                selection: s.query.clone(),
                moves: vec![good, mv],
            };
            let r = run_episode(
                StructureKind::Line,
                seed,
                &cfg,
                &v,
                &mut |_: &Scenario| Box::new(Fixed(plan.clone())) as Box<dyn Planner>,
                None,
            );
            assert!(
                !r.success && r.execution_order.is_empty(),
                "{why}: nothing moves, not even the good command"
            );
            assert_eq!(r.refused.len(), 1, "{why}");
            assert_eq!(r.refused[0].command, 1);
            assert!(
                r.refused[0].reason.contains(why),
                "{why}: {}",
                r.refused[0].reason
            );
            assert!(
                r.failures
                    .iter()
                    .any(|f| f.starts_with("command refused: move 1") && f.contains(why)),
                "{:?}",
                r.failures
            );
            assert_eq!(r.distractors_moved, 0);
        }
        // the same plan without the bad command is carried out
        assert!(check_move(&good, &s.initial).is_ok());
    }

    #[test]
    fn doing_nothing_fails_the_criteria() {
        struct Idle;
        impl Planner for Idle {
            fn name(&self) -> &str {
                "idle"
            }
            fn plan(&mut self, _: &Observation) -> Result<Plan, PlanError> {
                Ok(Plan {
                    selection: vec![],
                    moves: vec![],
                })
            }
        }
        let v = Vocab::project();
        let cfg = Config {
            cam_width: 80,
            cam_height: 60,
            ..Default::default()
        };
        let r = run_episode(
            StructureKind::Circle,
            1,
            &cfg,
            &v,
            &mut |_: &Scenario| Box::new(Idle) as Box<dyn Planner>,
            None,
        );
        assert!(!r.success && !r.selection_correct);
        assert!(r.objects.iter().all(|o| !o.ok));
    }
}
