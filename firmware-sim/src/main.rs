//! `firmware-sim`: demo and evaluation of the simulated robot.

use clap::{Parser, Subcommand, ValueEnum};
use firmware_sim::campaign::CampaignError;
use firmware_sim::eval::{
    episode_seed, run_episode, run_scenario, Config, Criteria, EpisodeResult,
};
use firmware_sim::firmware::link::{
    await_hello, Client, FaultSpec, Faulty, LinkError, LinkPlanner, LinkRecord, Loopback, Transport,
};
use firmware_sim::firmware::model_planner::{ModelBytes, RuntimeFirmware};
use firmware_sim::firmware::planner::{Oracle, Plan, PlanError, Planner, Target};
use firmware_sim::firmware::qemu::QemuFirmware;
use firmware_sim::firmware::FirmwareError;
use firmware_sim::sim::pictures::Pictures;
use firmware_sim::task::datagen::REFERENCE_TYPES;
use firmware_sim::task::objects::DimBand;
use firmware_sim::task::observation::Observation;
use firmware_sim::task::scene::{Scenario, StructureKind};
use firmware_sim::task::vocab::Vocab;
use firmware_sim::task::TaskError;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::rc::Rc;
use structformer_runtime::{Planning, Sampling};

#[derive(Parser)]
#[command(
    name = "firmware-sim",
    about = "Table-top Panda simulator driving the StructFormer firmware"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum PlannerArg {
    Oracle,
    Model,
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum StructureArg {
    Circle,
    Line,
    Tower,
    Dinner,
    All,
}

/// How `--planner model` runs (demo and eval).
#[derive(clap::Args)]
struct ModelArgs {
    /// Model file for `--planner model` (default: models/default.sfw).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Sample the pose generator with this dropout seed (default: deterministic decoding).
    #[arg(long)]
    sample_seed: Option<u64>,
    /// Best-of-B planning: score this many candidates with the runtime's critic (on the
    /// table, no interpenetration, supported, consistent with its structure: docs/critic.md),
    /// the deterministic plan and B - 1 dropout samples (seed: --sample-seed, default 0).
    /// The deterministic plan is carried out unless a sample is physically better. At most 64.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=64))]
    best_of: Option<u32>,
    /// Closed-loop placement: after each object is placed, observe the table again and
    /// decode the remaining objects' poses with the placed ones where they now are (the
    /// firmware's `Replan`: the decoder takes the placed poses as its history), so a tower
    /// stacks on the block that is really there. The original plans once (the default).
    #[arg(long)]
    closed_loop: bool,
    /// Where the model planner's firmware runs: `in-process` (the runtime in this process)
    /// or `qemu` (the Cortex-M firmware, firmware-sim/mcu, on qemu-system-arm's mps2-an500:
    /// every inference on the emulated microcontroller; needs qemu-system-arm and the
    /// firmware built, the error says how).
    #[arg(long, value_enum, default_value = "in-process")]
    firmware: FirmwareArg,
    /// Inject link faults between host and firmware, e.g.
    /// `flip=1e-4,drop=1e-4,lose=1e-3,dup=1e-3,trunc=1e-3,delay=1e-3,reset=0.05`: per byte
    /// bit flips and dropped bytes, per frame lost, duplicated, truncated and delayed frames,
    /// per request a firmware reset (in process only). Each episode's JSON gains a `link`
    /// record; docs/firmware.md has the protocol that survives them.
    #[arg(long)]
    link_faults: Option<String>,
    /// Seed of the injected faults (each episode draws its own stream from it and its seed).
    #[arg(long, default_value_t = 0)]
    fault_seed: u64,
}

#[derive(Subcommand)]
enum Cmd {
    /// One episode: prints the instruction, selection, poses and verdict; writes pictures.
    Demo(DemoArgs),
    /// Evaluation over many episodes with a JSON summary.
    Eval(EvalArgs),
    /// Joins the outputs of `--shard I/N` runs (every shard of one run, in any order) into
    /// exactly what the whole run writes: the --json files of `eval` (give --json), or the
    /// directories of `gen-data` (give --out).
    Merge(MergeArgs),
    /// Training data for StructFormer: safetensors shards of observed scenes, each labelled
    /// with the objects the instruction names and their goal poses in the structure's frame
    /// (format: firmware-sim/DATA.md).
    GenData(GenDataArgs),
    /// Selection and goal poses for your own segmented scene, printed as JSON: one PLY file
    /// per object (points in the table frame, metres) and a structured instruction.
    /// Format and output: docs/plan.md. Example:
    /// `plan scene/ --shape circle --size large --select color:blue`
    Plan(PlanArgs),
    /// Writes a simulated scene as one PLY file per object (what `plan` reads) and prints
    /// the `plan` command for its instruction: a sample of the format to start from.
    ExportScene(ExportSceneArgs),
    /// Prints the Panda URDF generated from the modified-DH parameters.
    Urdf,
    /// Parses an English instruction and prints its structured fields as one JSON object:
    /// {"shape", "radius", "position_x", "position_y", "rotation", "query",
    /// "anchor": {"class", "color", "material"}}, each a vocabulary token ("shape:circle",
    /// "height:greater", "material:MASK") or null where the sentence does not say.
    /// Exits with status 2 and a message if the sentence cannot be parsed.
    #[command(after_help = "What it understands (words, bins, defaults): \
            docs/instructions.md\n\nExamples:\n  firmware-sim parse \"put all the blue things in \
            a line on the left\"\n  firmware-sim parse \"stack the objects taller than the red \
            mug in the top right corner\"")]
    Parse(ParseArgs),
}

// The arguments of each subcommand, one struct each (its help is the doc comment of its
// variant of `Cmd`).
#[derive(clap::Args)]
struct DemoArgs {
    /// An English instruction (see `firmware-sim parse --help`): parsed, then carried out in
    /// a scene built for it (seeded by --seed); the defaults for what it leaves open are
    /// printed. E.g. "put all the blue things in a line on the left".
    #[arg(long)]
    instruction: Option<String>,
    /// Scene seed (the `seed` of an episode in an eval JSON reproduces that episode).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Structure (default: the instruction's, else chosen by the seed).
    #[arg(long, value_enum)]
    structure: Option<StructureArg>,
    /// Directory for the pictures: plan.png (the plan over the scene before execution),
    /// result.png (after, with the verdict), summary.png (both) and execution.gif.
    #[arg(long, default_value = "demo_out")]
    out: PathBuf,
    /// Skip the animated GIF of the arm (rendering its frames adds a few seconds).
    #[arg(long)]
    no_gif: bool,
    /// `model` (structformer-runtime behind the firmware link; the shipped
    /// models/default.sfw unless --model is given) or `oracle` (the generator's goals).
    #[arg(long, value_enum, default_value = "model")]
    planner: PlannerArg,
    #[command(flatten)]
    fw: ModelArgs,
    /// Placement criteria deciding success: `goal` (each object at the generator's goal;
    /// default for the oracle) or `instruction` (the instructed structure to the resolution
    /// of its tokens; default for the model). Both are always reported.
    #[arg(long, value_enum)]
    criteria: Option<CriteriaArg>,
    /// Object dimensions: `any` (full ranges), `train` (the 80% training bands) or
    /// `test` (the held-out 20%: the novel objects of gen-data's test split).
    #[arg(long, value_enum, default_value = "any")]
    objects: BandArg,
}

#[derive(clap::Args)]
struct EvalArgs {
    #[arg(long, value_enum)]
    planner: PlannerArg,
    #[command(flatten)]
    fw: ModelArgs,
    #[arg(long, value_enum, default_value = "all")]
    structure: StructureArg,
    #[arg(long, default_value_t = 20)]
    episodes: u64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long)]
    json: Option<PathBuf>,
    /// Placement criteria deciding success (see `demo --help`).
    #[arg(long, value_enum)]
    criteria: Option<CriteriaArg>,
    /// Object dimensions: `any` (full ranges), `train` (the 80% training bands) or
    /// `test` (the held-out 20%: the novel objects of gen-data's test split).
    #[arg(long, value_enum, default_value = "any")]
    objects: BandArg,
    /// Map comparators to `type:MASK` as the original tokenizer does.
    #[arg(long)]
    original_comparators: bool,
    /// Evaluate one English instruction: every episode builds a scene for it (as
    /// `demo --instruction` does) from the episode's seed; --structure is then ignored.
    #[arg(long)]
    instruction: Option<String>,
    /// Run only these episodes (0-based indices below --episodes, comma-separated) of
    /// each structure, with the scenes and observations they have in the whole run: to
    /// re-run chosen episodes of an earlier evaluation in another mode.
    #[arg(long, value_delimiter = ',')]
    only: Vec<u64>,
    /// With --best-of: plan every episode without carrying it out, and print per
    /// structure the episodes where the critic chose a sample over the deterministic
    /// plan, as an --only list. The others execute the deterministic plan, so they equal
    /// the B = 1 run's episodes (`scripts/compare_evals.py` checks this on full runs).
    #[arg(long)]
    choices: bool,
    /// Episodes run at once, each on its own thread with its own planner (default: every
    /// core). The JSON is the same whatever the number, wall-clock times aside.
    #[arg(long)]
    jobs: Option<usize>,
    /// Run only slice I of N (0-based, e.g. 0/4) of the episodes, to spread one evaluation
    /// over machines; `merge` joins the N --json outputs into the whole run's JSON.
    #[arg(long)]
    shard: Option<firmware_sim::shard::Shard>,
}

#[derive(clap::Args)]
struct MergeArgs {
    /// The shards' JSON files (eval) or directories (gen-data).
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Where to write the merged evaluation JSON.
    #[arg(long, required_unless_present = "out", conflicts_with = "out")]
    json: Option<PathBuf>,
    /// Where to write the merged data set (must be empty or absent unless --force).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Overwrite the data set files of a non-empty --out.
    #[arg(long)]
    force: bool,
}

#[derive(clap::Args)]
struct GenDataArgs {
    #[arg(long, value_enum)]
    structure: StructureArg,
    /// Total scenes over all splits (and structures: `all` takes them round-robin).
    #[arg(long)]
    scenes: usize,
    #[arg(long)]
    seed: u64,
    /// Output directory (must be empty or absent unless --force).
    #[arg(long)]
    out: PathBuf,
    /// Points per object cloud.
    #[arg(long, default_value_t = 512)]
    num_pts: usize,
    /// Share of the scenes in the validation split (objects from the training dimension band).
    #[arg(long, default_value_t = 0.1)]
    val_frac: f64,
    /// Share of the scenes in the test split (novel objects: the upper 20% of every dimension
    /// range).
    #[arg(long, default_value_t = 0.1)]
    test_frac: f64,
    /// Scenes per shard file.
    #[arg(long, default_value_t = 256)]
    shard_size: usize,
    /// Worker threads (default: every core; the output does not depend on it).
    #[arg(long, default_value_t = firmware_sim::campaign::default_jobs())]
    jobs: usize,
    /// Overwrite the dataset files (manifest, vocabulary, split directories) of a non-empty --out.
    #[arg(long)]
    force: bool,
    /// Keep only scenes of these reference types (comma-separated); default all. Extra data
    /// for a weak type, e.g. `--structure circle --reference direct_class,same_class`.
    #[arg(
        long,
        value_delimiter = ',',
        value_parser = clap::builder::PossibleValuesParser::new(REFERENCE_TYPES)
    )]
    reference: Vec<String>,
    /// Write only slice I of N (0-based, e.g. 0/4) of the data set's files, to spread one
    /// data set over machines; `merge --out` joins the N directories into the whole one.
    #[arg(long)]
    shard: Option<firmware_sim::shard::Shard>,
}

#[derive(clap::Args)]
struct PlanArgs {
    /// A directory of .ply files (read in file-name order) or the object files themselves.
    #[arg(required = true)]
    scene: Vec<PathBuf>,
    /// The instruction in English (as `parse` reads it), instead of the flags below, e.g.
    /// "put the blue objects in a large circle on the left".
    #[arg(long, conflicts_with_all = ["shape", "size", "x", "y", "facing", "select", "anchor"])]
    instruction: Option<String>,
    /// circle, line, tower or dinner (the table setting).
    #[arg(long, required_unless_present = "instruction")]
    shape: Option<String>,
    /// small, medium or large (circles and lines; default medium).
    #[arg(long)]
    size: Option<String>,
    /// Where along x, away from the robot: bottom, middle or top (default middle).
    #[arg(long)]
    x: Option<String>,
    /// Where along y: right, center or left (default center).
    #[arg(long)]
    y: Option<String>,
    /// north, east, south or west (default north).
    #[arg(long)]
    facing: Option<String>,
    /// The objects to move: color:blue, material:metal, class:Mug; same:color,
    /// same:material, same:class; height:greater|less|equal, volume:greater|less|equal.
    #[arg(long, required_unless_present = "instruction")]
    select: Option<String>,
    /// The anchor of same: and comparisons, by any of class, color, material
    /// (comma-separated, e.g. class:Mug,color:red).
    #[arg(long, value_delimiter = ',')]
    anchor: Vec<String>,
    /// Model file (default: models/default.sfw).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Seed of the resampling of each cloud to the model's point count.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(clap::Args)]
struct ExportSceneArgs {
    /// Scene seed (as `demo --seed`; the structure follows from it unless --structure).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, value_enum)]
    structure: Option<StructureArg>,
    /// Output directory (created).
    #[arg(long)]
    out: PathBuf,
    /// Points per object (the shipped model takes 512; other counts are resampled).
    #[arg(long, default_value_t = 512)]
    num_pts: usize,
}

#[derive(clap::Args)]
struct ParseArgs {
    /// The instruction (quote it).
    text: String,
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum FirmwareArg {
    InProcess,
    Qemu,
}

#[derive(Clone, Copy, ValueEnum)]
enum CriteriaArg {
    Goal,
    Instruction,
}

#[derive(Clone, Copy, ValueEnum)]
enum BandArg {
    Any,
    Train,
    Test,
}

fn band_of(b: BandArg) -> DimBand {
    match b {
        BandArg::Any => DimBand::Any,
        BandArg::Train => DimBand::Train,
        BandArg::Test => DimBand::Test,
    }
}

fn criteria_for(arg: Option<CriteriaArg>, planner: PlannerArg) -> Criteria {
    match (arg, planner) {
        (Some(CriteriaArg::Goal), _) | (None, PlannerArg::Oracle) => Criteria::Goal,
        (Some(CriteriaArg::Instruction), _) | (None, PlannerArg::Model) => Criteria::Instruction,
    }
}

type PlannerFactory = Box<dyn FnMut(&Scenario) -> Box<dyn Planner>>;

/// Where `--planner model` looks for a model when `--model` is not given.
const DEFAULT_MODEL: &str = "models/default.sfw";

/// One firmware (one model buffer, one arena) serving every episode of a run.
struct SharedPlanner<T: Transport>(Rc<RefCell<LinkPlanner<T>>>);

impl<T: Transport> Planner for SharedPlanner<T> {
    fn name(&self) -> &str {
        "model"
    }
    fn plan(&mut self, obs: &Observation) -> Result<Plan, PlanError> {
        self.0.borrow_mut().plan(obs)
    }
    fn last_scores(&self) -> Option<(u32, Vec<[f32; 5]>)> {
        self.0.borrow().last_scores()
    }
    fn link_record(&self) -> Option<LinkRecord> {
        self.0.borrow().link_record()
    }
    fn replan(
        &mut self,
        obs: &Observation,
        placed: &[(usize, rapier3d::math::Pose)],
    ) -> Option<Result<Plan, PlanError>> {
        self.0.borrow_mut().replan(obs, placed)
    }
}

/// What a subcommand fails on before or while it runs (printed as `error: ...`).
#[derive(Debug)]
enum CliError {
    /// No `--model` and no `models/default.sfw` here or beside the sources.
    NoModel,
    /// An option only the model planner takes (`--link-faults`, `--firmware qemu`) with
    /// another planner.
    ModelPlannerOnly(&'static str),
    /// The model file, the firmware image, QEMU or a `--link-faults` specification.
    Firmware {
        path: Option<PathBuf>,
        source: FirmwareError,
    },
    /// The firmware's announcement on the link.
    Link(LinkError),
    /// An episode's scene for the instruction could not be built.
    Episode { k: u64, source: TaskError },
    /// A worker of `--jobs N` could not be made or an episode failed.
    Campaign(CampaignError),
}

impl std::fmt::Display for CliError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CliError::NoModel => write!(
                f,
                "no --model given and no {DEFAULT_MODEL} (run from the repository, or pass the \
                 file). For a plumbing test (randomised 2-layer golden networks, expect ~0% \
                 success), convert the golden checkpoints and pass the file: `cargo run \
                 --release -p weights-tool -- convert tests/golden/selection tests/golden/pose \
                 -o target/golden.sfw` then `--planner model --model target/golden.sfw`"
            ),
            CliError::ModelPlannerOnly(what) => {
                write!(f, "{what}: use it with --planner model")
            }
            CliError::Firmware {
                path: Some(p),
                source,
            } => write!(f, "{}: {source}", p.display()),
            CliError::Firmware { path: None, source } => write!(f, "{source}"),
            CliError::Link(e) => write!(f, "firmware link: {e}"),
            CliError::Episode { k, source } => write!(f, "episode {k}: {source}"),
            CliError::Campaign(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for CliError {}

impl From<FirmwareError> for CliError {
    fn from(source: FirmwareError) -> Self {
        CliError::Firmware { path: None, source }
    }
}

fn model_path(model: &Option<PathBuf>) -> Result<PathBuf, CliError> {
    if let Some(p) = model {
        return Ok(p.clone());
    }
    let candidates = [
        PathBuf::from(DEFAULT_MODEL),
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join(DEFAULT_MODEL),
    ];
    candidates
        .into_iter()
        .find(|p| p.is_file())
        .ok_or(CliError::NoModel)
}

/// How the model planner plans, from `--best-of` and `--sample-seed`.
fn planning_of(args: &ModelArgs) -> Planning {
    match (args.best_of, args.sample_seed) {
        (Some(samples), seed) => Planning::Best {
            seed: seed.unwrap_or(0),
            samples,
        },
        (None, Some(seed)) => Planning::One(Sampling::Sampled { seed }),
        (None, None) => Planning::One(Sampling::Deterministic),
    }
}

/// The planner factory and the points per cloud it wants (the model's `num_pts`).
fn make_planner(
    kind: PlannerArg,
    fw_args: &ModelArgs,
) -> Result<(PlannerFactory, usize), CliError> {
    let ModelArgs {
        model,
        firmware,
        link_faults,
        fault_seed,
        ..
    } = fw_args;
    let firmware = *firmware;
    let faults = link_faults.as_deref().map(FaultSpec::parse).transpose()?;
    if faults.is_some() && kind != PlannerArg::Model {
        return Err(CliError::ModelPlannerOnly(
            "--link-faults acts on the model planner's firmware link",
        ));
    }
    let fault_seed = *fault_seed;
    let planning = planning_of(fw_args);
    if firmware == FirmwareArg::Qemu && kind != PlannerArg::Model {
        return Err(CliError::ModelPlannerOnly(
            "--firmware qemu runs the model planner's firmware",
        ));
    }
    match kind {
        PlannerArg::Oracle => Ok((
            Box::new(|s: &Scenario| Box::new(Oracle::new(s)) as Box<dyn Planner>),
            Config::default().num_pts,
        )),
        PlannerArg::Model => {
            let path = model_path(model)?;
            let bytes = ModelBytes::read(&path)?;
            let fw = RuntimeFirmware::new(bytes.clone())
                .map_err(|source| CliError::Firmware {
                    path: Some(path.clone()),
                    source,
                })?
                .with_planning(planning);
            let how = match planning {
                Planning::One(Sampling::Deterministic) => "deterministic".to_string(),
                Planning::One(Sampling::Sampled { seed }) => format!("sampled, seed {seed}"),
                Planning::Best { seed, samples } => format!(
                    "best of {samples} by the critic: the \
                    deterministic plan and {} samples, seed {seed}",
                    samples - 1
                ),
            };
            // said once, though `eval --jobs` makes one planner per thread
            static SAID: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
            if !SAID.swap(true, std::sync::atomic::Ordering::Relaxed) {
                println!(
                    "model planner: {} (arena {} bytes, {how})",
                    path.display(),
                    fw.arena_bytes()
                );
            }
            let num_pts = fw.num_pts();
            let model_crc = structformer_runtime::crc32::crc32(bytes.as_bytes());
            let mut transport: Box<dyn Transport> = if firmware == FirmwareArg::Qemu {
                let elf = firmware_sim::firmware::qemu::firmware_elf();
                let board = QemuFirmware::boot(&elf, bytes.as_bytes(), planning)?;
                println!(
                    "firmware: {} on {} (mps2-an500, Cortex-M7)",
                    elf.display(),
                    firmware_sim::firmware::qemu::QEMU
                );
                Box::new(board)
            } else {
                Box::new(Loopback::new(fw))
            };
            // the host connects (reads the firmware's announcement) before faults start
            let boot = std::time::Duration::from_secs(if firmware == FirmwareArg::Qemu {
                120
            } else {
                5
            });
            let hello =
                await_hello(&mut transport, boot, Some(model_crc)).map_err(CliError::Link)?;
            let transport = match faults {
                Some(spec) => {
                    println!("link faults: {spec:?}, seed {fault_seed}");
                    Box::new(Faulty::new(transport, spec, fault_seed)) as Box<dyn Transport>
                }
                None => transport,
            };
            let mut planner = LinkPlanner::with_client(Client::connected(transport, hello));
            planner.client.expect_model_crc = Some(model_crc);
            if firmware == FirmwareArg::Qemu {
                // the emulated board answers a frame in well under a millisecond of its time;
                // a run of the default model takes about 5 s of wall time
                planner.client.frame_timeout = std::time::Duration::from_millis(250);
                planner.client.run_timeout = std::time::Duration::from_secs(120);
            }
            let shared = Rc::new(RefCell::new(planner));
            Ok((
                Box::new(move |s: &Scenario| {
                    // each episode's faults from the fault seed and its own seed
                    shared.borrow_mut().client.begin_episode(s.seed);
                    Box::new(SharedPlanner(shared.clone())) as Box<dyn Planner>
                }),
                num_pts,
            ))
        }
    }
}

/// The scene for a typed instruction: parses it, applies and prints the defaults for what it
/// leaves open (`forced`: `--structure`, the shape when the sentence names none).
fn instructed_scenario(
    text: &str,
    forced: Option<StructureKind>,
    seed: u64,
    cfg: &Config,
    vocab: &Vocab,
) -> Result<Scenario, Box<dyn std::error::Error>> {
    use structformer_runtime::language::{parse, Shape};
    let mut p = parse(text).map_err(|e| format!("cannot parse the instruction: {e}"))?;
    println!(
        "parsed: {}",
        firmware_sim::task::instruction_json::to_json(&p)
    );
    if let Some(k) = forced {
        let shape = [Shape::Circle, Shape::Line, Shape::Tower, Shape::Dinner][k as usize];
        match p.shape {
            Some(s) if s != shape => {
                return Err(format!(
                    "--structure {} contradicts the instruction's {}",
                    k.name(),
                    s.describe()
                )
                .into())
            }
            Some(_) => {}
            None => {
                println!("default applied: shape = {} (--structure)", shape.token());
                p.shape = Some(shape);
            }
        }
    }
    let built = firmware_sim::task::instructed_scene::build(
        &p,
        text,
        seed,
        vocab,
        cfg.original_comparators,
        cfg.band,
    )?;
    for d in &built.defaults {
        println!("default applied: {} = {} ({})", d.field, d.token, d.why);
    }
    let s = built.scenario;
    let anchor = s.anchor.map(|a| &s.objects[a]);
    println!(
        "as the simulator words it: {}",
        firmware_sim::task::scene::render(&s.instruction, anchor, vocab)
    );
    Ok(s)
}

fn print_result(r: &EpisodeResult, criteria: Criteria) {
    println!("instruction: {}", r.instruction);
    println!("structure tokens: {:?}", r.structure_tokens);
    println!("selection tokens: {:?}", r.selection_tokens);
    if let Some(p) = &r.plan {
        println!("selection: {:?}", p.selection);
        for m in &p.moves {
            match m.target {
                Target::Pose { x, y, z, yaw } => println!(
                    "  object {} -> frame at x {x:.3} y \
                    {y:.3} z {z:.3}, yaw {yaw:.3}",
                    m.object
                ),
                Target::Motion { from, to, yaw } => println!(
                    "  object {} -> centroid ({:.3}, {:.3}, {:.3}) to ({:.3}, {:.3}, {:.3}), turn \
                        {:.3} rad",
                    m.object, from[0], from[1], from[2], to[0], to[1], to[2], yaw
                ),
            }
        }
        let decoded: Vec<usize> = p.moves.iter().map(|m| m.object).collect();
        if decoded != r.execution_order {
            println!(
                "executed in the order {:?} (a place was still occupied)",
                r.execution_order
            );
        }
        for (i, d) in &r.place_shifts {
            println!(
                "  place of object {i} shifted by ({:.3}, {:.3}) m, clear of an object \
                already there",
                d[0], d[1]
            );
        }
        for m in &r.moved_aside {
            let how = m
                .error
                .as_deref()
                .map_or("".to_string(), |e| format!(" (failed: {e})"));
            println!(
                "  object {} moved by ({:.3}, {:.3}) m out of the way of the pick of object \
                {}{how}",
                m.object, m.offset[0], m.offset[1], m.before
            );
        }
    }
    if !r.objects.is_empty() {
        // a measurement against the scene generator's own goals: the verdict's test only under
        // goal criteria, so worded apart from it
        let judges = match criteria {
            Criteria::Goal => "what the goal criteria judge",
            Criteria::Instruction => {
                "one of the arrangements the instruction allows, for \
                reference; the verdict uses the instruction criteria"
            }
        };
        println!(
            "where each object ended up, against the pose the scene generator chose for it \
            ({judges}):"
        );
    }
    for o in &r.objects {
        println!(
            "  object {} ({}): {:.3} m from that goal in the plane, {:.3} m in height, yaw {:.1} \
                deg off, tilt {:.1} deg: {}",
            o.object,
            o.class,
            o.pos_err,
            o.z_err,
            o.yaw_err.to_degrees(),
            o.tilt.to_degrees(),
            if o.ok {
                "within the goal tolerances"
            } else {
                "outside the goal tolerances"
            }
        );
    }
    println!("distractors moved: {}", r.distractors_moved);
    println!(
        "selection right: {}; structure built (instruction criteria): {}{}; goals reached: {}; \
            physically valid: {}",
        r.selection_correct,
        r.structure_built,
        if r.instruction_failures.is_empty() {
            String::new()
        } else {
            format!(" ({})", r.instruction_failures.join("; "))
        },
        r.goals_reached,
        r.physically_valid
    );
    for c in &r.refused {
        println!(
            "refused: move {} of object {}: {}",
            c.command, c.object, c.reason
        );
    }
    if let Some(l) = &r.link {
        let i = &l.injected;
        println!(
            "link: injected {} (flip {}, drop {}, lose {}, dup {}, trunc {}, delay {}, reset {}); \
                {} frames rejected, {} retries, {} resets; {} commands executed",
            i.total(),
            i.flip,
            i.drop,
            i.lose,
            i.dup,
            i.trunc,
            i.delay,
            i.reset,
            l.frames_rejected,
            l.retries,
            l.resets,
            l.commands_executed
        );
    }
    let decided = match criteria {
        Criteria::Instruction => {
            "instruction criteria: the right objects selected, the \
            instructed structure built to the resolution of its tokens, physically valid"
        }
        Criteria::Goal => {
            "goal criteria: the right objects selected, each within the tolerances \
            of the generator's goal, physically valid"
        }
    };
    println!(
        "verdict ({decided}): {}",
        if r.success {
            "SUCCESS".to_string()
        } else {
            format!("FAILURE: {}", r.failures.join("; "))
        }
    );
    println!(
        "time: simulated {:.1} s, wall {:.2} s",
        r.sim_time_s, r.wall_time_s
    );
}

/// Parses the command line and runs the subcommand.
fn main() -> ExitCode {
    // RUST_LOG=firmware_sim=debug for the arm's grasp traces
    env_logger::init();
    let cli = Cli::parse();
    let vocab = Vocab::project();
    match cli.cmd {
        Cmd::Demo(args) => demo(args, &vocab),
        Cmd::Eval(args) => eval(args, &vocab),
        Cmd::Merge(args) => merge(args),
        Cmd::GenData(args) => gen_data(args, &vocab),
        Cmd::Plan(args) => plan(args, &vocab),
        Cmd::ExportScene(args) => export_scene(args, &vocab),
        Cmd::Urdf => urdf(),
        Cmd::Parse(args) => parse(args),
    }
}

/// Prints `error: {e}` and gives exit status 2 (an argument, file or input refused).
fn usage_error(e: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {e}");
    ExitCode::from(2)
}

/// `demo`: one episode, its account printed and its pictures written.
fn demo(args: DemoArgs, vocab: &Vocab) -> ExitCode {
    let DemoArgs {
        instruction,
        seed,
        structure,
        out,
        no_gif,
        planner,
        fw,
        criteria,
        objects,
    } = args;
    let (mut mk, num_pts) = match make_planner(planner, &fw) {
        Ok(m) => m,
        Err(e) => return usage_error(e),
    };
    let forced = match structure {
        Some(StructureArg::Circle) => Some(StructureKind::Circle),
        Some(StructureArg::Line) => Some(StructureKind::Line),
        Some(StructureArg::Tower) => Some(StructureKind::Tower),
        Some(StructureArg::Dinner) => Some(StructureKind::Dinner),
        _ => None,
    };
    let mut pics = Pictures {
        animate: !no_gif,
        ..Default::default()
    };
    let cfg = Config {
        num_pts,
        criteria: criteria_for(criteria, planner),
        band: band_of(objects),
        closed_loop: fw.closed_loop,
        ..Default::default()
    };
    let r = match &instruction {
        Some(t) => match instructed_scenario(t, forced, seed, &cfg, vocab) {
            Ok(sc) => run_scenario(
                &sc,
                std::time::Instant::now(),
                &cfg,
                vocab,
                &mut *mk,
                Some(&mut pics),
            ),
            Err(e) => return usage_error(e),
        },
        None => {
            let kind = forced.unwrap_or(StructureKind::ALL[(seed % 4) as usize]);
            run_episode(kind, seed, &cfg, vocab, &mut *mk, Some(&mut pics))
        }
    };
    print_result(&r, cfg.criteria);
    let tokens = format!("tokens: {}", r.selection_tokens.join(" "));
    let captions = firmware_sim::sim::pictures::Captions {
        instruction: &r.instruction,
        tokens: &tokens,
        success: r.success,
        reasons: &r.failures,
    };
    match firmware_sim::sim::pictures::write_all(&out, &pics, &captions) {
        Ok(paths) => println!(
            "pictures: {}",
            paths
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    }
    // a structure not built is a result, not an error: the verdict above says which
    ExitCode::SUCCESS
}

/// `eval`: many episodes (or, with --choices, only their plans), a summary per structure
/// and the JSON document.
fn eval(args: EvalArgs, vocab: &Vocab) -> ExitCode {
    let EvalArgs {
        planner,
        fw,
        structure,
        episodes,
        seed,
        json,
        criteria,
        objects,
        original_comparators,
        instruction,
        only,
        choices,
        jobs,
        shard,
    } = args;
    let parsed = match instruction
        .as_deref()
        .map(structformer_runtime::language::parse)
        .transpose()
    {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: cannot parse the instruction: {e}");
            return ExitCode::from(2);
        }
    };
    let (mut mk, num_pts) = match make_planner(planner, &fw) {
        Ok(m) => m,
        Err(e) => return usage_error(e),
    };
    let kinds: Vec<StructureKind> = match structure {
        _ if parsed.is_some() => vec![StructureKind::Circle], // one run of instructed episodes
        StructureArg::All => StructureKind::ALL.to_vec(),
        StructureArg::Circle => vec![StructureKind::Circle],
        StructureArg::Line => vec![StructureKind::Line],
        StructureArg::Tower => vec![StructureKind::Tower],
        StructureArg::Dinner => vec![StructureKind::Dinner],
    };
    let cfg = Config {
        num_pts,
        criteria: criteria_for(criteria, planner),
        band: band_of(objects),
        original_comparators,
        closed_loop: fw.closed_loop,
        ..Default::default()
    };
    if let Some(k) = only.iter().find(|&&k| k >= episodes) {
        eprintln!("error: --only {k}: episodes are 0..{episodes}");
        return ExitCode::from(2);
    }
    let chosen: Vec<u64> = (0..episodes)
        .filter(|k| only.is_empty() || only.contains(k))
        .collect();
    if choices {
        if planner != PlannerArg::Model || fw.best_of.is_none() || parsed.is_some() {
            eprintln!(
                "error: --choices needs --planner model and --best-of, without --instruction"
            );
            return ExitCode::from(2);
        }
        list_choices(&kinds, &chosen, seed, &cfg, vocab, &mut mk);
        return ExitCode::SUCCESS;
    }
    // every episode of the run in order, then this shard's slice of them
    let items: Vec<(StructureKind, u64)> = kinds
        .iter()
        .flat_map(|&kind| chosen.iter().map(move |&k| (kind, k)))
        .collect();
    let slice = shard.map_or(0..items.len(), |s| s.range(items.len()));
    let jobs = jobs
        .unwrap_or_else(firmware_sim::campaign::default_jobs)
        .max(1);
    // one emulated board serves the run: episodes go to it one at a time
    let jobs = if fw.firmware == FirmwareArg::Qemu {
        1
    } else {
        jobs
    };
    let run = EpisodeRun {
        items: &items[slice.clone()],
        instructed: parsed.as_ref().zip(instruction.as_deref()),
        seed,
        cfg: &cfg,
        vocab,
    };
    let results = match run.run(jobs, mk, || make_planner(planner, &fw).map(|m| m.0)) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let kinds: Vec<StructureKind> = if parsed.is_some() {
        results
            .first()
            .and_then(|r| StructureKind::parse(&r.structure))
            .into_iter()
            .collect()
    } else {
        kinds
    };
    print_eval_table(&kinds, &results);
    let header = eval_header(planner, &fw, instruction.as_deref(), seed, &cfg);
    // an instructed run's one structure is its episodes' (None: found from them)
    let names: Vec<&str> = kinds.iter().map(|k| k.name()).collect();
    let structures = parsed.is_none().then_some(names.as_slice());
    let episodes_json: Vec<serde_json::Value> = results
        .iter()
        .map(|r| serde_json::to_value(r).expect("json"))
        .collect();
    let total_ok = results.iter().filter(|r| r.success).count();
    let mut summary = firmware_sim::campaign::summary(&header, structures, episodes_json);
    if let Some(s) = shard {
        summary[firmware_sim::campaign::SHARD_KEY] =
            firmware_sim::campaign::shard_record(s, structures, items.len());
        println!(
            "shard {s}: episodes {}..{} of the run's {}",
            slice.start,
            slice.end,
            items.len()
        );
    }
    println!(
        "overall: {total_ok}/{} ({:.1}%)",
        results.len(),
        100.0 * summary["success_rate"].as_f64().unwrap_or(0.0)
    );
    if let Some(p) = json {
        if let Err(e) = std::fs::write(&p, serde_json::to_string_pretty(&summary).expect("json")) {
            eprintln!("cannot write {}: {e}", p.display());
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}

/// `eval --choices`: per structure, the episodes whose best-of plan chose a sample over the
/// deterministic candidate, as an `--only` list.
fn list_choices(
    kinds: &[StructureKind],
    chosen: &[u64],
    seed: u64,
    cfg: &Config,
    vocab: &Vocab,
    mk: &mut PlannerFactory,
) {
    for &kind in kinds {
        let switched: Vec<String> = chosen
            .iter()
            .filter(|&&k| {
                match firmware_sim::eval::plan_choice(
                    kind,
                    episode_seed(seed, k),
                    cfg,
                    vocab,
                    &mut **mk,
                ) {
                    Ok(choice) => choice.is_some_and(|c| c != 0),
                    // listed, so that it is run: a failed plan is not the
                    // deterministic run's episode
                    Err(e) => {
                        eprintln!("{} episode {k}: planner: {e}", kind.name());
                        true
                    }
                }
            })
            .map(|k| k.to_string())
            .collect();
        println!(
            "{}: {} of {} episodes chose a sample: --only {}",
            kind.name(),
            switched.len(),
            chosen.len(),
            switched.join(",")
        );
    }
}

/// The episodes an `eval` runs (this shard's slice), and what each is built from.
struct EpisodeRun<'a> {
    items: &'a [(StructureKind, u64)],
    /// `--instruction`: every episode a scene built for it.
    instructed: Option<(
        &'a structformer_runtime::language::ParsedInstruction,
        &'a str,
    )>,
    seed: u64,
    cfg: &'a Config,
    vocab: &'a Vocab,
}

impl EpisodeRun<'_> {
    /// Every episode in order, on `jobs` threads (each with its own planner from `factory`;
    /// one thread keeps `mk`), under a progress bar.
    fn run(
        &self,
        jobs: usize,
        mut mk: PlannerFactory,
        factory: impl Fn() -> Result<PlannerFactory, CliError> + Sync,
    ) -> Result<Vec<EpisodeResult>, CliError> {
        let bar = ProgressBar::new(self.items.len() as u64);
        bar.set_style(
            ProgressStyle::with_template(
                "{bar:40} {pos}/{len} {msg} [{elapsed_precise} < {eta_precise}]",
            )
            .unwrap(),
        );
        let episode = |mk: &mut PlannerFactory, i: usize| -> Result<EpisodeResult, CliError> {
            let (kind, k) = self.items[i];
            let r = self.one(kind, k, mk)?;
            bar.set_message(format!(
                "{} {}",
                kind.name(),
                if r.success { "ok" } else { "fail" }
            ));
            bar.inc(1);
            Ok(r)
        };
        let ran = if jobs == 1 {
            (0..self.items.len()).map(|i| episode(&mut mk, i)).collect()
        } else {
            drop(mk);
            firmware_sim::campaign::run_ordered(jobs, self.items.len(), factory, episode)
                .map_err(CliError::Campaign)
        };
        match &ran {
            Ok(_) => bar.finish(),
            Err(_) => bar.finish_and_clear(),
        }
        ran
    }

    /// Episode `k` of structure `kind` (or of the instruction).
    fn one(
        &self,
        kind: StructureKind,
        k: u64,
        mk: &mut PlannerFactory,
    ) -> Result<EpisodeResult, CliError> {
        let seed = episode_seed(self.seed, k);
        Ok(match self.instructed {
            Some((p, text)) => {
                let b = firmware_sim::task::instructed_scene::build(
                    p,
                    text,
                    seed,
                    self.vocab,
                    self.cfg.original_comparators,
                    self.cfg.band,
                )
                .map_err(|source| CliError::Episode { k, source })?;
                run_scenario(
                    &b.scenario,
                    std::time::Instant::now(),
                    self.cfg,
                    self.vocab,
                    &mut **mk,
                    None,
                )
            }
            None => run_episode(kind, seed, self.cfg, self.vocab, &mut **mk, None),
        })
    }
}

/// One line per structure: successes and what each criterion counted, the mean plan time and,
/// closed loop, the replans.
fn print_eval_table(kinds: &[StructureKind], results: &[EpisodeResult]) {
    for &kind in kinds {
        let rs: Vec<&EpisodeResult> = results
            .iter()
            .filter(|r| r.structure == kind.name())
            .collect();
        let n = rs.len();
        let ok = rs.iter().filter(|r| r.success).count();
        let count = |f: fn(&EpisodeResult) -> bool| rs.iter().filter(|r| f(r)).count();
        println!(
            "{:>7}: {ok}/{n} ({:.1}%)   selection right {}, structure built {}, goals reached {}, \
                physically valid {}; plan {:.1} ms per call",
            kind.name(),
            100.0 * ok as f64 / n.max(1) as f64,
            count(|r| r.selection_correct),
            count(|r| r.structure_built),
            count(|r| r.goals_reached),
            count(|r| r.physically_valid),
            1e3 * rs.iter().map(|r| r.plan_time_s).sum::<f64>() / n.max(1) as f64
        );
        let replans: Vec<f64> = rs
            .iter()
            .flat_map(|r| r.replan_times_s.iter().copied())
            .collect();
        if !replans.is_empty() {
            println!(
                "{:>7}  closed loop: {} replans, {:.1} ms each",
                "",
                replans.len(),
                1e3 * replans.iter().sum::<f64>() / replans.len() as f64
            );
        }
    }
}

/// The eval JSON's header: how the run was planned and judged.
fn eval_header(
    planner: PlannerArg,
    fw: &ModelArgs,
    instruction: Option<&str>,
    seed: u64,
    cfg: &Config,
) -> serde_json::Map<String, serde_json::Value> {
    let header = json!({
        "planner": match planner { PlannerArg::Oracle => "oracle", PlannerArg::Model => "model" },
        "planning": (planner == PlannerArg::Model).then(|| match planning_of(fw) {
            Planning::Best { seed, samples } => format!("best of {samples}, seed {seed}"),
            Planning::One(Sampling::Sampled { seed }) => format!("sampled, seed {seed}"),
            Planning::One(Sampling::Deterministic) => "deterministic".to_string(),
        }),
        "instruction": instruction,
        "seed": seed,
        "criteria": cfg.criteria,
        "objects": format!("{:?}", cfg.band).to_lowercase(),
        "num_pts": cfg.num_pts,
        "closed_loop": cfg.closed_loop,
    });
    header.as_object().cloned().unwrap_or_default()
}

/// `merge`: the shards of a data set (--out) or of an evaluation (--json) joined.
fn merge(args: MergeArgs) -> ExitCode {
    match args.out {
        Some(out) => merge_data(&args.inputs, &out, args.force),
        None => merge_eval(&args.inputs, args.json),
    }
}

/// `merge --out`: the directories of `gen-data --shard` runs joined into one data set.
fn merge_data(inputs: &[PathBuf], out: &Path, force: bool) -> ExitCode {
    match firmware_sim::task::datagen::merge(inputs, out, force) {
        Ok(m) => {
            let scenes: u64 = ["train", "val", "test"]
                .iter()
                .map(|s| m["splits"][s]["scenes"].as_u64().unwrap_or(0))
                .sum();
            println!(
                "merged {} shards: {scenes} scenes in {}",
                inputs.len(),
                out.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => usage_error(e),
    }
}

/// `merge --json`: the JSON documents of `eval --shard` runs joined into the whole run's.
fn merge_eval(inputs: &[PathBuf], json: Option<PathBuf>) -> ExitCode {
    // clap requires --json without --out
    let json = json.unwrap_or_default();
    let docs: Result<Vec<serde_json::Value>, String> = inputs
        .iter()
        .map(|p| {
            std::fs::read(p)
                .map_err(|e| format!("{}: {e}", p.display()))
                .and_then(|b| {
                    serde_json::from_slice(&b)
                        .map_err(|e| format!("{}: not JSON: {e}", p.display()))
                })
        })
        .collect();
    match docs.and_then(|d| firmware_sim::campaign::merge(&d).map_err(|e| e.to_string())) {
        Ok(doc) => {
            let n = doc["episodes"].as_array().map_or(0, Vec::len);
            let ok = doc["episodes"]
                .as_array()
                .into_iter()
                .flatten()
                .filter(|e| e["success"] == true)
                .count();
            println!(
                "merged {} shards: {ok}/{n} episodes succeeded",
                inputs.len()
            );
            if let Err(e) = std::fs::write(&json, serde_json::to_string_pretty(&doc).expect("json"))
            {
                eprintln!("error: cannot write {}: {e}", json.display());
                return ExitCode::FAILURE;
            }
            ExitCode::SUCCESS
        }
        Err(e) => usage_error(e),
    }
}

/// `gen-data`: the training data set written.
fn gen_data(args: GenDataArgs, vocab: &Vocab) -> ExitCode {
    let GenDataArgs {
        structure,
        scenes,
        seed,
        out,
        num_pts,
        val_frac,
        test_frac,
        shard_size,
        jobs,
        force,
        reference,
        shard,
    } = args;
    // clap checked the names
    let references: Vec<usize> = reference
        .iter()
        .filter_map(|r| REFERENCE_TYPES.iter().position(|t| t == r))
        .collect();
    let structures = match structure {
        StructureArg::All => StructureKind::ALL.to_vec(),
        StructureArg::Circle => vec![StructureKind::Circle],
        StructureArg::Line => vec![StructureKind::Line],
        StructureArg::Tower => vec![StructureKind::Tower],
        StructureArg::Dinner => vec![StructureKind::Dinner],
    };
    let cfg = firmware_sim::task::datagen::GenConfig {
        structures,
        scenes,
        seed,
        out: out.clone(),
        num_pts,
        val_frac,
        test_frac,
        shard_size,
        jobs,
        force,
        progress: true,
        references,
        shard,
    };
    match firmware_sim::task::datagen::run(&cfg, vocab) {
        Ok(s) => {
            for (name, sp) in &s.manifest.splits {
                println!(
                    "{name:>5}: {} scenes in {} shards, {} rejected attempts, {:?}",
                    sp.scenes, sp.shards, sp.rejects, sp.per_structure
                );
            }
            // a --shard run writes its slice of the scenes
            let scenes: usize = s.manifest.splits.values().map(|sp| sp.scenes).sum();
            println!(
                "{} scenes in {:.1} s ({:.2} scenes/s, {jobs} jobs), {} bytes ({:.0} bytes/scene) \
                    in {}",
                scenes,
                s.seconds,
                scenes as f64 / s.seconds.max(1e-9),
                s.bytes,
                s.bytes as f64 / scenes.max(1) as f64,
                out.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => usage_error(e),
    }
}

/// `plan`: the selection and goal poses for a user's PLY scene, printed as JSON.
fn plan(args: PlanArgs, vocab: &Vocab) -> ExitCode {
    let PlanArgs {
        scene,
        instruction,
        shape,
        size,
        x,
        y,
        facing,
        select,
        anchor,
        model,
        seed,
    } = args;
    let result = (|| -> Result<serde_json::Value, Box<dyn std::error::Error>> {
        let ins = match instruction {
            Some(text) => firmware_sim::task::user_plan::PlanInstruction::from_english(&text)?,
            // clap requires both without --instruction
            None => firmware_sim::task::user_plan::PlanInstruction {
                shape: shape.unwrap_or_default(),
                size,
                x,
                y,
                facing,
                select: select.unwrap_or_default(),
                anchor,
            },
        };
        let tokens = ins.tokens(vocab)?;
        let objects = firmware_sim::task::ply_scene::read_scene(&scene)?;
        let bytes = ModelBytes::read(&model_path(&model)?)?;
        Ok(firmware_sim::task::user_plan::plan(
            bytes.as_bytes(),
            &objects,
            &tokens,
            seed,
        )?)
    })();
    match result {
        Ok(doc) => {
            println!("{}", serde_json::to_string_pretty(&doc).expect("json"));
            ExitCode::SUCCESS
        }
        Err(e) => usage_error(e),
    }
}

/// `export-scene`: a simulated scene written as PLY files, with its `plan` command.
fn export_scene(args: ExportSceneArgs, vocab: &Vocab) -> ExitCode {
    let ExportSceneArgs {
        seed,
        structure,
        out,
        num_pts,
    } = args;
    let kind = match structure {
        Some(StructureArg::Circle) => StructureKind::Circle,
        Some(StructureArg::Line) => StructureKind::Line,
        Some(StructureArg::Tower) => StructureKind::Tower,
        Some(StructureArg::Dinner) => StructureKind::Dinner,
        _ => StructureKind::ALL[(seed % 4) as usize],
    };
    let s = firmware_sim::task::scene::generate(kind, seed, vocab, false);
    let w = firmware_sim::task::observation::world_of(&s);
    let cfg = Config {
        num_pts,
        ..Default::default()
    };
    let obs = firmware_sim::task::observation::observe(
        &w,
        &s,
        &cfg.scene_camera(),
        cfg.num_pts,
        vocab,
        &mut firmware_sim::task::observation::observation_rng(kind, seed),
    );
    if let Err(e) = std::fs::create_dir_all(&out) {
        eprintln!("error: cannot create {}: {e}", out.display());
        return ExitCode::from(2);
    }
    for (i, c) in obs
        .clouds
        .iter()
        .enumerate()
        .filter(|(_, c)| !c.xyz.is_empty())
    {
        let p = out.join(format!("object_{i:02}.ply"));
        if let Err(e) = firmware_sim::task::ply_scene::write_object(&p, &c.xyz, &c.rgb) {
            eprintln!("error: cannot write {}: {e}", p.display());
            return ExitCode::from(2);
        }
        let o = &s.objects[i];
        println!(
            "{}: {} {} {}{}",
            p.display(),
            o.color,
            o.material,
            o.class,
            if s.query.contains(&i) {
                " (to move)"
            } else {
                ""
            }
        );
    }
    println!("instruction: {}", s.text);
    println!(
        "plan it: cargo run --release -p firmware-sim -- plan {} {}",
        out.display(),
        firmware_sim::task::user_plan::flags_for(&s.structured.selection).join(" ")
    );
    ExitCode::SUCCESS
}

/// `urdf`: the Panda URDF printed.
fn urdf() -> ExitCode {
    print!("{}", firmware_sim::kin::panda_urdf());
    ExitCode::SUCCESS
}

/// `parse`: an English instruction's structured fields printed as JSON.
fn parse(args: ParseArgs) -> ExitCode {
    let ParseArgs { text } = args;
    match structformer_runtime::language::parse(&text) {
        Ok(p) => {
            println!("{}", firmware_sim::task::instruction_json::to_json(&p));
            ExitCode::SUCCESS
        }
        Err(e) => usage_error(e),
    }
}
