//! `mcu-golden`: runs golden cases (tests/golden/) on the Cortex-M firmware under
//! qemu-system-arm and compares each case's output digest (CRC-32 over the little-endian
//! bytes of every output) with the digest this host computes with the same runtime code.
//! Exit status 1 on any difference.

use clap::Parser;
use firmware_proto::cases::{blob_header, push_case, run_case, Cases};
use firmware_sim::firmware::qemu::{firmware_elf, psram_image, Board};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use structformer_runtime::{Model, ObjectCloud, PoseOutput, Sampling};
use weights_tool::golden::{read_case, Array, Dropout, GoldenCase};

#[derive(Parser)]
#[command(
    name = "mcu-golden",
    about = "Golden cases on the Cortex-M firmware (QEMU mps2-an500) against this host, compared by output digest"
)]
struct Cli {
    /// Model file (.sfw) to put in the board's PSRAM (at most 16 MiB); cases for a network it
    /// lacks are skipped.
    #[arg(long)]
    model: PathBuf,
    /// Golden case files (safetensors).
    #[arg(required = true)]
    cases: Vec<PathBuf>,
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

fn tokens(ids: &[i64]) -> Result<Vec<u32>, String> {
    ids.iter()
        .map(|&t| u32::try_from(t).map_err(|_| format!("token {t} out of range")))
        .collect()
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

fn run(cli: Cli) -> Result<bool, String> {
    let bytes = std::fs::read(&cli.model)
        .map_err(|e| format!("cannot read {}: {e}", cli.model.display()))?;
    let aligned = firmware_sim::firmware::model_planner::ModelBytes::new(&bytes);
    let model =
        Model::load(aligned.as_bytes()).map_err(|e| format!("{}: {e}", cli.model.display()))?;
    let (has_sel, has_pose) = (
        model.selection_config().is_some(),
        model.pose_config().is_some(),
    );
    // pack the cases the model can run
    let mut body = Vec::new();
    let mut names = Vec::new();
    for path in &cli.cases {
        let c = read_case(path).map_err(|e| format!("{}: {e}", path.display()))?;
        match &c.case {
            GoldenCase::Selection {
                xyzs,
                rgbs,
                sentence,
                ..
            } if has_sel => {
                let (x, r) = (clouds(xyzs), clouds(rgbs));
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
        names.push(c.name);
    }
    let mut blob = blob_header(names.len());
    blob.extend_from_slice(&body);
    // x86-64 digests: the same blob parsed and run by the same code as on the board
    let blob_words: Vec<u32> = blob
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut poses = vec![PoseOutput::default(); 8];
    let mut host = Vec::new();
    for case in Cases::new(&blob_words).map_err(|e| e.to_string())? {
        let case = case.map_err(|e| e.to_string())?;
        host.push(run_case(&model, &mut arena, &case, &mut poses).map_err(|e| e.to_string())?);
    }
    // the board
    let t0 = Instant::now();
    let board = Board::boot(
        &firmware_elf(),
        &psram_image(
            &bytes,
            structformer_runtime::Planning::One(Sampling::Deterministic),
        )?,
        Some(&blob),
    )?;
    let (out, exited_ok) = board.read_to_end(Duration::from_secs(cli.timeout))?;
    let text = String::from_utf8_lossy(&out);
    let mut board_crc = vec![None; names.len()];
    let mut insns = vec![0u64; names.len()];
    let mut ok = exited_ok;
    for line in text.lines() {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["case", i, "crc", crc, "insns", n] => {
                if let (Ok(i), Ok(crc), Ok(n)) = (
                    i.parse::<usize>(),
                    u32::from_str_radix(crc, 16),
                    n.parse::<u64>(),
                ) {
                    if i < names.len() {
                        board_crc[i] = Some(crc);
                        insns[i] = n;
                    }
                }
            }
            // "f16 0 of 65536 ...": the board's f16 conversion equals the reference everywhere
            ["model", ..] | ["stack", ..] | ["calibration", ..] | ["f16", "0", ..] => {
                println!("board: {line}")
            }
            _ => {
                println!("board: {line}");
                ok = false;
            }
        }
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
