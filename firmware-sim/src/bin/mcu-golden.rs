//! `mcu-golden`: runs golden cases (tests/golden/) on the Cortex-M firmware under
//! qemu-system-arm and compares each case's output digest (CRC-32 over the little-endian
//! bytes of every output) with the digest this host computes with the same runtime code.
//! Exit status 1 on any difference.
//!
//! `--study` adds generated cases for the worst-case latency study (docs/firmware.md, "Worst-case
//! latency"): every object count, and hostile but valid clouds (all points equal, collinear,
//! few distinct points resampled to the model's count, a lattice full of distance ties,
//! coordinates at the stated limit, identical objects, a mix), with the fullest selection and
//! pose sentences of the cases given (PAD words are left out of the sequence: fewer words,
//! fewer instructions). Cases go to the board in batches that fit its case memory.

use clap::Parser;
use firmware_proto::cases::{blob_header, push_case, run_case, Cases};
use firmware_sim::firmware::qemu::{firmware_elf, psram_image, Board, CASES_LEN};
use firmware_sim::firmware::FirmwareError;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use structformer_runtime::{Model, ObjectCloud, PoseOutput, Sampling};
use weights_tool::golden::{read_case, Array, Dropout, GoldenCase};

#[derive(Parser)]
#[command(
    name = "mcu-golden",
    about = "Golden cases on the Cortex-M firmware (QEMU mps2-an500) against this host, compared \
        by output digest"
)]
struct Cli {
    /// Model file (.sfw) to put in the board's PSRAM (at most 16 MiB); cases for a network it
    /// lacks are skipped.
    #[arg(long)]
    model: PathBuf,
    /// Golden case files (safetensors).
    #[arg(required = true)]
    cases: Vec<PathBuf>,
    /// Also run the generated cases of the worst-case latency study (sentences: those with
    /// the most words among the selection and the pose cases given).
    #[arg(long)]
    study: bool,
    /// Run only the cases whose name contains this text.
    #[arg(long)]
    only: Option<String>,
    /// Run the cases on this host only, no board (digests; e.g. to profile under callgrind).
    #[arg(long)]
    host_only: bool,
    /// Seconds the emulated run may take.
    #[arg(long, default_value_t = 1800)]
    timeout: u64,
}

fn clouds(a: &Array<f32>) -> Vec<&[[f32; 3]]> {
    let (n, p) = (
        a.shape.first().copied().unwrap_or(0),
        a.shape.get(1).copied().unwrap_or(0),
    );
    let pts: &[[f32; 3]] = bytemuck::cast_slice(&a.data);
    (0..n).map(|i| &pts[i * p..(i + 1) * p]).collect()
}

fn objects<'a>(x: &[&'a [[f32; 3]]], c: Option<&[&'a [[f32; 3]]]>) -> Vec<ObjectCloud<'a>> {
    x.iter()
        .enumerate()
        .map(|(i, x)| ObjectCloud {
            xyz: x,
            rgb: c.map(|c| c[i]),
        })
        .collect()
}

/// What stops a run before the digests are compared (exit status 2).
#[derive(Debug)]
enum RunError {
    /// A model or case file could not be read or parsed.
    File {
        path: PathBuf,
        source: Box<dyn std::error::Error>,
    },
    /// A case's token id that does not fit the runtime's token ids.
    Token(i64),
    /// The board: its memory image, QEMU, or its output.
    Board(FirmwareError),
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunError::File { path, source } => write!(f, "{}: {source}", path.display()),
            RunError::Token(t) => write!(f, "token {t} out of range"),
            RunError::Board(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for RunError {}

impl From<FirmwareError> for RunError {
    fn from(e: FirmwareError) -> Self {
        RunError::Board(e)
    }
}

/// `map_err` for an operation on `path`.
fn file_err<E: Into<Box<dyn std::error::Error>>>(
    path: &std::path::Path,
) -> impl FnOnce(E) -> RunError + '_ {
    move |e| RunError::File {
        path: path.to_path_buf(),
        source: e.into(),
    }
}

fn tokens(ids: &[i64]) -> Result<Vec<u32>, RunError> {
    ids.iter()
        .map(|&t| u32::try_from(t).map_err(|_| RunError::Token(t)))
        .collect()
}

/// Keeps the sentence with the most words (PAD words are left out of the sequence, so the
/// fullest sentence is the costliest); the first of equals.
fn longest(keep: &mut Option<Vec<u32>>, s: Vec<u32>) {
    let words = |s: &[u32]| s.iter().filter(|&&t| t != 0).count();
    if keep.as_deref().is_none_or(|k| words(&s) > words(k)) {
        *keep = Some(s);
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> Result<bool, RunError> {
    let bytes = std::fs::read(&cli.model).map_err(file_err(&cli.model))?;
    let aligned = firmware_sim::firmware::model_planner::ModelBytes::new(&bytes);
    let model = Model::load(aligned.as_bytes()).map_err(file_err(&cli.model))?;
    let (has_sel, has_pose) = (
        model.selection_config().is_some(),
        model.pose_config().is_some(),
    );
    // pack the cases the model can run, each on its own (they go to the board in batches)
    let mut packed: Vec<(String, Vec<u8>)> = Vec::new();
    let mut sel_sentence = None;
    let mut pose_sentence = None;
    for path in &cli.cases {
        let c = read_case(path).map_err(file_err(path))?;
        let mut body = Vec::new();
        match &c.case {
            GoldenCase::Selection {
                xyzs,
                rgbs,
                sentence,
                ..
            } if has_sel => {
                let (x, r) = (clouds(xyzs), clouds(rgbs));
                longest(&mut sel_sentence, tokens(sentence)?);
                push_case(
                    &mut body,
                    false,
                    &objects(&x, Some(&r)),
                    &[],
                    &tokens(sentence)?,
                    Sampling::Deterministic,
                    1,
                );
            }
            GoldenCase::Pose {
                xyzs,
                rgbs,
                other_xyzs,
                other_rgbs,
                sentence,
                dropout,
                ..
            } if has_pose => {
                let (qx, ox) = (clouds(xyzs), clouds(other_xyzs));
                let qc = rgbs.as_ref().map(clouds);
                let oc = other_rgbs.as_ref().map(clouds);
                let (mode, b) = match dropout {
                    Dropout::Off => (Sampling::Deterministic, 1),
                    Dropout::Sampled { seed, samples } => {
                        (Sampling::Sampled { seed: *seed }, *samples)
                    }
                };
                longest(&mut pose_sentence, tokens(sentence)?);
                push_case(
                    &mut body,
                    true,
                    &objects(&qx, qc.as_deref()),
                    &objects(&ox, oc.as_deref()),
                    &tokens(sentence)?,
                    mode,
                    b,
                );
            }
            _ => {
                println!(
                    "{:<40} skipped: {} has no network for it",
                    c.name,
                    cli.model.display()
                );
                continue;
            }
        }
        packed.push((c.name, body));
    }
    if cli.study {
        packed.extend(study::cases(
            &model,
            sel_sentence.as_deref(),
            pose_sentence.as_deref(),
        ));
    }
    if let Some(only) = &cli.only {
        packed.retain(|(name, _)| name.contains(only.as_str()));
    }
    // x86-64 digests: the same blob parsed and run by the same code as on the board; a
    // case the runtime refuses here is reported, not sent, and fails the run
    let mut refused = false;
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut poses = vec![PoseOutput::default(); 8];
    let mut names = Vec::new();
    let mut host = Vec::new();
    let mut bodies = Vec::new();
    for (name, body) in packed {
        let mut blob = blob_header(1);
        blob.extend_from_slice(&body);
        let words: Vec<u32> = blob
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        // (a blob this host packed: its parse cannot fail short of a packing bug, which is
        // then reported as the case's refusal)
        let r = match Cases::new(&words).map(|mut c| c.next()) {
            Ok(Some(Ok(case))) => {
                run_case(&model, &mut arena, &case, &mut poses).map_err(|e| e.to_string())
            }
            Ok(Some(Err(e))) => Err(e.to_string()),
            Ok(None) => Err("empty case blob".to_string()),
            Err(e) => Err(e.to_string()),
        };
        match r {
            Ok(crc) => {
                names.push(name);
                host.push(crc);
                bodies.push(body);
            }
            Err(e) => {
                println!("{name:<40} refused on this host: {e}");
                refused = true;
            }
        }
    }
    if cli.host_only {
        for (name, crc) in names.iter().zip(&host) {
            println!("{name:<40} {crc:08x}");
        }
        return Ok(!refused);
    }
    // the board, one boot per batch of cases that fits its case memory
    let t0 = Instant::now();
    let mut board_crc = vec![None; names.len()];
    let mut insns = vec![0u64; names.len()];
    let mut ok = !refused;
    let mut first = 0;
    while first < names.len() {
        let mut last = first;
        let mut len = blob_header(0).len();
        while last < names.len() && (last == first || len + bodies[last].len() <= CASES_LEN) {
            len += bodies[last].len();
            last += 1;
        }
        let mut blob = blob_header(last - first);
        for b in &bodies[first..last] {
            blob.extend_from_slice(b);
        }
        let board = Board::boot(
            &firmware_elf(),
            &psram_image(
                &bytes,
                structformer_runtime::Planning::One(Sampling::Deterministic),
            )?,
            Some(&blob),
        )?;
        let (out, exited_ok) = board.read_to_end(Duration::from_secs(cli.timeout))?;
        ok &= exited_ok;
        let text = String::from_utf8_lossy(&out);
        for line in text.lines() {
            let w: Vec<&str> = line.split_whitespace().collect();
            match w.as_slice() {
                ["case", i, "crc", crc, "insns", n] => {
                    if let (Ok(i), Ok(crc), Ok(n)) = (
                        i.parse::<usize>(),
                        u32::from_str_radix(crc, 16),
                        n.parse::<u64>(),
                    ) {
                        if first + i < last {
                            board_crc[first + i] = Some(crc);
                            insns[first + i] = n;
                        }
                    }
                }
                // "f16 0 of 65536 ...": the board's f16 conversion equals the reference
                ["model", ..] | ["stack", ..] | ["calibration", ..] | ["f16", "0", ..] => {
                    println!("board: {line}")
                }
                _ => {
                    println!("board: {line}");
                    ok = false;
                }
            }
        }
        first = last;
    }
    println!(
        "{:<40} {:>8} {:>8} {:>14}",
        "case", "x86-64", "cortex-m", "instructions"
    );
    for (i, name) in names.iter().enumerate() {
        let same = board_crc[i] == Some(host[i]);
        ok &= same;
        let b = board_crc[i].map_or("-".to_string(), |c| format!("{c:08x}"));
        println!(
            "{name:<40} {:08x} {b:>8} {:>14} {}",
            host[i],
            insns[i],
            if same { "same" } else { "DIFFERENT" }
        );
    }
    println!(
        "{}: {} cases, {} on the board in {:.1} s",
        cli.model.display(),
        names.len(),
        if ok { "all digests equal" } else { "MISMATCH" },
        t0.elapsed().as_secs_f64()
    );
    Ok(ok)
}

/// The generated cases of the worst-case latency study.
mod study {
    use firmware_proto::cases::push_case;
    use firmware_sim::rng::Rng;
    use structformer_runtime::limits::{MAX_ABS_COLOUR, MAX_ABS_COORD};
    use structformer_runtime::{Model, ObjectCloud, Sampling};

    /// How the points of one object are laid out.
    #[derive(Clone, Copy, Debug)]
    pub enum Kind {
        /// Uniform in a 6 cm cube around the object's centre (the typical case).
        Random,
        /// Every point the same.
        Equal,
        /// Evenly spaced on a 10 cm segment.
        Collinear,
        /// `k` distinct random points, resampled with replacement to the model's count (what
        /// the host sends for an object it saw in `k` pixels).
        Distinct(usize),
        /// A 1 cm lattice: every distance a tie with many others (FPS and k-NN ties).
        Lattice,
        /// Uniform over the whole legal cube, every coordinate within +-1e4 (`MAX_ABS_COORD`),
        /// colours at +-1e4 (`MAX_ABS_COLOUR`).
        Extreme,
        /// Every point at a corner of the legal cube (+-1e4), colours at the limit.
        Corners,
        /// Every object the same random cloud at the same place.
        Identical,
        /// Object `i` gets kind `i` of [`MIXED`].
        Mixed,
    }

    const MIXED: [Kind; 6] = [
        Kind::Equal,
        Kind::Collinear,
        Kind::Distinct(2),
        Kind::Lattice,
        Kind::Extreme,
        Kind::Random,
    ];

    pub const HOSTILE: [Kind; 11] = [
        Kind::Equal,
        Kind::Collinear,
        Kind::Distinct(2),
        Kind::Distinct(8),
        Kind::Distinct(64),
        Kind::Lattice,
        Kind::Extreme,
        Kind::Corners,
        Kind::Identical,
        Kind::Mixed,
        Kind::Random,
    ];

    impl Kind {
        pub fn name(self) -> String {
            match self {
                Kind::Random => "random".into(),
                Kind::Equal => "equal".into(),
                Kind::Collinear => "collinear".into(),
                Kind::Distinct(k) => format!("distinct{k}"),
                Kind::Lattice => "lattice".into(),
                Kind::Extreme => "extreme".into(),
                Kind::Corners => "corners".into(),
                Kind::Identical => "identical".into(),
                Kind::Mixed => "mixed".into(),
            }
        }
    }

    /// `n` objects of `pts` points each, xyz and rgb.
    /// One object's points and colours.
    type Cloud = (Vec<[f32; 3]>, Vec<[f32; 3]>);

    fn scene(kind: Kind, n: usize, pts: usize, seed: u64) -> Vec<Cloud> {
        let mut r = Rng::new(seed);
        (0..n)
            .map(|i| {
                let kind = match kind {
                    Kind::Mixed => MIXED[i % MIXED.len()],
                    k => k,
                };
                // objects on a table, 12 cm apart
                let c = if matches!(kind, Kind::Identical) {
                    [0.5, 0.0, 0.05]
                } else {
                    [
                        0.35 + 0.12 * (i % 4) as f32,
                        -0.2 + 0.12 * (i / 4) as f32,
                        0.05,
                    ]
                };
                let mut r = if matches!(kind, Kind::Identical) {
                    Rng::new(seed ^ 0x1de)
                } else {
                    Rng::new(r.next_u64())
                };
                let u = |r: &mut Rng, h: f32| r.uniform_f32(-h, h);
                let random =
                    |r: &mut Rng| [c[0] + u(r, 0.03), c[1] + u(r, 0.03), c[2] + u(r, 0.03)];
                let colour = |r: &mut Rng| [r.uniform_f32(0.0, 1.0), r.uniform_f32(0.0, 1.0), 0.2];
                let (xyz, rgb): (Vec<[f32; 3]>, Vec<[f32; 3]>) = match kind {
                    Kind::Random | Kind::Identical | Kind::Mixed => {
                        (0..pts).map(|_| (random(&mut r), colour(&mut r))).unzip()
                    }
                    Kind::Equal => (vec![c; pts], vec![[0.8, 0.1, 0.1]; pts]),
                    Kind::Collinear => (0..pts)
                        .map(|j| {
                            let t = j as f32 / pts as f32 - 0.5;
                            ([c[0] + 0.1 * t, c[1] + 0.05 * t, c[2]], [0.1, 0.8, 0.1])
                        })
                        .unzip(),
                    Kind::Distinct(k) => {
                        let base: Vec<_> =
                            (0..k).map(|_| (random(&mut r), colour(&mut r))).collect();
                        (0..pts).map(|_| base[r.below(k)]).unzip()
                    }
                    Kind::Lattice => (0..pts)
                        .map(|j| {
                            let g = |v: usize| (v % 8) as f32 * 0.01 - 0.035;
                            (
                                [c[0] + g(j), c[1] + g(j / 8), c[2] + g(j / 64)],
                                [0.5, 0.5, 0.5],
                            )
                        })
                        .unzip(),
                    Kind::Extreme => (0..pts)
                        .map(|_| {
                            let m = MAX_ABS_COORD;
                            let k = MAX_ABS_COLOUR;
                            (
                                [u(&mut r, m), u(&mut r, m), u(&mut r, m)],
                                [u(&mut r, k), u(&mut r, k), u(&mut r, k)],
                            )
                        })
                        .unzip(),
                    Kind::Corners => (0..pts)
                        .map(|_| {
                            let s = |r: &mut Rng, m: f32| if r.chance(0.5) { m } else { -m };
                            let (m, k) = (MAX_ABS_COORD, MAX_ABS_COLOUR);
                            (
                                [s(&mut r, m), s(&mut r, m), s(&mut r, m)],
                                [s(&mut r, k), s(&mut r, k), s(&mut r, k)],
                            )
                        })
                        .unzip(),
                };
                (xyz, rgb)
            })
            .collect()
    }

    fn views(s: &[Cloud], rgb: bool) -> Vec<ObjectCloud<'_>> {
        s.iter()
            .map(|(x, c)| ObjectCloud {
                xyz: x,
                rgb: rgb.then_some(c.as_slice()),
            })
            .collect()
    }

    /// Named, packed cases: selection of 1 to max objects (random clouds), every hostile kind
    /// at 1 object and at the maximum; poses of 1 to max query objects with no others, of the
    /// maximum with 0 to max others, every hostile kind at (1, 0) and at the maxima.
    pub fn cases(
        model: &Model<'_>,
        sel_sentence: Option<&[u32]>,
        pose_sentence: Option<&[u32]>,
    ) -> Vec<(String, Vec<u8>)> {
        let mut out = Vec::new();
        if let (Some(c), Some(sentence)) = (model.selection_config(), sel_sentence) {
            let (pts, max) = (c.num_pts as usize, c.max_objects as usize);
            let mut grid: Vec<(Kind, usize)> = (1..=max).map(|n| (Kind::Random, n)).collect();
            for k in HOSTILE {
                grid.push((k, 1));
                grid.push((k, max));
            }
            let mut seen = std::collections::BTreeSet::new();
            grid.retain(|(k, n)| seen.insert((k.name(), *n)));
            for (k, n) in grid {
                let s = scene(k, n, pts, 37 + n as u64);
                let mut body = Vec::new();
                let objs = views(&s, c.use_rgb);
                push_case(
                    &mut body,
                    false,
                    &objs,
                    &[],
                    sentence,
                    Sampling::Deterministic,
                    1,
                );
                out.push((format!("study_sel_{}_n{n}", k.name()), body));
            }
        }
        if let (Some(c), Some(sentence)) = (model.pose_config(), pose_sentence) {
            let (pts, mq, mo) = (
                c.num_pts as usize,
                c.max_objects as usize,
                c.max_other_objects as usize,
            );
            let mut grid: Vec<(Kind, usize, usize)> =
                (1..=mq).map(|q| (Kind::Random, q, 0)).collect();
            grid.extend((1..=mo).map(|o| (Kind::Random, mq, o)));
            for k in HOSTILE {
                grid.push((k, 1, 0));
                grid.push((k, mq, mo));
            }
            let mut seen = std::collections::BTreeSet::new();
            grid.retain(|(k, q, o)| seen.insert((k.name(), *q, *o)));
            for (k, q, o) in grid {
                let s = scene(k, q + o, pts, 73 + (q * 16 + o) as u64);
                let (qs, os) = s.split_at(q);
                let mut body = Vec::new();
                push_case(
                    &mut body,
                    true,
                    &views(qs, c.use_rgb),
                    &views(os, c.use_rgb),
                    sentence,
                    Sampling::Deterministic,
                    1,
                );
                out.push((format!("study_pose_{}_q{q}_o{o}", k.name()), body));
            }
        }
        out
    }
}
