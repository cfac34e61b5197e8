//! `structformer._native`: the runtime's calls for the Python package (`structformer/`, which
//! wraps them in numpy arrays and typed exceptions).
//!
//! The boundary is deliberately plain: clouds arrive as bytes of native-endian float32
//! (`numpy.ndarray.tobytes()` of a C-contiguous `(n, 3)` array) and results leave as Python
//! lists and floats, so the module needs no numpy C API and one abi3 wheel serves every CPython
//! from 3.8. A `Model` owns the model bytes and the arena, sized once by
//! `Model::arena_bytes`; every call reuses them, and the interpreter lock is released while
//! the networks run.

mod resample;

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use structformer_runtime::language::{self, Query};
use structformer_runtime::{
    into_slice, Error, Model, ObjectCloud, PoseOutput, PoseRequest, Sampling, MAX_OBJECTS,
};

/// A loaded model and the bytes it borrows.
///
/// `Model<'a>` borrows the file bytes (weights are used in place). The bytes live in a boxed
/// slice owned by the same struct: its heap block never moves or changes while the struct
/// lives, and `model` is declared first, so it is dropped before `bytes`.
struct Loaded {
    model: Model<'static>,
    _bytes: Box<[u32]>,
}

impl Loaded {
    fn new(data: &[u8]) -> Result<Loaded, Error> {
        // u32 storage: the runtime needs 4-byte-aligned model bytes
        let mut words = vec![0u32; data.len().div_ceil(4)].into_boxed_slice();
        for (w, c) in words.iter_mut().zip(data.chunks(4)) {
            let mut b = [0u8; 4];
            b[..c.len()].copy_from_slice(c);
            *w = u32::from_ne_bytes(b);
        }
        // SAFETY: the slice covers `data.len()` initialised bytes of the boxed block, which
        // stays at its address, unmodified, until `Loaded` is dropped; `model` (the only
        // holder of the slice) is dropped first, and the `'static` never leaves this struct
        // (every method hands out owned copies of results).
        let bytes: &'static [u8] =
            unsafe { core::slice::from_raw_parts(words.as_ptr().cast::<u8>(), data.len()) };
        let model = Model::load(bytes)?;
        Ok(Loaded {
            model,
            _bytes: words,
        })
    }
}

/// Raises the exception class of `structformer.errors` for a runtime error: `LoadError`,
/// `RunError` or `TokenizerError`, with the error's stable code and variant name.
fn raise(py: Python<'_>, e: Error) -> PyErr {
    let class = match e {
        Error::Load(_) => "LoadError",
        Error::Run(_) => "RunError",
        Error::Tokenizer(_) => "TokenizerError",
        _ => "StructFormerError",
    };
    let debug = format!("{e:?}");
    // `Run(PointCount { object: 0, .. })` -> `PointCount`
    let inner = debug.split_once('(').map_or(debug.as_str(), |(_, r)| r);
    let variant: String = inner.chars().take_while(|c| c.is_alphanumeric()).collect();
    let made = py
        .import_bound("structformer.errors")
        .and_then(|m| m.getattr(class))
        .and_then(|c| c.call1((e.to_string(), e.code(), variant)));
    match made {
        Ok(exc) => PyErr::from_value_bound(exc),
        Err(err) => err,
    }
}

/// Points (or colours) from native-endian float32 bytes, three per point.
fn triples(what: &str, object: usize, b: &[u8]) -> PyResult<Vec<[f32; 3]>> {
    if b.len() % 12 != 0 {
        return Err(PyValueError::new_err(format!(
            "object {object}: {what} bytes are not a whole number of float32 triples"
        )));
    }
    Ok(b.chunks_exact(12)
        .map(|c| {
            let f = |k: usize| f32::from_ne_bytes([c[k], c[k + 1], c[k + 2], c[k + 3]]);
            [f(0), f(4), f(8)]
        })
        .collect())
}

/// One object's points and optional colours, owned.
struct Cloud {
    xyz: Vec<[f32; 3]>,
    rgb: Option<Vec<[f32; 3]>>,
}

fn clouds(objects: Vec<(Vec<u8>, Option<Vec<u8>>)>, first: usize) -> PyResult<Vec<Cloud>> {
    objects
        .into_iter()
        .enumerate()
        .map(|(i, (xyz, rgb))| {
            Ok(Cloud {
                xyz: triples("point", first + i, &xyz)?,
                rgb: rgb.map(|c| triples("colour", first + i, &c)).transpose()?,
            })
        })
        .collect()
}

fn borrowed(c: &[Cloud]) -> Vec<ObjectCloud<'_>> {
    c.iter()
        .map(|c| ObjectCloud {
            xyz: &c.xyz,
            rgb: c.rgb.as_deref(),
        })
        .collect()
}

fn sampling(seed: Option<u64>) -> Sampling {
    match seed {
        None => Sampling::Deterministic,
        Some(seed) => Sampling::Sampled { seed },
    }
}

/// A prediction as a dict of lists: `structure` (12), `objects` (k x 12), `rotation`
/// (k x 3 x 3), `translation` (k x 3), `centroids` (k x 3), `top_down` (k x (from, to, yaw)).
fn pose_dict<'py>(py: Python<'py>, p: &PoseOutput) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new_bound(py);
    d.set_item("structure", p.structure.to_vec())?;
    d.set_item(
        "objects",
        p.objects.iter().map(|o| o.to_vec()).collect::<Vec<_>>(),
    )?;
    d.set_item(
        "rotation",
        p.world
            .iter()
            .map(|w| w.rotation.to_vec())
            .collect::<Vec<_>>(),
    )?;
    d.set_item(
        "translation",
        p.world
            .iter()
            .map(|w| w.translation.to_vec())
            .collect::<Vec<_>>(),
    )?;
    d.set_item(
        "centroids",
        p.centroids.iter().map(|c| c.to_vec()).collect::<Vec<_>>(),
    )?;
    let moves: Vec<(Vec<f32>, Vec<f32>, f32)> = p
        .objects
        .iter()
        .zip(p.centroids.iter())
        .map(|(o, c)| {
            let (from, to, yaw) = firmware_proto::motion::move_by(&p.structure, o, *c);
            (from.to_vec(), to.to_vec(), yaw)
        })
        .collect();
    d.set_item("top_down", moves)?;
    Ok(d)
}

/// The network configuration as a dict (`None` for a network the file lacks).
fn config<'py>(
    py: Python<'py>,
    c: Option<&structformer_runtime::NetworkConfig>,
) -> PyResult<Option<Bound<'py, PyDict>>> {
    let Some(c) = c else { return Ok(None) };
    let d = PyDict::new_bound(py);
    d.set_item("num_pts", c.num_pts)?;
    d.set_item("max_objects", c.max_objects)?;
    d.set_item("max_other_objects", c.max_other_objects)?;
    d.set_item("use_rgb", c.use_rgb)?;
    d.set_item("num_layers", c.num_layers)?;
    d.set_item("vocab_size", c.vocab_size)?;
    Ok(Some(d))
}

/// A loaded `.sfw` model and its arena.
#[pyclass(module = "structformer._native")]
struct NativeModel {
    loaded: Loaded,
    arena: Vec<u8>,
}

#[pymethods]
impl NativeModel {
    /// Loads and checks the model file's bytes; raises `LoadError`.
    #[new]
    fn new(py: Python<'_>, data: &[u8]) -> PyResult<Self> {
        let loaded = Loaded::new(data).map_err(|e| raise(py, e))?;
        let arena = vec![0u8; loaded.model.arena_bytes()];
        Ok(NativeModel { loaded, arena })
    }

    /// Bytes of the arena this object owns.
    #[getter]
    fn arena_bytes(&self) -> usize {
        self.arena.len()
    }

    #[getter]
    fn selection_config<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        config(py, self.loaded.model.selection_config())
    }

    #[getter]
    fn pose_config<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        config(py, self.loaded.model.pose_config())
    }

    /// The file's token list (`PAD` first); a token's id is its index.
    fn vocabulary(&self) -> Vec<String> {
        self.loaded
            .model
            .header()
            .tokens()
            .map(String::from)
            .collect()
    }

    /// Selection: `(logits, selected)` for the objects (`(xyz bytes, rgb bytes or None)`)
    /// and the 9 token ids.
    fn select(
        &mut self,
        py: Python<'_>,
        objects: Vec<(Vec<u8>, Option<Vec<u8>>)>,
        sentence: [u32; 9],
    ) -> PyResult<(Vec<f32>, Vec<bool>)> {
        let c = clouds(objects, 0)?;
        let NativeModel { loaded, arena } = self;
        let out = py
            .allow_threads(|| loaded.model.select(arena, &borrowed(&c), &sentence))
            .map_err(|e| raise(py, e.into()))?;
        Ok((out.logits.to_vec(), out.selected.to_vec()))
    }

    /// Poses of the `query` objects (decoding order) with `others` as context and the 5
    /// structure token ids: one prediction with `seed` None (dropout off), else `samples`
    /// dropout samples from `seed`. A list of pose dicts.
    #[pyo3(signature = (query, others, sentence, seed=None, samples=1))]
    fn poses<'py>(
        &mut self,
        py: Python<'py>,
        query: Vec<(Vec<u8>, Option<Vec<u8>>)>,
        others: Vec<(Vec<u8>, Option<Vec<u8>>)>,
        sentence: [u32; 5],
        seed: Option<u64>,
        samples: usize,
    ) -> PyResult<Bound<'py, PyList>> {
        let nq = query.len();
        let (q, o) = (clouds(query, 0)?, clouds(others, nq)?);
        let mode = sampling(seed);
        let n = if seed.is_none() { 1 } else { samples };
        let mut outs = vec![PoseOutput::default(); n];
        let NativeModel { loaded, arena } = self;
        let written = py
            .allow_threads(|| {
                let (q, o) = (borrowed(&q), borrowed(&o));
                let req = PoseRequest::new(&q, &o, &sentence).sampling(mode, n);
                loaded.model.poses(arena, &req, &mut into_slice(&mut outs))
            })
            .map_err(|e| raise(py, e.into()))?;
        let list = PyList::empty_bound(py);
        for p in outs.iter().take(written) {
            list.append(pose_dict(py, p)?)?;
        }
        Ok(list)
    }

    /// The whole pipeline (selection, then poses of the selected objects in input order with
    /// the rest as context), dropout off: `(logits, selected, query indices, pose dict)`.
    #[allow(clippy::type_complexity)]
    fn rearrange<'py>(
        &mut self,
        py: Python<'py>,
        objects: Vec<(Vec<u8>, Option<Vec<u8>>)>,
        sentence: [u32; 9],
    ) -> PyResult<(Vec<f32>, Vec<bool>, Vec<u8>, Bound<'py, PyDict>)> {
        let c = clouds(objects, 0)?;
        let mut outs = [PoseOutput::default()];
        let NativeModel { loaded, arena } = self;
        let r = py
            .allow_threads(|| {
                loaded.model.rearrange(
                    arena,
                    &borrowed(&c),
                    &sentence,
                    Sampling::Deterministic,
                    1,
                    &mut into_slice(&mut outs),
                )
            })
            .map_err(|e| raise(py, e.into()))?;
        Ok((
            r.selection.logits.to_vec(),
            r.selection.selected.to_vec(),
            r.query.to_vec(),
            pose_dict(py, &outs[0])?,
        ))
    }
}

/// Parses an English instruction with the runtime's parser: a dict of vocabulary tokens
/// (`shape`, `radius`, `position_x`, `position_y`, `rotation`, `query`, and `anchor` with
/// `class`, `color`, `material`), `None` where the sentence does not say. Raises
/// `InstructionError` with the parser's message.
#[pyfunction]
fn parse<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyDict>> {
    let p = match language::parse(text) {
        Ok(p) => p,
        Err(e) => {
            let exc = py
                .import_bound("structformer.errors")?
                .getattr("InstructionError")?
                .call1((e.to_string(),))?;
            return Err(PyErr::from_value_bound(exc));
        }
    };
    let d = PyDict::new_bound(py);
    d.set_item("shape", p.shape_token())?;
    d.set_item("radius", p.radius_token())?;
    d.set_item("position_x", p.position_x_token())?;
    d.set_item("position_y", p.position_y_token())?;
    d.set_item("rotation", p.rotation_token())?;
    d.set_item("query", p.query.map(Query::token))?;
    let a = PyDict::new_bound(py);
    a.set_item("class", p.anchor.class.map(|c| c.token()))?;
    a.set_item("color", p.anchor.color.map(|c| c.token()))?;
    a.set_item("material", p.anchor.material.map(|m| m.token()))?;
    d.set_item("anchor", a)?;
    Ok(d)
}

/// The indices of the `num_pts` points to keep of an object of `n` points, as
/// `firmware-sim plan` resamples object `index` with `seed`.
#[pyfunction]
fn resample_indices(n: usize, num_pts: usize, seed: u64, index: usize) -> Vec<usize> {
    resample::indices(n, num_pts, seed, index)
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<NativeModel>()?;
    m.add_function(wrap_pyfunction!(parse, m)?)?;
    m.add_function(wrap_pyfunction!(resample_indices, m)?)?;
    m.add("MAX_OBJECTS", MAX_OBJECTS)?;
    m.add("VERSION", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
