//! Minimal reader for the zip archives that `torch.save` writes.
//!
//! Hand-written rather than the `zip` crate: current `zip` releases need a newer
//! Rust than this workspace's MSRV (1.85), and torch only ever writes *stored*
//! (uncompressed) entries, so all we need is the central directory (with its zip64
//! variants), bounds checks and a CRC check. Compressed or encrypted entries are
//! rejected with a clear error instead of being half-supported.

use std::collections::HashMap;

use super::CheckpointError;

const EOCD_SIG: u32 = 0x0605_4b50;
const ZIP64_LOCATOR_SIG: u32 = 0x0706_4b50;
const ZIP64_EOCD_SIG: u32 = 0x0606_4b50;
const CENTRAL_SIG: u32 = 0x0201_4b50;
const LOCAL_SIG: u32 = 0x0403_4b50;
const EOCD_LEN: usize = 22;
const CENTRAL_LEN: usize = 46;
const LOCAL_LEN: usize = 30;

/// One stored entry, located but not yet checked.
#[derive(Debug, Clone)]
struct Entry {
    method: u16,
    flags: u16,
    crc32: u32,
    compressed_size: u64,
    size: u64,
    local_offset: u64,
}

/// An opened archive: entry names mapped to their central-directory records.
#[derive(Debug)]
pub struct Archive<'a> {
    bytes: &'a [u8],
    entries: HashMap<String, Entry>,
    names: Vec<String>,
}

fn bad(msg: impl Into<String>) -> CheckpointError {
    CheckpointError::Zip(msg.into())
}

/// Little-endian field reader that fails instead of panicking.
struct Cursor<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    fn at(buf: &'a [u8], pos: usize) -> Self {
        Cursor { buf, pos }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], CheckpointError> {
        let end = self
            .pos
            .checked_add(n)
            .ok_or_else(|| bad("offset overflow"))?;
        let s = self
            .buf
            .get(self.pos..end)
            .ok_or_else(|| bad("record runs past the end of the file"))?;
        self.pos = end;
        Ok(s)
    }
    fn u16(&mut self) -> Result<u16, CheckpointError> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    fn u32(&mut self) -> Result<u32, CheckpointError> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Result<u64, CheckpointError> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
}

fn to_usize(v: u64) -> Result<usize, CheckpointError> {
    usize::try_from(v).map_err(|_| bad("offset does not fit in memory"))
}

/// Where the central directory is and how many entries it claims.
struct Directory {
    offset: u64,
    size: u64,
    count: u64,
}

fn find_directory(bytes: &[u8]) -> Result<Directory, CheckpointError> {
    if bytes.len() < EOCD_LEN {
        return Err(bad("file too short for a zip archive"));
    }
    // The EOCD record sits at the end, followed by a comment of at most 64 KiB.
    let lowest = bytes.len().saturating_sub(EOCD_LEN + 0xFFFF);
    let sig = EOCD_SIG.to_le_bytes();
    let mut eocd = None;
    let mut end = bytes.len() - EOCD_LEN + 4; // exclusive end of the signature search
    while let Some(i) = bytes[lowest..end].windows(4).rposition(|w| w == sig) {
        let pos = lowest + i;
        // The comment must end exactly at the end of the file.
        let comment_len = u16::from_le_bytes([bytes[pos + 20], bytes[pos + 21]]) as usize;
        if pos + EOCD_LEN + comment_len == bytes.len() {
            eocd = Some(pos);
            break;
        }
        end = pos + 3;
    }
    let pos = eocd.ok_or_else(|| {
        bad("end-of-central-directory record not found (not a zip file, or truncated)")
    })?;
    let mut c = Cursor::at(bytes, pos + 4);
    let disk = c.u16()?;
    let cd_disk = c.u16()?;
    let _entries_here = c.u16()?;
    let count = c.u16()?;
    let size = c.u32()?;
    let offset = c.u32()?;
    if count == 0xFFFF || size == 0xFFFF_FFFF || offset == 0xFFFF_FFFF {
        return find_zip64_directory(bytes, pos);
    }
    if disk != 0 || cd_disk != 0 {
        return Err(bad("multi-disk archives are not supported"));
    }
    Ok(Directory {
        offset: offset.into(),
        size: size.into(),
        count: count.into(),
    })
}

fn find_zip64_directory(bytes: &[u8], eocd: usize) -> Result<Directory, CheckpointError> {
    let loc = eocd
        .checked_sub(20)
        .ok_or_else(|| bad("zip64 locator missing"))?;
    let mut c = Cursor::at(bytes, loc);
    if c.u32()? != ZIP64_LOCATOR_SIG {
        return Err(bad("zip64 locator missing"));
    }
    let _disk = c.u32()?;
    let rec = to_usize(c.u64()?)?;
    let mut c = Cursor::at(bytes, rec);
    if c.u32()? != ZIP64_EOCD_SIG {
        return Err(bad("zip64 end-of-central-directory record not found"));
    }
    let _rec_size = c.u64()?;
    let _made_by = c.u16()?;
    let _needed = c.u16()?;
    let disk = c.u32()?;
    let cd_disk = c.u32()?;
    let _entries_here = c.u64()?;
    let count = c.u64()?;
    let size = c.u64()?;
    let offset = c.u64()?;
    if disk != 0 || cd_disk != 0 {
        return Err(bad("multi-disk archives are not supported"));
    }
    Ok(Directory {
        offset,
        size,
        count,
    })
}

/// Applies the zip64 extended-information extra field (id 1): it holds, in this
/// order, only those values whose 32-bit field is saturated.
fn apply_zip64_extra(
    extra: &[u8],
    e: &mut Entry,
    size32: u32,
    csize32: u32,
    off32: u32,
) -> Result<(), CheckpointError> {
    let mut c = Cursor::at(extra, 0);
    while c.pos + 4 <= extra.len() {
        let id = c.u16()?;
        let len = c.u16()? as usize;
        let body = c.take(len)?;
        if id != 1 {
            continue;
        }
        let mut b = Cursor::at(body, 0);
        if size32 == 0xFFFF_FFFF {
            e.size = b.u64()?;
        }
        if csize32 == 0xFFFF_FFFF {
            e.compressed_size = b.u64()?;
        }
        if off32 == 0xFFFF_FFFF {
            e.local_offset = b.u64()?;
        }
        return Ok(());
    }
    if size32 == 0xFFFF_FFFF || csize32 == 0xFFFF_FFFF || off32 == 0xFFFF_FFFF {
        return Err(bad("zip64 sizes announced but no zip64 extra field"));
    }
    Ok(())
}

impl<'a> Archive<'a> {
    /// Parses the central directory. Entry data is only checked when read.
    pub fn open(bytes: &'a [u8]) -> Result<Self, CheckpointError> {
        let dir = find_directory(bytes)?;
        let start = to_usize(dir.offset)?;
        let end = start
            .checked_add(to_usize(dir.size)?)
            .ok_or_else(|| bad("directory size overflow"))?;
        let cd = bytes
            .get(start..end)
            .ok_or_else(|| bad("central directory lies outside the file"))?;
        // Each record is at least CENTRAL_LEN bytes, which bounds the count we trust.
        if dir.count > (cd.len() / CENTRAL_LEN) as u64 {
            return Err(bad("central directory claims more entries than fit in it"));
        }
        let mut entries = HashMap::new();
        let mut names = Vec::new();
        let mut c = Cursor::at(cd, 0);
        for _ in 0..dir.count {
            if c.u32()? != CENTRAL_SIG {
                return Err(bad("bad central directory record signature"));
            }
            let _made_by = c.u16()?;
            let _needed = c.u16()?;
            let flags = c.u16()?;
            let method = c.u16()?;
            let _time = c.u16()?;
            let _date = c.u16()?;
            let crc32 = c.u32()?;
            let csize32 = c.u32()?;
            let size32 = c.u32()?;
            let name_len = c.u16()? as usize;
            let extra_len = c.u16()? as usize;
            let comment_len = c.u16()? as usize;
            let _disk = c.u16()?;
            let _int_attr = c.u16()?;
            let _ext_attr = c.u32()?;
            let off32 = c.u32()?;
            let name = std::str::from_utf8(c.take(name_len)?)
                .map_err(|_| bad("entry name is not UTF-8"))?
                .to_owned();
            let extra = c.take(extra_len)?;
            c.take(comment_len)?;
            let mut e = Entry {
                method,
                flags,
                crc32,
                compressed_size: csize32.into(),
                size: size32.into(),
                local_offset: off32.into(),
            };
            apply_zip64_extra(extra, &mut e, size32, csize32, off32)?;
            if entries.insert(name.clone(), e).is_some() {
                return Err(bad(format!("duplicate entry {name:?}")));
            }
            names.push(name);
        }
        Ok(Archive {
            bytes,
            entries,
            names,
        })
    }

    /// Entry names in central-directory order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    pub fn contains(&self, name: &str) -> bool {
        self.entries.contains_key(name)
    }

    /// The bytes of a stored entry, after checking its local header and CRC.
    pub fn read(&self, name: &str) -> Result<&'a [u8], CheckpointError> {
        let e = self
            .entries
            .get(name)
            .ok_or_else(|| CheckpointError::MissingEntry(name.to_owned()))?;
        if e.flags & 1 != 0 {
            return Err(bad(format!("entry {name:?} is encrypted")));
        }
        if e.method != 0 {
            return Err(CheckpointError::Compressed {
                entry: name.to_owned(),
                method: e.method,
            });
        }
        if e.compressed_size != e.size {
            return Err(bad(format!("stored entry {name:?} has differing sizes")));
        }
        let mut c = Cursor::at(self.bytes, to_usize(e.local_offset)?);
        if c.u32()? != LOCAL_SIG {
            return Err(bad(format!("bad local header for {name:?}")));
        }
        c.take(LOCAL_LEN - 4 - 4)?; // version .. uncompressed size: the central record is authoritative
        let name_len = c.u16()? as usize;
        let extra_len = c.u16()? as usize;
        if c.take(name_len)? != name.as_bytes() {
            return Err(bad(format!(
                "local header name differs from directory for {name:?}"
            )));
        }
        c.take(extra_len)?;
        let data = c.take(to_usize(e.size)?)?;
        if crc32fast::hash(data) != e.crc32 {
            return Err(CheckpointError::Crc(name.to_owned()));
        }
        Ok(data)
    }
}
