//! The runtime tokenizer against the reference's tokenizer (tests/golden/cases/tokenizer_cases.json):
//! the same token list, the same ids in both comparator modes, and errors where it raised one.

use serde_json::Value;
use structformer::{golden_dir, golden_model_bytes};
use structformer_runtime::{Model, StructureInstruction, Word};

fn word<'a>(ty: &'a str, v: &'a Value) -> Word<'a> {
    match v {
        Value::Null => Word::Mask { ty },
        Value::String(s) if ["less", "greater", "equal"].contains(&s.as_str()) => {
            Word::Compare { ty, comparator: s }
        }
        Value::String(s) => Word::Discrete { ty, value: s },
        Value::Number(n) => Word::Continuous {
            ty,
            value: n.as_f64().expect("number"),
        },
        other => panic!("unexpected value {other}"),
    }
}

#[test]
fn runtime_tokenizer_matches_reference() {
    let text = std::fs::read_to_string(golden_dir().join("cases").join("tokenizer_cases.json"))
        .expect("cases");
    let doc: Value = serde_json::from_str(&text).expect("json");
    let model = Model::load(golden_model_bytes()).expect("load");
    let tokens: Vec<&str> = model.header().tokens().collect();
    let want: Vec<&str> = doc["tokens"]
        .as_array()
        .expect("tokens")
        .iter()
        .map(|t| t.as_str().expect("str"))
        .collect();
    assert_eq!(tokens, want);

    let (mut checked, mut errors) = (0, 0);
    for case in doc["cases"].as_array().expect("cases") {
        let explicit = case["comparator_tokens"] == "explicit";
        let tok = model
            .tokenizer()
            .expect("vocabulary")
            .comparator_as_mask(!explicit);
        let st = case["structure"].as_array().expect("structure");
        let s = StructureInstruction {
            shape: st[0].as_str().expect("shape"),
            rotation: st[1].as_f64().expect("rotation"),
            position_x: st[2].as_f64().expect("x"),
            position_y: st[3].as_f64().expect("y"),
            radius: st[4].as_f64(),
        };
        let q = case["query"].as_array().expect("query");
        let query = word(q[0].as_str().expect("type"), &q[1]);
        let anchors: Vec<Word<'_>> = case["anchor"]
            .as_array()
            .expect("anchor")
            .iter()
            .map(|a| word(a[0].as_str().expect("type"), &a[1]))
            .collect();
        let got = tok
            .structure_sentence(&s)
            .and_then(|_| tok.selection_sentence(&s, &query, &anchors));
        match (&case["selection_ids"], got) {
            (Value::Array(ids), Ok(got)) => {
                let ids: Vec<u32> = ids.iter().map(|v| v.as_u64().expect("id") as u32).collect();
                assert_eq!(got.to_vec(), ids, "{case}");
                let sids: Vec<u32> = case["structure_ids"]
                    .as_array()
                    .expect("ids")
                    .iter()
                    .map(|v| v.as_u64().expect("id") as u32)
                    .collect();
                assert_eq!(
                    tok.structure_sentence(&s).expect("structure").to_vec(),
                    sids,
                    "{case}"
                );
                checked += 1;
            }
            (Value::Null, Err(_)) => errors += 1,
            (want, got) => panic!("{case}: reference gave {want}, runtime {got:?}"),
        }
    }
    assert!(
        checked >= 10 && errors >= 6,
        "{checked} id cases, {errors} error cases"
    );
}
