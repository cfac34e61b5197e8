//! What a collider belongs to, kept in its `user_data`: one encoding and one decoding.

use rapier3d::prelude::Collider;

/// The owner of a collider: the table, a link of the arm, or an object.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColliderTag {
    Table,
    /// Link `i` of the arm in URDF order: 0..=7 `panda_link0..7`, 8 the hand, 9 and 10 the
    /// fingers (their colliders are the finger pads).
    Arm(usize),
    /// Object `i` of the world.
    Object(usize),
}

/// The arm links whose colliders are the finger pads.
pub const FINGER_LINKS: [usize; 2] = [9, 10];

impl ColliderTag {
    /// The `user_data` word: the kind in the high 64 bits (1 table, 2 arm, 3 object), the
    /// index in the low 64.
    pub fn encode(self) -> u128 {
        match self {
            ColliderTag::Table => 1 << 64,
            ColliderTag::Arm(i) => 2 << 64 | i as u128,
            ColliderTag::Object(i) => 3 << 64 | i as u128,
        }
    }

    /// The tag of a `user_data` word; `None` for an untagged collider.
    pub fn decode(user_data: u128) -> Option<ColliderTag> {
        let i = (user_data & u64::MAX as u128) as usize;
        match user_data >> 64 {
            1 => Some(ColliderTag::Table),
            2 => Some(ColliderTag::Arm(i)),
            3 => Some(ColliderTag::Object(i)),
            _ => None,
        }
    }

    pub fn of(collider: &Collider) -> Option<ColliderTag> {
        ColliderTag::decode(collider.user_data)
    }

    /// Whether the collider is a finger pad.
    pub fn is_pad(self) -> bool {
        matches!(self, ColliderTag::Arm(l) if FINGER_LINKS.contains(&l))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tags_round_trip_and_keep_their_user_data_words() {
        for t in [
            ColliderTag::Table,
            ColliderTag::Arm(0),
            ColliderTag::Arm(10),
            ColliderTag::Object(0),
            ColliderTag::Object(70_000),
        ] {
            assert_eq!(ColliderTag::decode(t.encode()), Some(t));
        }
        // the words the world has always written
        assert_eq!(ColliderTag::Table.encode(), 1 << 64);
        assert_eq!(ColliderTag::Arm(9).encode(), (2 << 64) | 9);
        assert_eq!(ColliderTag::Object(3).encode(), (3 << 64) | 3);
        assert_eq!(ColliderTag::decode(0), None, "rapier's default user data");
        assert_eq!(ColliderTag::decode(4 << 64), None);
        assert!(ColliderTag::Arm(9).is_pad() && ColliderTag::Arm(10).is_pad());
        assert!(
            !ColliderTag::Arm(8).is_pad()
                && !ColliderTag::Object(9).is_pad()
                && !ColliderTag::Table.is_pad()
        );
    }
}
