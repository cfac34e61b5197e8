//! `fuzz`: runs the structure-aware fuzzer on one target or all of them.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use structformer_fuzz::{campaign, replay, Target};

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
    /// Seconds per target.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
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
        let r = campaign(t, a.seconds, a.max_iters, a.seed, &a.corpus, |r| {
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
                    "{}: {} iterations in {:.1} s ({:.0}/s), {} failures, {} unique",
                    t.name(),
                    r.iterations,
                    r.elapsed.as_secs_f64(),
                    r.iterations as f64 / r.elapsed.as_secs_f64().max(1e-9),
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
