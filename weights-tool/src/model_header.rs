//! Compile-time sizes and limits of one model file, as a C header or Rust constants
//! (`weights-tool header`), so firmware can declare every buffer statically.

use std::fmt::Write;

use structformer_runtime::format::NetworkConfig;
use structformer_runtime::nets::pose::MAX_BATCH;
use structformer_runtime::Model;

/// Byte offset of the CRC-32 in a `.sfw` file's preamble (over the bytes after the preamble).
pub const CRC_OFFSET: usize = 24;

/// One line of the output: a name (after the prefix), its value and what it means.
struct Item {
    name: String,
    value: u64,
    hex: bool,
    doc: String,
}

fn items(model: &Model<'_>, bytes: &[u8]) -> Vec<Item> {
    let mut v = Vec::new();
    let mut add = |name: &str, value: u64, doc: &str| {
        v.push(Item {
            name: name.into(),
            value,
            hex: false,
            doc: doc.into(),
        })
    };
    add(
        "MODEL_BYTES",
        bytes.len() as u64,
        "Bytes of the model file (4-byte aligned in memory; 64 is better).",
    );
    add(
        "ARENA_BYTES",
        model.arena_bytes() as u64,
        "Arena that suffices for every call on this model (any alignment): the worst case over all calls (sf_select, sf_generate_poses, sf_rearrange, sf_rearrange_best, sf_encode_object) with inputs up to the limits below; sf_model_arena_bytes() returns it.",
    );
    add(
        "ARENA_BYTES_BATCHED",
        model.arena_bytes_batched(MAX_BATCH) as u64,
        "Arena with room to decode 8 pose samples together (sf_model_arena_bytes_batched(model, 8)): faster sampled calls, the same bits.",
    );
    let net = |v: &mut Vec<Item>, prefix: &str, c: Option<&NetworkConfig>, objects_doc: &str| {
        let mut add = |name: String, value: u64, doc: &str| {
            v.push(Item {
                name,
                value,
                hex: false,
                doc: doc.into(),
            })
        };
        add(
            format!("HAS_{prefix}"),
            c.is_some() as u64,
            "1 if the file has this network.",
        );
        if let Some(c) = c {
            add(
                format!("{prefix}_MAX_OBJECTS"),
                c.max_objects as u64,
                objects_doc,
            );
            if prefix == "POSE" {
                add("POSE_MAX_OTHERS".into(), c.max_other_objects as u64, "Most context objects of sf_generate_poses; sf_rearrange keeps this many unselected objects (the nearest).");
            }
            add(
                format!("{prefix}_NUM_POINTS"),
                c.num_pts as u64,
                "Points every object must have (SfObject.num_points).",
            );
            add(
                format!("{prefix}_USE_RGB"),
                c.use_rgb as u64,
                "1 if every object needs colours (SfObject.rgb not null).",
            );
            add(
                format!("{prefix}_VOCAB_SIZE"),
                c.vocab_size as u64,
                "Token ids must be below this.",
            );
        }
    };
    net(
        &mut v,
        "SELECTION",
        model.selection_config(),
        "Most objects of sf_select and sf_rearrange.",
    );
    net(
        &mut v,
        "POSE",
        model.pose_config(),
        "Most query objects of sf_generate_poses; sf_rearrange fails if more are selected.",
    );
    let crc = bytes
        .get(CRC_OFFSET..CRC_OFFSET + 4)
        .map_or(0, |b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
    v.push(Item {
        name: "MODEL_CRC32".into(),
        value: crc as u64,
        hex: true,
        doc: format!("CRC-32 stored at byte {CRC_OFFSET} of the file (little-endian), over the bytes after its 32-byte preamble: compare it to tell this model from another."),
    });
    v
}

/// `doc` split into lines of at most `width` characters (words are not broken).
fn wrap(doc: &str, width: usize) -> Vec<String> {
    let mut lines = vec![String::new()];
    for w in doc.split_whitespace() {
        let line = lines.last_mut().expect("one line at least");
        if !line.is_empty() && line.len() + 1 + w.len() > width {
            lines.push(w.to_string());
        } else {
            if !line.is_empty() {
                line.push(' ');
            }
            line.push_str(w);
        }
    }
    lines
}

/// A C header for the model `bytes` (already loaded as `model`): `#define PREFIX_NAME value`
/// for every item, guarded by `PREFIX_H`. `source` names the file in the comment.
pub fn c_header(model: &Model<'_>, bytes: &[u8], prefix: &str, source: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "/* Sizes and limits of {source}, written by `weights-tool header {source} --prefix {prefix}`;");
    let _ = writeln!(s, " * do not edit. Include after structformer.h. */");
    let _ = writeln!(s, "#ifndef {prefix}_H\n#define {prefix}_H\n");
    for it in items(model, bytes) {
        let lines = wrap(&it.doc, 92);
        let _ = writeln!(s, "/* {} */", lines.join("\n * "));
        let value = if it.hex {
            format!("0x{:08x}u", it.value)
        } else {
            format!("{}u", it.value)
        };
        let _ = writeln!(s, "#define {prefix}_{} {value}", it.name);
    }
    let _ = writeln!(s, "\n#endif /* {prefix}_H */");
    s
}

/// The same items as Rust `pub const`s (`usize`; the CRC `u32`), names without the prefix.
pub fn rust_consts(model: &Model<'_>, bytes: &[u8], source: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "//! Sizes and limits of {source}, written by `weights-tool header {source} --rust`; do not edit.");
    for it in items(model, bytes) {
        s.push('\n');
        for l in wrap(&it.doc, 96) {
            let _ = writeln!(s, "/// {l}");
        }
        if it.hex {
            let _ = writeln!(s, "pub const {}: u32 = 0x{:08x};", it.name, it.value);
        } else {
            let _ = writeln!(s, "pub const {}: usize = {};", it.name, it.value);
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sfw_writer::AlignedBytes;

    fn value(text: &str, prefix: &str) -> u64 {
        let line = text
            .lines()
            .find(|l| l.starts_with(prefix))
            .unwrap_or_else(|| panic!("no {prefix} in\n{text}"));
        let v = line[prefix.len()..]
            .trim()
            .trim_end_matches(';')
            .trim_end_matches('u');
        match v.strip_prefix("0x") {
            Some(h) => u64::from_str_radix(h, 16).unwrap(),
            None => v.parse().unwrap(),
        }
    }

    #[test]
    fn both_outputs_state_the_model_s_sizes_and_limits() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/default.sfw");
        let bytes = AlignedBytes::from_slice(&std::fs::read(path).expect("models/default.sfw"));
        let m = Model::load(bytes.as_bytes()).unwrap();
        let (sel, pose) = (m.selection_config().unwrap(), m.pose_config().unwrap());
        let c = c_header(&m, bytes.as_bytes(), "SF_X", "default.sfw");
        let r = rust_consts(&m, bytes.as_bytes(), "default.sfw");
        let crc = u32::from_le_bytes(bytes.as_bytes()[24..28].try_into().unwrap());
        for (name, want) in [
            ("MODEL_BYTES", bytes.as_bytes().len() as u64),
            ("ARENA_BYTES", m.arena_bytes() as u64),
            (
                "ARENA_BYTES_BATCHED",
                m.arena_bytes_batched(MAX_BATCH) as u64,
            ),
            ("SELECTION_MAX_OBJECTS", sel.max_objects as u64),
            ("SELECTION_NUM_POINTS", sel.num_pts as u64),
            ("SELECTION_USE_RGB", sel.use_rgb as u64),
            ("POSE_MAX_OBJECTS", pose.max_objects as u64),
            ("POSE_MAX_OTHERS", pose.max_other_objects as u64),
            ("POSE_USE_RGB", pose.use_rgb as u64),
            ("MODEL_CRC32", crc as u64),
        ] {
            assert_eq!(
                value(&c, &format!("#define SF_X_{name} ")),
                want,
                "C {name}"
            );
            let ty = if name == "MODEL_CRC32" {
                "u32"
            } else {
                "usize"
            };
            assert_eq!(
                value(&r, &format!("pub const {name}: {ty} = ")),
                want,
                "Rust {name}"
            );
        }
        assert!(
            c.contains("#ifndef SF_X_H\n#define SF_X_H\n")
                && c.trim_end().ends_with("#endif /* SF_X_H */")
        );
    }
}
