//! The JSON form of a parsed instruction (`firmware-sim parse`): every field a vocabulary
//! token string, `null` where the sentence does not say.

use serde::Serialize;
use structformer_runtime::language::ParsedInstruction;

#[derive(Serialize, Debug, PartialEq)]
pub struct AnchorJson {
    pub class: Option<&'static str>,
    pub color: Option<&'static str>,
    pub material: Option<&'static str>,
}

/// Field order is the documented one.
#[derive(Serialize, Debug, PartialEq)]
pub struct InstructionJson {
    pub shape: Option<&'static str>,
    pub radius: Option<&'static str>,
    pub position_x: Option<&'static str>,
    pub position_y: Option<&'static str>,
    pub rotation: Option<&'static str>,
    pub query: Option<&'static str>,
    pub anchor: AnchorJson,
}

impl From<&ParsedInstruction> for InstructionJson {
    fn from(p: &ParsedInstruction) -> Self {
        InstructionJson {
            shape: p.shape_token(),
            radius: p.radius_token(),
            position_x: p.position_x_token(),
            position_y: p.position_y_token(),
            rotation: p.rotation_token(),
            query: p.query_token(),
            anchor: AnchorJson {
                class: p.anchor.class.map(|c| c.token()),
                color: p.anchor.color.map(|c| c.token()),
                material: p.anchor.material.map(|m| m.token()),
            },
        }
    }
}

/// One-line JSON of a parsed instruction.
pub fn to_json(p: &ParsedInstruction) -> String {
    serde_json::to_string(&InstructionJson::from(p)).expect("plain strings serialize")
}
