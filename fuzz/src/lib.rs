//! A structure-aware mutation fuzzer on stable Rust (no nightly, no cargo-fuzz) for the
//! inputs an external campaign found failures in: model files, runtime inputs, checkpoints and the link.
//!
//! Each iteration mutates a valid seed with the target's own mutators ([`targets::generate`]),
//! runs it ([`targets::run`]) under `catch_unwind` and a counting global allocator, and
//! records a failure when the call panics, returns a non-finite number in an `Ok`, allocates
//! where it must not (the runtime) or beyond its budget (the readers), or takes too long.
//! Failing inputs are written to `<corpus>/<target>/<hash>.bin`; `tests/replay.rs` replays
//! the committed corpus in `tests/fuzz_corpus/`.

pub use structformer::alloc_count;
pub mod findings;
pub mod mutate;
pub mod seeds;
pub mod targets;

use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[global_allocator]
static ALLOC: alloc_count::Counting = alloc_count::Counting;

pub use targets::Target;

/// How one input went wrong.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Failure {
    Panic(String),
    /// A non-finite `Ok`, an allocation in the runtime, an arena beyond the maximum, ...
    Bad(String),
    OverBudget {
        peak: usize,
        budget: usize,
    },
    Slow {
        ms: u128,
        limit: u128,
    },
}

impl Failure {
    /// What makes two failures "the same" for counting unique ones (sizes and times vary).
    pub fn signature(&self) -> String {
        match self {
            Failure::Panic(m) => format!("panic: {m}"),
            Failure::Bad(m) => format!(
                "bad: {}",
                m.split(|c: char| c.is_ascii_digit()).next().unwrap_or(m)
            ),
            Failure::OverBudget { .. } => "over heap budget".into(),
            Failure::Slow { .. } => "too slow".into(),
        }
    }
}

/// Runs one input through `target`, checking every failure condition.
pub fn check(target: Target, input: &[u8]) -> Result<(), Failure> {
    check_with(
        target.heap_budget(input.len()),
        target.time_limit_ms(),
        || targets::run(target, input),
    )
}

/// Runs `f` under `catch_unwind`, the allocation counter and the thread's CPU clock: a
/// panic, an `Err`, a heap peak above `budget` bytes or more than `limit_ms` of CPU time is
/// a [`Failure`].
pub fn check_with(
    budget: usize,
    limit_ms: u128,
    f: impl FnOnce() -> Result<(), String>,
) -> Result<(), Failure> {
    let t = thread_cpu();
    let (r, usage) = alloc_count::measure(|| catch_unwind(AssertUnwindSafe(f)));
    let ms = thread_cpu().saturating_sub(t).as_millis();
    match r {
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "non-string panic".into());
            return Err(Failure::Panic(msg));
        }
        Ok(Err(m)) => return Err(Failure::Bad(m)),
        Ok(Ok(())) => {}
    }
    if usage.peak > budget {
        return Err(Failure::OverBudget {
            peak: usage.peak,
            budget,
        });
    }
    if ms > limit_ms {
        return Err(Failure::Slow {
            ms,
            limit: limit_ms,
        });
    }
    Ok(())
}

/// CPU time this thread has used: the time limit is about the code under test, not about
/// how busy the machine is (a campaign runs under `nice` beside other work).
pub fn thread_cpu() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the call only writes it.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return Duration::ZERO;
    }
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

/// Outcome of a campaign on one target.
#[derive(Debug, Default)]
pub struct Report {
    pub iterations: u64,
    pub failures: u64,
    /// Unique failure signature -> (count, saved file).
    pub unique: BTreeMap<String, (u64, PathBuf)>,
    pub elapsed: Duration,
    /// CPU time the campaign's thread used (generating, running and checking inputs).
    pub cpu: Duration,
}

/// When a campaign on one target stops: at whichever limit comes first.
#[derive(Clone, Copy, Debug)]
pub struct Budget {
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Seconds of the campaign thread's CPU time (a campaign under `nice` on a busy machine
    /// gets less CPU than wall time; this makes its size independent of the load).
    pub cpu_seconds: f64,
    pub max_iters: u64,
}

impl Budget {
    /// At most `seconds` of wall time or `max_iters` iterations.
    pub fn wall(seconds: f64, max_iters: u64) -> Budget {
        Budget {
            seconds,
            cpu_seconds: f64::INFINITY,
            max_iters,
        }
    }
}

/// FNV-1a, to name saved inputs by content.
pub fn hash(b: &[u8]) -> u64 {
    b.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &x| {
        (h ^ x as u64).wrapping_mul(0x100_0000_01b3)
    })
}

/// Fuzzes `target` within `budget` from `seed`, saving every failing input under
/// `corpus/<target>/`. `tick` is called after each iteration.
pub fn campaign(
    target: Target,
    budget: Budget,
    seed: u64,
    corpus: &Path,
    mut tick: impl FnMut(&Report),
) -> std::io::Result<Report> {
    let mut rep = Report::default();
    let mut rng = mutate::Rng(seed ^ (target as u64).wrapping_mul(0x9E37_79B9));
    let start = Instant::now();
    let cpu0 = thread_cpu();
    // the default hook would print every caught panic; failures are reported instead
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    while start.elapsed().as_secs_f64() < budget.seconds
        && rep.cpu.as_secs_f64() < budget.cpu_seconds
        && rep.iterations < budget.max_iters
    {
        let input = targets::generate(target, &mut rng);
        rep.iterations += 1;
        if let Err(f) = check(target, &input) {
            rep.failures += 1;
            let path = corpus_path(corpus, target, &input);
            std::fs::create_dir_all(corpus.join(target.name()))?;
            std::fs::write(&path, &input)?;
            let e = rep.unique.entry(f.signature()).or_insert((0, path));
            e.0 += 1;
        }
        rep.elapsed = start.elapsed();
        rep.cpu = thread_cpu().saturating_sub(cpu0);
        tick(&rep);
    }
    std::panic::set_hook(hook);
    rep.elapsed = start.elapsed();
    rep.cpu = thread_cpu().saturating_sub(cpu0);
    Ok(rep)
}

/// Where `input` is saved under `corpus/<target>/`.
pub fn corpus_path(corpus: &Path, target: Target, input: &[u8]) -> PathBuf {
    corpus
        .join(target.name())
        .join(format!("{:016x}.bin", hash(input)))
}

/// Replays every file in `dir`; returns `(file, failure)` for each that still fails. A
/// missing folder, or one without inputs, is an error: a replay of nothing tests nothing.
pub fn replay(target: Target, dir: &Path) -> std::io::Result<Vec<(PathBuf, Failure)>> {
    let mut bad = Vec::new();
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", dir.display())))?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<_, _>>()?;
    files.retain(|f| f.is_file() && f.extension().is_some_and(|x| x == "bin"));
    files.sort();
    if files.is_empty() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::NotFound,
            format!("{}: no inputs (*.bin) to replay", dir.display()),
        ));
    }
    for f in files {
        let input = std::fs::read(&f)?;
        if let Err(e) = check(target, &input) {
            bad.push((f, e));
        }
    }
    Ok(bad)
}
