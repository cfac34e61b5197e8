//! `Model`: every method of the public API. `Model::load` parses and validates a `.sfw` file
//! and resolves every tensor in place; the calls run the networks of `nets`.

use crate::arena::{bytes_for, Floats};
use crate::critic::{self, Choice, Score, Table};
use crate::error::{LoadError, RunError, TensorName, TokenizerError};
use crate::format::{
    self, f32_view, i8_view, u16_view, DType, Header, NetworkConfig, NetworkKind, Records,
    TensorEntry,
};
use crate::language::Shape;
use crate::layers::pct::{self, PctDims, MAX_CENTRES, MAX_NEIGHBOURS, MAX_POINTS};
use crate::layers::transformer::MAX_SEQ;
use crate::limits::{MAX_FF_DIM, MAX_INT8_SCALE, MAX_POSITION_ROWS, MAX_VOCAB};
use crate::nets::pose::{self, PoseNet, PoseOutput, PoseSink};
use crate::nets::selection::{self, SelectionNet, SelectionOutput};
use crate::pipeline::{context_objects, PlanOutput, Planning, RearrangeOutput, Split};
use crate::sampler::Sampling;
use crate::tokenizer::Tokenizer;
use crate::weights::{tname, TensorSource, Wt, MAX_LAYERS};

pub use crate::nets::{ObjectCloud, D_MODEL, MAX_OBJECTS, SELECTION_SENTENCE, STRUCTURE_SENTENCE};

/// A loaded model file (one or both networks), borrowing the file bytes.
#[derive(Clone)]
pub struct Model<'a> {
    pub(crate) header: Header<'a>,
    pub(crate) selection: Option<SelectionNet<'a>>,
    pub(crate) pose: Option<PoseNet<'a>>,
}

struct TableSource<'h, 'a> {
    header: &'h Header<'a>,
    cursor: Records<'a, TensorEntry<'a>>,
}

impl<'a> TensorSource<'a> for TableSource<'_, 'a> {
    fn take(
        &mut self,
        kind: NetworkKind,
        name: &str,
        shape: &[u32],
    ) -> Result<&'a [f32], LoadError> {
        let e = self.entry(kind, name, shape)?;
        if e.dtype != DType::F32 {
            return Err(LoadError::UnsupportedDtype);
        }
        let v = f32_view(self.header.bytes, e.offset, e.len)?;
        all_finite(v, kind, name)?;
        Ok(v)
    }

    fn take_weight(
        &mut self,
        kind: NetworkKind,
        name: &str,
        shape: &[u32],
    ) -> Result<Wt<'a>, LoadError> {
        let e = self.entry(kind, name, shape)?;
        let b = self.header.bytes;
        Ok(match e.dtype {
            DType::F32 => {
                let v = f32_view(b, e.offset, e.len)?;
                all_finite(v, kind, name)?;
                Wt::f32(v)
            }
            DType::F16 => {
                let v = u16_view(b, e.offset, e.len)?;
                // exponent all ones: infinity or NaN
                if v.iter().any(|h| h & 0x7c00 == 0x7c00) {
                    return Err(LoadError::NonFiniteWeight {
                        network: kind,
                        name: TensorName::new(name),
                    });
                }
                Wt::f16(v)
            }
            DType::I8RowScaled { scales_offset } => {
                let rows = e.shape.dims[0] as u64;
                let scales = f32_view(b, scales_offset, rows * 4)?;
                // a NaN, negative or huge scale would poison every output silently
                if !scales.iter().all(|s| (0.0..=MAX_INT8_SCALE).contains(s)) {
                    return Err(LoadError::ScaleOutOfRange {
                        network: kind,
                        name: TensorName::new(name),
                    });
                }
                Wt::I8 {
                    q: i8_view(b, e.offset, e.len)?,
                    scales,
                }
            }
        })
    }
}

/// Weights are checked once here, so no call can be poisoned by a NaN or infinity in the file.
fn all_finite(v: &[f32], kind: NetworkKind, name: &str) -> Result<(), LoadError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(LoadError::NonFiniteWeight {
            network: kind,
            name: TensorName::new(name),
        })
    }
}

impl<'a> TableSource<'_, 'a> {
    /// The table entry `name`, checked against the expected shape. The search starts after
    /// the previous hit and wraps around once, so a file in canonical order (with any extra
    /// entries between) resolves in one pass over the table, and any order in at most
    /// `n_tensors` (<= `limits::MAX_TENSORS`) steps per tensor.
    fn entry(
        &mut self,
        kind: NetworkKind,
        name: &str,
        shape: &[u32],
    ) -> Result<TensorEntry<'a>, LoadError> {
        let mut it = self.cursor;
        let mut found = None;
        for _ in 0..self.header.file.n_tensors {
            let e = match it.next() {
                Some(e) => e,
                None => {
                    it = self.header.tensors();
                    match it.next() {
                        Some(e) => e,
                        None => break,
                    }
                }
            };
            if e.name == name {
                found = Some(e);
                break;
            }
        }
        let Some(entry) = found else {
            return Err(LoadError::TensorMissing {
                network: kind,
                name: tname(name),
            });
        };
        self.cursor = it;
        let r = (entry.shape.rank as usize).min(4);
        let ok = r == shape.len() && entry.shape.dims.get(..r) == Some(shape);
        if !ok {
            let mut expected = [0u32; 4];
            for (e, s) in expected.iter_mut().zip(shape.iter()) {
                *e = *s;
            }
            return Err(LoadError::TensorShape {
                network: kind,
                name: tname(name),
                expected,
                found: entry.shape.dims,
            });
        }
        Ok(entry)
    }
}

fn unsupported(what: &'static str, value: u32) -> LoadError {
    LoadError::UnsupportedConfig {
        what,
        value: value as u64,
    }
}

/// Checks a network configuration against what this runtime supports.
pub fn validate_config(c: &NetworkConfig) -> Result<(), LoadError> {
    if c.d_model as usize != D_MODEL {
        return Err(unsupported("d_model", c.d_model));
    }
    if c.num_heads == 0 || !c.d_model.is_multiple_of(c.num_heads) {
        return Err(unsupported("num_heads", c.num_heads));
    }
    if c.num_layers == 0 || c.num_layers as usize > MAX_LAYERS {
        return Err(unsupported("num_layers", c.num_layers));
    }
    if c.ff_dim == 0 || c.ff_dim > MAX_FF_DIM {
        return Err(unsupported("ff_dim", c.ff_dim));
    }
    let n = c.num_pts as usize;
    if n == 0 || n > MAX_POINTS {
        return Err(unsupported("num_pts", c.num_pts));
    }
    let [s1, s2] = c.pct_samples;
    let [k1, k2] = c.pct_neighbours;
    if s1 == 0 || s1 as usize > MAX_CENTRES || s1 > c.num_pts {
        return Err(unsupported("pct_samples[0]", s1));
    }
    if s2 == 0 || s2 > s1 || s2 as usize > MAX_SEQ.max(MAX_CENTRES) {
        return Err(unsupported("pct_samples[1]", s2));
    }
    if k1 == 0 || k1 as usize > MAX_NEIGHBOURS || k1 > c.num_pts {
        return Err(unsupported("pct_neighbours[0]", k1));
    }
    if k2 == 0 || k2 as usize > MAX_NEIGHBOURS || k2 > s1 {
        return Err(unsupported("pct_neighbours[1]", k2));
    }
    for (what, p) in [
        ("structure_dropout (f32 bits)", c.structure_dropout),
        ("object_dropout (f32 bits)", c.object_dropout),
        ("encoder_dropout (f32 bits)", c.encoder_dropout),
    ] {
        if !(0.0..1.0).contains(&p) {
            // the rate as found, NaN and sign included: its bit pattern
            return Err(unsupported(what, p.to_bits()));
        }
    }
    if c.vocab_size == 0 || c.vocab_size > MAX_VOCAB {
        return Err(unsupported("vocab_size", c.vocab_size));
    }
    if c.max_objects == 0 || c.max_objects as usize > MAX_OBJECTS {
        return Err(unsupported("max_objects", c.max_objects));
    }
    if c.max_other_objects as usize > MAX_OBJECTS {
        return Err(unsupported("max_other_objects", c.max_other_objects));
    }
    if c.position_rows > MAX_POSITION_ROWS {
        return Err(unsupported("position_rows", c.position_rows));
    }
    match c.kind {
        NetworkKind::Selection => {
            if c.sentence_len as usize != SELECTION_SENTENCE {
                return Err(unsupported("sentence_len", c.sentence_len));
            }
            if c.position_rows < c.max_objects.max(c.sentence_len) {
                return Err(unsupported("position_rows", c.position_rows));
            }
        }
        NetworkKind::Pose => {
            if c.sentence_len as usize != STRUCTURE_SENTENCE {
                return Err(unsupported("sentence_len", c.sentence_len));
            }
            if c.position_rows < c.max_objects.max(c.sentence_len).max(c.max_other_objects) {
                return Err(unsupported("position_rows", c.position_rows));
            }
            let src = c.sentence_len + c.max_objects + c.max_other_objects;
            if src as usize > MAX_SEQ {
                return Err(unsupported("source length", src));
            }
        }
    }
    Ok(())
}

impl core::fmt::Debug for Model<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Model")
            .field("header", &self.header)
            .field("selection", &self.selection.as_ref().map(|s| s.cfg))
            .field("pose", &self.pose.as_ref().map(|p| p.cfg))
            .finish()
    }
}

impl<'a> Model<'a> {
    /// Parses, checks (magic, version, CRC, header, configuration limits, every tensor's
    /// presence, shape, bounds, alignment and non-overlap, every weight finite, int8 scales in
    /// range) and resolves all weights in place. `bytes` must be 4-byte aligned.
    pub fn load(bytes: &'a [u8]) -> Result<Model<'a>, LoadError> {
        let header = format::parse(bytes)?;
        let mut selection = None;
        let mut pose = None;
        for cfg in header.networks.iter().flatten() {
            validate_config(cfg)?;
            let mut src = TableSource {
                header: &header,
                cursor: header.tensors(),
            };
            match cfg.kind {
                NetworkKind::Selection => {
                    let w = selection::SelectionW::load(&mut src, cfg)?;
                    selection = Some(SelectionNet { cfg: *cfg, w });
                }
                NetworkKind::Pose => {
                    let w = pose::PoseW::load(&mut src, cfg)?;
                    pose = Some(PoseNet { cfg: *cfg, w });
                }
            }
        }
        Ok(Model {
            header,
            selection,
            pose,
        })
    }

    /// The parsed header (configuration, vocabulary, tensor table).
    pub fn header(&self) -> &Header<'a> {
        &self.header
    }

    /// The selection network's configuration, if the file has one.
    pub fn selection_config(&self) -> Option<&NetworkConfig> {
        self.selection.as_ref().map(|s| &s.cfg)
    }

    /// The pose network's configuration, if the file has one.
    pub fn pose_config(&self) -> Option<&NetworkConfig> {
        self.pose.as_ref().map(|s| &s.cfg)
    }

    /// Bytes of working memory that suffice for every call on this model with inputs up to
    /// the configured maxima (any buffer alignment; 3 fewer bytes suffice if 4-byte aligned).
    pub fn arena_bytes(&self) -> usize {
        let mut f = Floats(0);
        if let Some(s) = &self.selection {
            f = f.max(Floats(
                selection::arena_floats(&s.cfg, s.cfg.max_objects as usize)
                    .unwrap_or(usize::MAX / 8),
            ));
        }
        if let Some(p) = &self.pose {
            let need = pose::arena_floats(
                &p.cfg,
                p.cfg.max_objects as usize,
                p.cfg.max_other_objects as usize,
            );
            f = f.max(Floats(need.unwrap_or(usize::MAX / 8)));
        }
        bytes_for(f.0).unwrap_or(usize::MAX)
    }

    /// [`Model::arena_bytes`] with room to decode `batch` pose samples together (at most
    /// `pose::MAX_BATCH`): a pose call uses the largest batch its arena holds, reading each
    /// decoder weight once per step for the whole batch. The results are the same bits
    /// whatever the batch.
    pub fn arena_bytes_batched(&self, batch: usize) -> usize {
        let base = self.arena_bytes();
        match &self.pose {
            Some(p) => pose::arena_floats_batch(
                &p.cfg,
                p.cfg.max_objects as usize,
                p.cfg.max_other_objects as usize,
                batch,
            )
            .and_then(bytes_for)
            .map_or(usize::MAX, |b| b.max(base)),
            None => base,
        }
    }

    /// Runs one network's point cloud transformer on one object (contract §2): the object's
    /// centre and 256-d feature. The pipeline calls this once per object; it is public for
    /// benchmarks and for firmware that caches object features between instructions.
    pub fn encode_object(
        &self,
        arena: &mut [u8],
        kind: NetworkKind,
        object: &ObjectCloud<'_>,
    ) -> Result<pct::Encoded, RunError> {
        let (cfg, w) = match kind {
            NetworkKind::Selection => self.selection.as_ref().map(|n| (&n.cfg, &n.w.pct)),
            NetworkKind::Pose => self.pose.as_ref().map(|n| (&n.cfg, &n.w.pct)),
        }
        .ok_or(RunError::WrongNetwork { wanted: kind })?;
        let pd = PctDims::of(cfg);
        pct::validate(0, object.xyz, object.rgb, &pd, cfg.use_rgb)?;
        let floats = pct::scratch_floats(&pd)?;
        let storage = crate::arena::as_f32_storage(arena, floats)?;
        let peak = core::cell::Cell::new(0);
        let mut a = crate::arena::Arena::new(storage, &peak);
        let e = pct::encode(w, &pd, object.xyz, object.rgb, &mut a)?;
        if !(e
            .center
            .iter()
            .chain(e.feature.iter())
            .all(|v| v.is_finite()))
        {
            return Err(RunError::NonFiniteOutput);
        }
        Ok(e)
    }

    /// Runs the selection network: which of `objects` does the 9-token `sentence` refer to.
    /// `arena` must hold at least [`Model::arena_bytes`] (checked up front).
    pub fn select(
        &self,
        arena: &mut [u8],
        objects: &[ObjectCloud<'_>],
        sentence: &[u32; SELECTION_SENTENCE],
    ) -> Result<SelectionOutput, RunError> {
        let net = self.selection.as_ref().ok_or(RunError::WrongNetwork {
            wanted: NetworkKind::Selection,
        })?;
        selection::run(net, arena, objects, sentence)
    }

    /// Arena f32 elements peak-used by a selection call (for tests of the size computation).
    #[doc(hidden)]
    pub fn selection_arena_floats(&self, n: usize) -> Option<usize> {
        self.selection
            .as_ref()
            .and_then(|s| selection::arena_floats(&s.cfg, n).ok())
    }

    /// [`Model::generate_poses_with`] decoding `batch` samples together instead of the
    /// file's batch: every batch gives the same bits, which the tests check through this.
    #[doc(hidden)]
    #[allow(clippy::too_many_arguments)]
    pub fn generate_poses_batched(
        &self,
        arena: &mut [u8],
        query: &[ObjectCloud<'_>],
        others: &[ObjectCloud<'_>],
        sentence: &[u32; STRUCTURE_SENTENCE],
        mode: Sampling,
        samples: usize,
        sink: &mut PoseSink<'_>,
        batch: usize,
    ) -> Result<usize, RunError> {
        pose::run_batched(
            self.pose_net()?,
            arena,
            query,
            others,
            sentence,
            mode,
            samples,
            sink,
            Some(batch),
            false,
        )
    }

    fn pose_net(&self) -> Result<&PoseNet<'a>, RunError> {
        self.pose.as_ref().ok_or(RunError::WrongNetwork {
            wanted: NetworkKind::Pose,
        })
    }

    /// Deterministic pose generation (dropout off) for `query` objects (decoding order),
    /// with `others` as context and the 5-token structure sentence.
    pub fn generate_poses(
        &self,
        arena: &mut [u8],
        query: &[ObjectCloud<'_>],
        others: &[ObjectCloud<'_>],
        sentence: &[u32; STRUCTURE_SENTENCE],
    ) -> Result<PoseOutput, RunError> {
        let mut o = PoseOutput::default();
        pose::run(
            self.pose_net()?,
            arena,
            query,
            others,
            sentence,
            Sampling::Deterministic,
            1,
            &mut |_, p| {
                o.clone_from(p);
                Ok(())
            },
        )?;
        Ok(o)
    }

    /// Pose generation in the given mode; `Sampled` fills every element of `out` (sample `b`
    /// = `out[b]`, B = `out.len()`; samples reuse the cached encoder state and are decoded
    /// together in batches as large as the arena holds, up to 8 (see
    /// [`Model::arena_bytes_batched`]), so memory does not depend on B and the bits do not
    /// depend on the arena). `Deterministic` fills `out[0]`.
    /// Returns the number of outputs written.
    pub fn generate_poses_into(
        &self,
        arena: &mut [u8],
        query: &[ObjectCloud<'_>],
        others: &[ObjectCloud<'_>],
        sentence: &[u32; STRUCTURE_SENTENCE],
        mode: Sampling,
        out: &mut [PoseOutput],
    ) -> Result<usize, RunError> {
        let n = out.len();
        pose::run(
            self.pose_net()?,
            arena,
            query,
            others,
            sentence,
            mode,
            n,
            &mut |b, p| {
                out.get_mut(b).ok_or(RunError::Internal)?.clone_from(p);
                Ok(())
            },
        )
    }

    /// [`Model::generate_poses_into`] without an output array: `sink(b, &pose)` receives
    /// sample `b` (0..`samples`; `Deterministic` gives one) as soon as it is decoded, so a
    /// caller with its own output layout (the C ABI) needs no `PoseOutput` per sample.
    /// An error from `sink` stops the call and is returned.
    #[allow(clippy::too_many_arguments)]
    pub fn generate_poses_with(
        &self,
        arena: &mut [u8],
        query: &[ObjectCloud<'_>],
        others: &[ObjectCloud<'_>],
        sentence: &[u32; STRUCTURE_SENTENCE],
        mode: Sampling,
        samples: usize,
        sink: &mut PoseSink<'_>,
    ) -> Result<usize, RunError> {
        pose::run(
            self.pose_net()?,
            arena,
            query,
            others,
            sentence,
            mode,
            samples,
            sink,
        )
    }

    /// Arena f32 elements a pose call needs (for tests of the size computation).
    #[doc(hidden)]
    pub fn pose_arena_floats(&self, nq: usize, no: usize) -> Option<usize> {
        self.pose
            .as_ref()
            .and_then(|p| pose::arena_floats(&p.cfg, nq, no).ok())
    }

    /// Runs the whole pipeline. The structure sentence is the first 5 tokens of the 9-token
    /// selection sentence. Selected objects (logit > 0) become the query objects in input
    /// order, the others the context objects (input order); when more stay unselected than
    /// the pose network's `max_other_objects`, [`context_objects`]
    /// chooses which (`RearrangeOutput::context` lists them). With no object selected, only
    /// the structure pose is predicted. Needs a file with both networks.
    pub fn rearrange(
        &self,
        arena: &mut [u8],
        objects: &[ObjectCloud<'_>],
        sentence: &[u32; SELECTION_SENTENCE],
        mode: Sampling,
        out: &mut [PoseOutput],
    ) -> Result<RearrangeOutput, RunError> {
        let n = out.len();
        self.rearrange_with(arena, objects, sentence, mode, n, &mut |b, p| {
            out.get_mut(b).ok_or(RunError::Internal)?.clone_from(p);
            Ok(())
        })
    }

    /// [`Model::rearrange`] handing each of `samples` pose predictions to `sink` (see
    /// [`Model::generate_poses_with`]) instead of writing an array.
    pub fn rearrange_with(
        &self,
        arena: &mut [u8],
        objects: &[ObjectCloud<'_>],
        sentence: &[u32; SELECTION_SENTENCE],
        mode: Sampling,
        samples: usize,
        sink: &mut PoseSink<'_>,
    ) -> Result<RearrangeOutput, RunError> {
        let sp = self.select_split(arena, objects, sentence)?;
        let samples = self.generate_poses_with(
            arena,
            &sp.query,
            &sp.others,
            &sp.sentence,
            mode,
            samples,
            sink,
        )?;
        Ok(RearrangeOutput {
            selection: sp.selection,
            query: sp.indices,
            context: sp.context,
            samples,
        })
    }

    /// Selection, then the selected objects as queries (input order) and the rest as
    /// context, checked against the pose network's limits before any pose work.
    fn select_split<'o>(
        &self,
        arena: &mut [u8],
        objects: &[ObjectCloud<'o>],
        sentence: &[u32; SELECTION_SENTENCE],
    ) -> Result<Split<'o>, RunError> {
        let pose_cfg = self.pose_config().ok_or(RunError::WrongNetwork {
            wanted: NetworkKind::Pose,
        })?;
        let selection = self.select(arena, objects, sentence)?;
        // Checked before any pose work, naming the count that broke the pose network's
        // limit (not the total object count). Unselected objects beyond the context limit
        // are left out by `context_objects`' rule instead.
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

    /// The structure the sentence's `shape` token names, for the critic (`None` when the
    /// file has no vocabulary or the sentence no known shape token).
    pub fn shape_of(&self, sentence: &[u32]) -> Option<Shape> {
        for &id in sentence {
            let Some(value) = self
                .header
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

    /// The whole pipeline with the plan chosen by `planning`: `One(mode)` is
    /// [`Model::rearrange`] with one prediction; `Best { seed, samples }` decodes candidate 0
    /// with dropout off (the `Deterministic` plan) and candidates `1..samples` as
    /// `Sampled { seed }` (candidate `b` is sample `b`'s bits), and keeps the one
    /// [`critic::Choice`] picks by the critic's scores on `table`: the deterministic plan
    /// unless a sample has physical costs lower by more than [`critic::MARGIN`]. Every prediction is scored: `scores[b]` for sample `b` (`scores.len()` >= the
    /// samples, else `OutputTooSmall`); `best` receives the chosen prediction. The critic
    /// scores against every unselected object, also those beyond the pose network's context
    /// ([`context_objects`]). The critic
    /// takes no arena (see its module), so the arena size is [`Model::arena_bytes`] as ever.
    #[allow(clippy::too_many_arguments)]
    pub fn plan(
        &self,
        arena: &mut [u8],
        objects: &[ObjectCloud<'_>],
        sentence: &[u32; SELECTION_SENTENCE],
        planning: Planning,
        table: &Table,
        scores: &mut [Score],
        best: &mut PoseOutput,
    ) -> Result<PlanOutput, RunError> {
        let n = planning.samples();
        if scores.len() < n {
            return Err(RunError::OutputTooSmall {
                needed: u32::try_from(n).unwrap_or(u32::MAX),
                given: u32::try_from(scores.len()).unwrap_or(u32::MAX),
            });
        }
        self.plan_with(
            arena,
            objects,
            sentence,
            planning,
            table,
            &mut |b, s| {
                *scores.get_mut(b).ok_or(RunError::Internal)? = *s;
                Ok(())
            },
            best,
        )
    }

    /// [`Model::plan`] handing each sample's score to `on_score(b, &score)` instead of
    /// writing an array (the C ABI's own layout). `samples` 0 is `OutputTooSmall`.
    #[allow(clippy::too_many_arguments)]
    pub fn plan_with(
        &self,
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
        let sp = self.select_split(arena, objects, sentence)?;
        let shape = self.shape_of(&sp.sentence);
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
        let net = self.pose_net()?;
        let (q, o, st) = (&sp.query, &sp.others, &sp.sentence);
        let n = match planning {
            Planning::One(mode) => pose::run(net, arena, q, o, st, mode, samples, &mut sink)?,
            Planning::Best { seed, .. } => {
                pose::run_anchored(net, arena, q, o, st, seed, samples, &mut sink)?
            }
        };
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

    /// A tokenizer over this file's vocabulary (fails with `NoVocabulary` if it has none).
    pub fn tokenizer(&self) -> Result<Tokenizer<'a>, TokenizerError> {
        Tokenizer::new(self.header)
    }
}
