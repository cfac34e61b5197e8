//! `Model`: a loaded file and one entry per phase, in the way TFLite Micro's interpreter is
//! a facade over its kernels. `Model::load` parses and checks a `.sfw` file and resolves
//! every tensor in place; [`Model::select`], [`Model::poses`], [`Model::rearrange`] and
//! [`Model::plan`] run the networks of `nets` and the pipeline of `pipeline`.

use crate::arena::{bytes_for, Floats};
use crate::critic::{Score, Table};
use crate::error::{LoadError, RunError, TokenizerError};
use crate::format::{self, Header, NetworkConfig, NetworkKind};
use crate::language::Shape;
use crate::layers::pct::{self, PctDims};
use crate::nets::pose::{self, PoseNet, PoseOutput, PoseRequest, PoseSink};
use crate::nets::selection::{self, SelectionNet, SelectionOutput};
use crate::pipeline::{self, Nets, PlanOutput, Planning, RearrangeOutput};
use crate::sampler::Sampling;
use crate::tensor_table::TableSource;
use crate::tokenizer::Tokenizer;

use crate::nets::SELECTION_SENTENCE;
pub use crate::nets::{ObjectCloud, MAX_OBJECTS};

/// A loaded model file (one or both networks), borrowing the file bytes.
#[derive(Clone)]
pub struct Model<'a> {
    pub(crate) header: Header<'a>,
    pub(crate) selection: Option<SelectionNet<'a>>,
    pub(crate) pose: Option<PoseNet<'a>>,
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
            format::validate_config(cfg)?;
            let mut src = TableSource::new(&header);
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

    /// Pose generation for `req` (its query objects, context, structure sentence, sampling
    /// mode and count, and closed-loop history): `sink(b, &pose)` receives prediction `b`
    /// (`0..`[`PoseRequest::predictions`]) as soon as it is decoded, in order; an error from
    /// `sink` stops the call and is returned. Samples reuse the cached encoder state and are
    /// decoded together in batches as large as the arena holds, up to
    /// [`MAX_BATCH`](crate::nets::pose::MAX_BATCH) (see [`Model::arena_bytes_batched`]), so
    /// memory does not depend on the sample count and the bits do not depend on the arena.
    /// Returns the number of predictions. To fill an array, pass
    /// [`into_slice`](crate::pipeline::into_slice).
    pub fn poses(
        &self,
        arena: &mut [u8],
        req: &PoseRequest<'_, '_>,
        sink: &mut PoseSink<'_>,
    ) -> Result<usize, RunError> {
        pose::run(self.pose_net()?, arena, req, sink)
    }

    /// The whole pipeline, `samples` pose predictions in `mode` handed to `sink` as
    /// [`Model::poses`] does. The structure sentence is the first 5 tokens of the 9-token
    /// selection sentence. Selected objects (logit > 0) become the query objects in input
    /// order, the others the context objects (input order); when more stay unselected than
    /// the pose network's `max_other_objects`, [`context_objects`](crate::context_objects)
    /// chooses which (`RearrangeOutput::context` lists them). With no object selected, only
    /// the structure pose is predicted. Needs a file with both networks.
    pub fn rearrange(
        &self,
        arena: &mut [u8],
        objects: &[ObjectCloud<'_>],
        sentence: &[u32; SELECTION_SENTENCE],
        mode: Sampling,
        samples: usize,
        sink: &mut PoseSink<'_>,
    ) -> Result<RearrangeOutput, RunError> {
        pipeline::rearrange(self.nets()?, arena, objects, sentence, mode, samples, sink)
    }

    /// The whole pipeline with the plan chosen by `planning`: `One(mode)` is
    /// [`Model::rearrange`] with one prediction; `Best { seed, samples }` decodes candidate 0
    /// with dropout off (the `Deterministic` plan) and candidates `1..samples` as
    /// `Sampled { seed }` (candidate `b` is sample `b`'s bits), and keeps the one
    /// [`critic::Choice`](crate::critic::Choice) picks by the critic's scores on `table`: the
    /// deterministic plan unless a sample's physical costs are lower by more than
    /// [`critic::MARGIN`](crate::critic::MARGIN). Every prediction is scored and handed to
    /// `on_score(b, &score)`; `best` receives the chosen prediction. The critic scores
    /// against every unselected object, also those beyond the pose network's context. It
    /// takes no arena, so the arena size is [`Model::arena_bytes`] as ever.
    #[allow(clippy::too_many_arguments)]
    pub fn plan(
        &self,
        arena: &mut [u8],
        objects: &[ObjectCloud<'_>],
        sentence: &[u32; SELECTION_SENTENCE],
        planning: Planning,
        table: &Table,
        on_score: &mut dyn FnMut(usize, &Score) -> Result<(), RunError>,
        best: &mut PoseOutput,
    ) -> Result<PlanOutput, RunError> {
        pipeline::plan(
            self.nets()?,
            arena,
            objects,
            sentence,
            planning,
            table,
            on_score,
            best,
        )
    }

    /// The structure the sentence's `shape` token names, for the critic (`None` when the
    /// file has no vocabulary or the sentence no known shape token).
    pub fn shape_of(&self, sentence: &[u32]) -> Option<Shape> {
        pipeline::shape_of(&self.header, sentence)
    }

    /// Both networks and the vocabulary, for the pipeline (`WrongNetwork` naming the
    /// missing one).
    fn nets(&self) -> Result<Nets<'_, 'a>, RunError> {
        Ok(Nets {
            header: &self.header,
            selection: self.selection.as_ref().ok_or(RunError::WrongNetwork {
                wanted: NetworkKind::Selection,
            })?,
            pose: self.pose_net()?,
        })
    }

    fn pose_net(&self) -> Result<&PoseNet<'a>, RunError> {
        self.pose.as_ref().ok_or(RunError::WrongNetwork {
            wanted: NetworkKind::Pose,
        })
    }

    /// Arena f32 elements peak-used by a selection call with `n` objects (for the tests of
    /// the size computation).
    #[cfg(feature = "test-hooks")]
    pub fn selection_arena_floats(&self, n: usize) -> Option<usize> {
        self.selection
            .as_ref()
            .and_then(|s| selection::arena_floats(&s.cfg, n).ok())
    }

    /// Arena f32 elements a pose call with `nq` query and `no` context objects needs (for the
    /// tests of the size computation).
    #[cfg(feature = "test-hooks")]
    pub fn pose_arena_floats(&self, nq: usize, no: usize) -> Option<usize> {
        self.pose
            .as_ref()
            .and_then(|p| pose::arena_floats(&p.cfg, nq, no).ok())
    }

    /// A tokenizer over this file's vocabulary (fails with `NoVocabulary` if it has none).
    pub fn tokenizer(&self) -> Result<Tokenizer<'a>, TokenizerError> {
        Tokenizer::new(self.header)
    }
}
