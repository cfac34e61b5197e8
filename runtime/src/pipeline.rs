//! Instruction + all objects -> selection -> pose generation on the selected objects
//! (in the given order, the rest as context) -> world motion of each selected object, and,
//! for a plan, the critic's choice among the predictions.

use crate::critic::{self, Choice, Score, Table};
use crate::error::RunError;
use crate::format::Header;
use crate::language::Shape;
use crate::nets::pose::{self, PoseNet, PoseOutput, PoseRequest, PoseSink};
use crate::nets::selection::{self, SelectionNet, SelectionOutput};
use crate::nets::{ObjectCloud, MAX_OBJECTS, SELECTION_SENTENCE, STRUCTURE_SENTENCE};
use crate::sampler::Sampling;

/// What the pipeline runs on: both networks of a file and its vocabulary.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Nets<'m, 'a> {
    pub header: &'m Header<'a>,
    pub selection: &'m SelectionNet<'a>,
    pub pose: &'m PoseNet<'a>,
}

/// A sink that writes prediction `b` to `out[b]` (`OutputTooSmall` past its end), for
/// callers that want an array: `model.poses(&mut arena, &req, &mut into_slice(&mut out))`.
/// Works for the critic's scores as well.
pub fn into_slice<T: Clone>(out: &mut [T]) -> impl FnMut(usize, &T) -> Result<(), RunError> + '_ {
    move |b, v| {
        let given = out.len();
        let slot = out.get_mut(b).ok_or(RunError::OutputTooSmall {
            needed: u32::try_from(b.saturating_add(1)).unwrap_or(u32::MAX),
            given: u32::try_from(given).unwrap_or(u32::MAX),
        })?;
        slot.clone_from(v);
        Ok(())
    }
}

/// [`Model::rearrange`](crate::Model::rearrange).
pub(crate) fn rearrange(
    nets: Nets<'_, '_>,
    arena: &mut [u8],
    objects: &[ObjectCloud<'_>],
    sentence: &[u32; SELECTION_SENTENCE],
    mode: Sampling,
    samples: usize,
    sink: &mut PoseSink<'_>,
) -> Result<RearrangeOutput, RunError> {
    let sp = select_split(nets, arena, objects, sentence)?;
    let req = PoseRequest::new(&sp.query, &sp.others, &sp.sentence).sampling(mode, samples);
    let samples = pose::run(nets.pose, arena, &req, sink)?;
    Ok(RearrangeOutput {
        selection: sp.selection,
        query: sp.indices,
        context: sp.context,
        samples,
    })
}

/// [`Model::plan`](crate::Model::plan).
#[allow(clippy::too_many_arguments)]
pub(crate) fn plan(
    nets: Nets<'_, '_>,
    arena: &mut [u8],
    objects: &[ObjectCloud<'_>],
    sentence: &[u32; SELECTION_SENTENCE],
    planning: Planning,
    table: &Table,
    on_score: &mut dyn FnMut(usize, &Score) -> Result<(), RunError>,
    best: &mut PoseOutput,
) -> Result<PlanOutput, RunError> {
    table.check()?;
    let samples = planning.samples();
    if samples == 0 {
        return Err(RunError::OutputTooSmall {
            needed: 1,
            given: 0,
        });
    }
    let sp = select_split(nets, arena, objects, sentence)?;
    let shape = shape_of(nets.header, &sp.sentence);
    let mut choice = Choice::default();
    let mut sink = |b: usize, p: &PoseOutput| {
        // every object left on the table, not only the pose network's context
        let s = critic::score(table, &sp.query, &sp.unselected, p, shape)?;
        on_score(b, &s)?;
        if choice.offer(b, &s) {
            best.clone_from(p);
        }
        Ok(())
    };
    let req = PoseRequest::new(&sp.query, &sp.others, &sp.sentence);
    let req = match planning {
        Planning::One(mode) => req.sampling(mode, samples),
        Planning::Best { seed, .. } => req.sampling(Sampling::Sampled { seed }, samples).anchored(),
    };
    let n = pose::run(nets.pose, arena, &req, &mut sink)?;
    let index = choice.index().ok_or(RunError::Internal)?;
    Ok(PlanOutput {
        rearrange: RearrangeOutput {
            selection: sp.selection,
            query: sp.indices,
            context: sp.context,
            samples: n,
        },
        best: index,
    })
}

/// The structure the sentence's `shape` token names, for the critic (`None` when the file
/// has no vocabulary or the sentence no known shape token).
pub(crate) fn shape_of(header: &Header<'_>, sentence: &[u32]) -> Option<Shape> {
    for &id in sentence {
        let Some(value) = header
            .tokens()
            .nth(id as usize)
            .and_then(|t| t.strip_prefix("shape:"))
        else {
            continue;
        };
        return Shape::ALL.into_iter().find(|s| s.name() == value);
    }
    None
}

/// Result of [`Model::rearrange`](crate::Model::rearrange).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct RearrangeOutput {
    pub selection: SelectionOutput,
    /// Indices (into the input objects) of the query objects, in decoding order;
    /// `PoseOutput::objects[k]` / `world[k]` belong to `objects[query[k]]`.
    pub query: heapless::Vec<u8, MAX_OBJECTS>,
    /// Indices (into the input objects, ascending) of the unselected objects the pose
    /// network saw as context: all of them, or the ones [`context_objects`] keeps when more
    /// stay unselected than the network's `max_other_objects`.
    pub context: heapless::Vec<u8, MAX_OBJECTS>,
    /// Number of `PoseOutput`s written.
    pub samples: usize,
}

/// How [`Model::plan`](crate::Model::plan) chooses its plan. (A separate type rather than a
/// third `Sampling` variant: the pose network decodes in a `Sampling` mode and knows nothing
/// of the critic.)
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Planning {
    /// One prediction in this mode, scored.
    One(Sampling),
    /// `samples` candidates, each scored by the critic: the deterministic plan, then dropout
    /// samples `1..samples` from `seed`; [`critic::Choice`] keeps one.
    Best { seed: u64, samples: u32 },
}

impl Planning {
    /// Predictions this mode makes (and scores).
    pub fn samples(&self) -> usize {
        match *self {
            Planning::One(_) => 1,
            Planning::Best { samples, .. } => samples as usize,
        }
    }
}

impl From<Sampling> for Planning {
    fn from(s: Sampling) -> Self {
        Planning::One(s)
    }
}

/// Result of [`Model::plan`](crate::Model::plan).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct PlanOutput {
    /// Selection, query indices and the number of predictions scored.
    pub rearrange: RearrangeOutput,
    /// Index of the chosen prediction (its score is `scores[best]`).
    pub best: usize,
}

/// The selection's split of the objects into the pose network's inputs.
struct Split<'o> {
    pub selection: SelectionOutput,
    pub query: heapless::Vec<ObjectCloud<'o>, MAX_OBJECTS>,
    pub others: heapless::Vec<ObjectCloud<'o>, MAX_OBJECTS>,
    pub indices: heapless::Vec<u8, MAX_OBJECTS>,
    pub context: heapless::Vec<u8, MAX_OBJECTS>,
    /// Every unselected object (the critic's obstacles); `others` is the part the pose
    /// network sees.
    pub unselected: heapless::Vec<ObjectCloud<'o>, MAX_OBJECTS>,
    pub sentence: [u32; STRUCTURE_SENTENCE],
}

/// Runs the selection and splits `objects` into the pose network's query (selected, input
/// order) and context objects, with the structure sentence (the selection sentence's first
/// 5 tokens).
fn select_split<'o>(
    nets: Nets<'_, '_>,
    arena: &mut [u8],
    objects: &[ObjectCloud<'o>],
    sentence: &[u32; SELECTION_SENTENCE],
) -> Result<Split<'o>, RunError> {
    let pose_cfg = &nets.pose.cfg;
    let selection = selection::run(nets.selection, arena, objects, sentence)?;
    // Checked before any pose work, naming the count that broke the pose network's limit
    // (not the total object count). Unselected objects beyond the context limit are left out
    // by `context_objects`' rule instead.
    let selected = selection.selected.iter().filter(|s| **s).count();
    if selected > pose_cfg.max_objects as usize {
        return Err(RunError::TooManySelected {
            selected: selected as u32,
            max: pose_cfg.max_objects,
        });
    }
    let mut sp = Split {
        selection: SelectionOutput::default(),
        query: heapless::Vec::new(),
        others: heapless::Vec::new(),
        indices: heapless::Vec::new(),
        context: heapless::Vec::new(),
        unselected: heapless::Vec::new(),
        sentence: [0u32; STRUCTURE_SENTENCE],
    };
    let keep = context_objects(
        objects,
        &selection.selected,
        pose_cfg.max_other_objects as usize,
    );
    for (i, (obj, sel)) in objects.iter().zip(selection.selected.iter()).enumerate() {
        if *sel {
            sp.query.push(*obj).map_err(|_| RunError::Internal)?;
            sp.indices.push(i as u8).map_err(|_| RunError::Internal)?;
        } else {
            sp.unselected.push(*obj).map_err(|_| RunError::Internal)?;
            if keep & (1 << i) != 0 {
                sp.others.push(*obj).map_err(|_| RunError::Internal)?;
                sp.context.push(i as u8).map_err(|_| RunError::Internal)?;
            }
        }
    }
    for (d, s) in sp.sentence.iter_mut().zip(sentence.iter()) {
        *d = *s;
    }
    sp.selection = selection;
    Ok(sp)
}

/// Mean of an object's points, summed in point order in f32 (the same bits on every target).
fn centre(o: &ObjectCloud<'_>) -> [f32; 3] {
    let mut c = [0.0f32; 3];
    for p in o.xyz {
        for (s, v) in c.iter_mut().zip(p) {
            *s += *v;
        }
    }
    let n = o.xyz.len().max(1) as f32;
    c.map(|s| s / n)
}

/// Which unselected objects the pose network gets as context, as a bit mask over the input
/// indices (bit `i` for `objects[i]`; `selected[i]` true marks a query object). When at most
/// `max_others` stay unselected, all of them. Otherwise the `max_others` whose centres (mean
/// of their points) are nearest, by squared Euclidean distance, to the reference point: the
/// mean of the selected objects' centres, or of every object's centre when none is
/// selected; equal distances go to the lower index. The context objects the network sees
/// are nearby clutter, where placements could collide, and the rule is the same bits on
/// every target. Objects beyond `selected.len()` or index 31 are never kept.
pub fn context_objects(objects: &[ObjectCloud<'_>], selected: &[bool], max_others: usize) -> u32 {
    let n = objects.len().min(selected.len()).min(32);
    let is_context = |i: usize| selected.get(i).is_some_and(|s| !*s);
    let all = (0..n)
        .filter(|&i| is_context(i))
        .fold(0u32, |m, i| m | 1 << i);
    if all.count_ones() as usize <= max_others {
        return all;
    }
    let mut centres = [[0.0f32; 3]; 32];
    for (c, o) in centres.iter_mut().zip(objects.iter().take(n)) {
        *c = centre(o);
    }
    let centres = centres.get(..n).unwrap_or(&[]);
    let any_selected = (0..n).any(|i| !is_context(i));
    let mut reference = [0.0f32; 3];
    let mut count = 0u32;
    for (i, c) in centres.iter().enumerate() {
        if !any_selected || !is_context(i) {
            for (r, v) in reference.iter_mut().zip(c) {
                *r += *v;
            }
            count += 1;
        }
    }
    let reference = reference.map(|r| r / count.max(1) as f32);
    let d2 = |i: usize| -> f32 {
        centres.get(i).map_or(f32::INFINITY, |c| {
            let d = [
                c[0] - reference[0],
                c[1] - reference[1],
                c[2] - reference[2],
            ];
            d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
        })
    };
    // object i is kept when fewer than `max_others` candidates come before it in the order
    // (distance, index)
    let mut keep = 0u32;
    for i in (0..n).filter(|&i| is_context(i)) {
        let before = (0..n)
            .filter(|&j| j != i && is_context(j))
            .filter(|&j| d2(j).total_cmp(&d2(i)).then(j.cmp(&i)).is_lt())
            .count();
        if before < max_others {
            keep |= 1 << i;
        }
    }
    keep
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(p: &[[f32; 3]]) -> ObjectCloud<'_> {
        ObjectCloud { xyz: p, rgb: None }
    }

    #[test]
    fn context_objects_keeps_the_nearest_unselected_ties_to_the_lower_index() {
        // object 0 selected at the origin; unselected at distances 3, 1, 2, 1, 5, 2 (x axis)
        let pts: [[[f32; 3]; 2]; 7] = [
            [[-0.5, 0.0, 0.0], [0.5, 0.0, 0.0]],
            [[3.0, 0.0, 0.0]; 2],
            [[1.0, 0.0, 0.0]; 2],
            [[0.0, 2.0, 0.0]; 2],
            [[0.0, -1.0, 0.0]; 2],
            [[5.0, 0.0, 0.0]; 2],
            [[-2.0, 0.0, 0.0]; 2],
        ];
        let objs: heapless::Vec<ObjectCloud<'_>, 7> = pts.iter().map(|p| at(p)).collect();
        let mut sel = [false; 7];
        sel[0] = true;
        // 1 and 2 away: objects 2, 4 (distance 1), then 3 and 6 (distance 2): 3 wins the tie
        assert_eq!(context_objects(&objs, &sel, 3), 1 << 2 | 1 << 3 | 1 << 4);
        assert_eq!(
            context_objects(&objs, &sel, 4),
            1 << 2 | 1 << 3 | 1 << 4 | 1 << 6
        );
        // at or under the limit: every unselected object
        assert_eq!(context_objects(&objs, &sel, 6), 0b111_1110);
        assert_eq!(context_objects(&objs, &sel, 0), 0);
        // nothing selected: the nearest to the mean of all centres, (7/7, 1/7, 0)
        let none = [false; 7];
        assert_eq!(context_objects(&objs, &none, 2), 1 << 0 | 1 << 2);
        // two selected objects: their mean centre (4, 0, 0) is the reference
        sel[5] = true;
        sel[0] = false;
        sel[1] = true;
        assert_eq!(context_objects(&objs, &sel, 2), 1 << 0 | 1 << 2);
    }
}
