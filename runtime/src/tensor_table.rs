//! The tensor table of a parsed file as the networks' loaders see it: each tensor found by
//! name, checked against its expected shape and dtype, and returned as a view into the file
//! bytes (weights finite, int8 scales in range).

use crate::error::{LoadError, TensorName};
use crate::format::{
    f32_view, i8_view, u16_view, DType, Header, NetworkKind, Records, TensorEntry,
};
use crate::limits::MAX_INT8_SCALE;
use crate::weights::{tname, TensorSource, Wt};

/// A cursor over `header`'s tensor table.
pub(crate) struct TableSource<'h, 'a> {
    header: &'h Header<'a>,
    cursor: Records<'a, TensorEntry<'a>>,
}

impl<'h, 'a> TableSource<'h, 'a> {
    pub(crate) fn new(header: &'h Header<'a>) -> Self {
        TableSource {
            header,
            cursor: header.tensors(),
        }
    }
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
