//! `fuzz`: runs the structure-aware fuzzer on one target or all of them.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use structformer_fuzz::{campaign, replay, Budget, Target};

/// Structure-aware mutation fuzzing of the StructFormer runtime and tools (stable Rust).
///
/// Each iteration mutates a valid seed (model file with the CRC recomputed, runtime inputs,
/// checkpoint pickle inside a valid zip, link byte stream) and fails on a panic, a non-finite
/// number in an Ok result, any heap allocation by the runtime, `RunError::Internal` or
/// `BadLayout` from a model call (the runtime's own bugs, never a bad input's), a reader over
/// its heap budget, or a call slower than the target's limit. Failing inputs are written to
/// CORPUS/<target>/<hash>.bin. Exits 1 if anything failed.
// this text is also the `--help` output, where `<target>` is literal, not an HTML tag
#[allow(rustdoc::invalid_html_tags)]
#[derive(Parser, Debug)]
#[command(version)]
struct Args {
    /// Target to fuzz; repeat for several. Default: all five, one after another.
    #[arg(long, value_enum)]
    target: Vec<Target>,
    /// Seconds of wall time per target.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Seconds of CPU time per target (stops at this or --seconds, whichever comes first):
    /// a campaign's size that does not depend on how busy the machine is.
    #[arg(long, default_value_t = f64::INFINITY)]
    cpu_seconds: f64,
    /// Stop a target after this many iterations even if time is left (a bounded CI pass).
    #[arg(long, default_value_t = u64::MAX)]
    max_iters: u64,
    /// Seed of the mutation sequence: the same seed gives the same inputs.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Folder that failing inputs are written to (one subfolder per target).
    #[arg(long, default_value = "target/fuzz_failures")]
    corpus: PathBuf,
    /// Instead of fuzzing, replay every saved input under CORPUS/<target>/.
    #[arg(long)]
    replay: bool,
    /// Instead of fuzzing, write the inputs of the findings that were fixed
    /// (`structformer_fuzz::findings`) to CORPUS/<target>/.
    #[arg(long)]
    write_findings: bool,
    /// No progress bar (logs, CI).
    #[arg(long)]
    quiet: bool,
}

fn main() -> ExitCode {
    let a = Args::parse();
    let targets = if a.target.is_empty() {
        Target::ALL.to_vec()
    } else {
        a.target.clone()
    };
    if a.write_findings {
        for f in structformer_fuzz::findings::all() {
            let path = structformer_fuzz::corpus_path(&a.corpus, f.target, &f.input);
            let written = std::fs::create_dir_all(path.parent().unwrap_or(&a.corpus))
                .and_then(|()| std::fs::write(&path, &f.input));
            match written {
                Ok(()) => println!("{} ({} bytes): {}", path.display(), f.input.len(), f.what),
                Err(e) => {
                    eprintln!("{}: {e}", path.display());
                    return ExitCode::FAILURE;
                }
            }
        }
        return ExitCode::SUCCESS;
    }
    let mut failed = false;
    for t in targets {
        if a.replay {
            match replay(t, &a.corpus.join(t.name())) {
                Ok(bad) => {
                    println!("{}: replayed, {} still failing", t.name(), bad.len());
                    for (f, e) in bad {
                        println!("  {}: {e:?}", f.display());
                        failed = true;
                    }
                }
                Err(e) => {
                    eprintln!("{}: cannot replay: {e}", t.name());
                    failed = true;
                }
            }
            continue;
        }
        let bar = if a.quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new((a.seconds * 1000.0) as u64)
        };
        bar.set_style(
            ProgressStyle::with_template("{prefix:>10} [{bar:30}] {elapsed}/{duration} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_prefix(t.name());
        let budget = Budget {
            seconds: a.seconds,
            cpu_seconds: a.cpu_seconds,
            max_iters: a.max_iters,
        };
        let r = campaign(t, budget, a.seed, &a.corpus, |r| {
            if r.iterations % 16 == 0 {
                bar.set_position(r.elapsed.as_millis() as u64);
                bar.set_message(format!(
                    "{} iterations, {} failures",
                    r.iterations, r.failures
                ));
            }
        });
        bar.finish_and_clear();
        match r {
            Ok(r) => {
                println!(
                    "{}: {} iterations in {:.1} s wall, {:.1} s CPU ({:.0}/CPU s), seed {}, {} failures, {} unique",
                    t.name(),
                    r.iterations,
                    r.elapsed.as_secs_f64(),
                    r.cpu.as_secs_f64(),
                    r.iterations as f64 / r.cpu.as_secs_f64().max(1e-9),
                    a.seed,
                    r.failures,
                    r.unique.len()
                );
                for (sig, (n, path)) in &r.unique {
                    println!("  {n} x {sig}  (e.g. {})", path.display());
                }
                failed |= r.failures > 0;
            }
            Err(e) => {
                eprintln!("{}: cannot write the corpus: {e}", t.name());
                failed = true;
            }
        }
    }
    if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}
