//! Evaluations on every core and across machines: an evaluation's episodes are independent
//! given their seeds, so they run on `--jobs` threads (each with its own planner: its own
//! model buffer and arena) and are collected in episode order, and `--shard I/N` runs one
//! contiguous slice of them. `merge` joins the shards' JSON documents into the document the
//! whole run writes: the episodes concatenated in shard order and every summary figure
//! recomputed from them by the same function a run uses ([`summary`]).
//!
//! Wall-clock times (`wall_time_s`, `plan_time_s` and their means) are measurements, not
//! results: they differ between any two runs. Everything else is the same bits whatever the
//! jobs and shards.

use crate::shard::Shard;
use serde_json::{json, Map, Value};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

/// Threads to use by default: every core the process may run on.
pub fn default_jobs() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// What fails in this room, with the message the command line prints.
#[derive(Debug, PartialEq)]
pub enum CampaignError {
    /// A worker could not be made or an item failed ([`run_ordered`]): its message.
    Worker(String),
    /// A worker thread panicked.
    Panicked,
    /// An item did not run, with no failure to report.
    NotRun,
    /// The documents given to [`merge`] are not the shards of one run.
    Merge(String),
}

impl std::fmt::Display for CampaignError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CampaignError::Worker(m) | CampaignError::Merge(m) => f.write_str(m),
            CampaignError::Panicked => f.write_str("a worker thread panicked"),
            CampaignError::NotRun => f.write_str("an episode did not run"),
        }
    }
}

impl std::error::Error for CampaignError {}

/// Runs `run(worker, i)` for every `i` in `0..n` on `jobs` threads and returns the results in
/// index order. Each thread makes its own worker with `make` (a planner need not be `Send`:
/// it is made and used in one thread). The first error stops the remaining items and is
/// returned (the lowest-index error if several threads fail), as [`CampaignError::Worker`].
pub fn run_ordered<T, W, E, M, R>(
    jobs: usize,
    n: usize,
    make: M,
    run: R,
) -> Result<Vec<T>, CampaignError>
where
    T: Send,
    E: std::fmt::Display + Send,
    M: Fn() -> Result<W, E> + Sync,
    R: Fn(&mut W, usize) -> Result<T, E> + Sync,
{
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let slots: Mutex<Vec<Option<Result<T, E>>>> = Mutex::new((0..n).map(|_| None).collect());
    let work = || {
        let mut worker = match make() {
            Ok(w) => w,
            Err(e) => {
                stop.store(true, Ordering::Relaxed);
                return Err(CampaignError::Worker(e.to_string()));
            }
        };
        while !stop.load(Ordering::Relaxed) {
            let i = next.fetch_add(1, Ordering::Relaxed);
            if i >= n {
                break;
            }
            let r = run(&mut worker, i);
            if r.is_err() {
                stop.store(true, Ordering::Relaxed);
            }
            slots.lock().map_err(|_| CampaignError::Panicked)?[i] = Some(r);
        }
        Ok(())
    };
    let threads = jobs.clamp(1, n.max(1));
    let made: Vec<Result<(), CampaignError>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads).map(|_| s.spawn(work)).collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or(Err(CampaignError::Panicked)))
            .collect()
    });
    let slots = slots.into_inner().map_err(|_| CampaignError::Panicked)?;
    let mut out = Vec::with_capacity(n);
    for s in slots {
        match s {
            Some(Ok(t)) => out.push(t),
            Some(Err(e)) => return Err(CampaignError::Worker(e.to_string())),
            None => break,
        }
    }
    if out.len() < n {
        return Err(made
            .into_iter()
            .find_map(Result::err)
            .unwrap_or(CampaignError::NotRun));
    }
    Ok(out)
}

/// The failure-mode key of a failure line (as the per-structure `failure_modes` count them).
fn failure_mode(f: &str) -> String {
    let key = f
        .split(':')
        .next_back()
        .unwrap_or(f)
        .split(" off goal")
        .next()
        .unwrap_or(f);
    if f.contains("off goal") {
        "placement off goal".to_string()
    } else {
        key.trim().split(" (").next().unwrap_or(key).to_string()
    }
}

/// The per-structure figures of one structure's episodes (as JSON values).
fn per_structure(rs: &[&Value]) -> Value {
    let n = rs.len();
    let flag = |k: &str| rs.iter().filter(|r| r[k].as_bool() == Some(true)).count();
    let rate = |k: &str| flag(k) as f64 / n.max(1) as f64;
    let mean =
        |k: &str| rs.iter().map(|r| r[k].as_f64().unwrap_or(0.0)).sum::<f64>() / n.max(1) as f64;
    let mut modes: BTreeMap<String, usize> = BTreeMap::new();
    for r in rs.iter().filter(|r| r["success"].as_bool() != Some(true)) {
        for f in r["failures"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(Value::as_str)
        {
            *modes.entry(failure_mode(f)).or_default() += 1;
        }
    }
    json!({
        "episodes": n,
        "successes": flag("success"),
        "success_rate": rate("success"),
        "selection_accuracy": rate("selection_correct"),
        "structure_built_rate": rate("structure_built"),
        "goals_reached_rate": rate("goals_reached"),
        "physically_valid_rate": rate("physically_valid"),
        "distractors_moved": rs
            .iter()
            .map(|r| r["distractors_moved"].as_u64().unwrap_or(0))
            .sum::<u64>(),
        "mean_sim_time_s": mean("sim_time_s"),
        "mean_wall_time_s": mean("wall_time_s"),
        "mean_plan_time_s": mean("plan_time_s"),
        "failure_modes": modes,
    })
}

/// The evaluation document: `header` (planner, planning, instruction, seed, criteria, objects,
/// num_pts), the episodes in order, and the figures computed from them, per structure (the
/// names as episodes carry them; `None`: the first episode's, as for a run of one instruction)
/// and overall.
pub fn summary(
    header: &Map<String, Value>,
    structures: Option<&[&str]>,
    episodes: Vec<Value>,
) -> Value {
    let first: Vec<&str> = episodes
        .first()
        .and_then(|e| e["structure"].as_str())
        .into_iter()
        .collect();
    let names: Vec<String> = structures
        .unwrap_or(&first)
        .iter()
        .map(|s| s.to_string())
        .collect();
    let mut per = Map::new();
    for name in &names {
        let name = name.as_str();
        let rs: Vec<&Value> = episodes.iter().filter(|r| r["structure"] == name).collect();
        per.insert(name.to_string(), per_structure(&rs));
    }
    let n = episodes.len();
    let ok = episodes
        .iter()
        .filter(|r| r["success"].as_bool() == Some(true))
        .count();
    let mean = |k: &str| {
        episodes
            .iter()
            .map(|r| r[k].as_f64().unwrap_or(0.0))
            .sum::<f64>()
            / n.max(1) as f64
    };
    let mut doc = header.clone();
    doc.insert("per_structure".into(), Value::Object(per));
    doc.insert("success_rate".into(), json!(ok as f64 / n.max(1) as f64));
    doc.insert("mean_sim_time_s".into(), json!(mean("sim_time_s")));
    doc.insert("mean_wall_time_s".into(), json!(mean("wall_time_s")));
    doc.insert("episodes".into(), Value::Array(episodes));
    Value::Object(doc)
}

/// The fields of a shard's document that say which slice it is (absent from a whole run's).
pub const SHARD_KEY: &str = "shard";

/// What a shard's document records of its place in the run.
pub fn shard_record(shard: Shard, structures: Option<&[&str]>, total: usize) -> Value {
    json!({
        "index": shard.index,
        "count": shard.count,
        "structures": structures,
        "episodes_in_run": total,
    })
}

/// Joins the documents of shards `0/N .. N-1/N` of one run (any order) into the whole run's
/// document. Fails, saying why, unless every shard of one run is there exactly once.
pub fn merge(docs: &[Value]) -> Result<Value, CampaignError> {
    let mut parts: Vec<(usize, &Value)> = Vec::new();
    let mut count = None;
    let mut header: Option<Map<String, Value>> = None;
    let mut run: Option<&Value> = None;
    for (k, d) in docs.iter().enumerate() {
        let obj = d.as_object().ok_or_else(|| {
            CampaignError::Merge(format!("input {k}: not an evaluation document"))
        })?;
        let s = obj.get(SHARD_KEY).ok_or_else(|| {
            CampaignError::Merge(format!(
                "input {k}: not a shard (no `{SHARD_KEY}` record: written without --shard?)"
            ))
        })?;
        let (Some(i), Some(n)) = (s["index"].as_u64(), s["count"].as_u64()) else {
            return Err(CampaignError::Merge(format!(
                "input {k}: a malformed `{SHARD_KEY}` record"
            )));
        };
        if *count.get_or_insert(n) != n {
            return Err(CampaignError::Merge(format!(
                "input {k}: shard {i}/{n} of a run split {} ways",
                count.unwrap_or(n)
            )));
        }
        // the run's own fields, without the summary figures that merging recomputes
        let mut h = obj.clone();
        for key in [
            SHARD_KEY,
            "per_structure",
            "success_rate",
            "mean_sim_time_s",
            "mean_wall_time_s",
            "episodes",
        ] {
            h.remove(key);
        }
        match &header {
            None => header = Some(h),
            Some(first) if *first != h => {
                return Err(CampaignError::Merge(format!(
                    "input {k}: shard {i}/{n} is of another run (planner, seed, instruction or \
                     settings differ)"
                )))
            }
            Some(_) => {}
        }
        let this = (&s["structures"], &s["episodes_in_run"]);
        match run {
            None => run = Some(s),
            Some(r) if (&r["structures"], &r["episodes_in_run"]) != this => {
                return Err(CampaignError::Merge(format!(
                    "input {k}: shard {i}/{n} is of another run (other episodes)"
                )))
            }
            Some(_) => {}
        }
        parts.push((i as usize, d));
    }
    let n = count.ok_or_else(|| CampaignError::Merge("nothing to merge".into()))? as usize;
    parts.sort_by_key(|p| p.0);
    let have: Vec<usize> = parts.iter().map(|p| p.0).collect();
    if have != (0..n).collect::<Vec<_>>() {
        return Err(CampaignError::Merge(format!(
            "shards {have:?} given; a run split {n} ways needs each of 0..{n} once"
        )));
    }
    let run = run.ok_or_else(|| CampaignError::Merge("nothing to merge".into()))?;
    let structures: Option<Vec<&str>> = run["structures"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_str).collect());
    let mut episodes = Vec::new();
    for (_, d) in &parts {
        episodes.extend(d["episodes"].as_array().into_iter().flatten().cloned());
    }
    let total = run["episodes_in_run"].as_u64().unwrap_or(0) as usize;
    if episodes.len() != total {
        return Err(CampaignError::Merge(format!(
            "{} episodes in the shards; the run has {total}",
            episodes.len()
        )));
    }
    Ok(summary(
        &header.unwrap_or_default(),
        structures.as_deref(),
        episodes,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_back_in_order_whatever_the_threads() {
        for jobs in [1, 2, 5] {
            let r = run_ordered(
                jobs,
                23,
                || Ok::<_, String>(0u64),
                |calls, i| {
                    *calls += 1;
                    Ok(i * i)
                },
            );
            assert_eq!(r.unwrap(), (0..23).map(|i| i * i).collect::<Vec<_>>());
        }
        let e = run_ordered(
            2,
            10,
            || Ok(()),
            |_, i| {
                if i == 3 {
                    Err(format!("item {i}"))
                } else {
                    Ok(i)
                }
            },
        );
        assert_eq!(e.unwrap_err(), CampaignError::Worker("item 3".into()));
        let e = run_ordered(
            2,
            10,
            || Err::<(), _>("no planner".to_string()),
            |_, i| Ok(i),
        );
        assert_eq!(e.unwrap_err().to_string(), "no planner");
    }

    fn episode(structure: &str, success: bool, wall: f64) -> Value {
        json!({
            "structure": structure,
            "success": success,
            "selection_correct": true,
            "structure_built": success,
            "goals_reached": success,
            "physically_valid": true,
            "distractors_moved": 1,
            "sim_time_s": 0.1 + wall,
            "wall_time_s": wall,
            "plan_time_s": wall / 3.0,
                "failures": if success { vec![] } else { vec!["instruction: not a line (2.1 cm \
                    off)".to_string()] } })
    }

    #[test]
    fn merged_shards_are_the_whole_run() {
        let header: Map<String, Value> = json!({ "planner": "oracle", "seed": 3 })
            .as_object()
            .unwrap()
            .clone();
        let structures = ["circle", "line"];
        let eps: Vec<Value> = (0..5)
            .map(|k| episode(structures[k % 2], k % 3 != 0, 0.37 * k as f64))
            .collect();
        let whole = summary(&header, Some(&structures), eps.clone());
        for count in 1..=5 {
            let mut docs: Vec<Value> = (0..count)
                .map(|i| {
                    let sh = Shard { index: i, count };
                    let mut d = summary(
                        &header,
                        Some(&structures),
                        eps[sh.range(eps.len())].to_vec(),
                    );
                    d[SHARD_KEY] = shard_record(sh, Some(&structures), eps.len());
                    d
                })
                .collect();
            docs.reverse();
            assert_eq!(merge(&docs).unwrap(), whole, "{count} shards");
            // through text, as files carry them
            let text: Vec<Value> = docs
                .iter()
                .map(|d| serde_json::from_str(&serde_json::to_string_pretty(d).unwrap()).unwrap())
                .collect();
            assert_eq!(
                serde_json::to_string_pretty(&merge(&text).unwrap()).unwrap(),
                serde_json::to_string_pretty(&whole).unwrap()
            );
            if count > 1 {
                let e = merge(&docs[1..]).unwrap_err().to_string();
                assert!(e.contains("needs each of"), "{e}");
                let mut other = docs.clone();
                other[0]["seed"] = json!(4);
                assert!(merge(&other)
                    .unwrap_err()
                    .to_string()
                    .contains("another run"));
            }
        }
        assert!(merge(&[whole])
            .unwrap_err()
            .to_string()
            .contains("not a shard"));
    }
}
