//! The six sides of an axis-aligned box — room boundaries, box faces — named by their outward
//! axis direction, spelled `-x`, `+x`, `-y`, `+y`, `-z`, `+z` in JSON.

use serde::{Deserialize, Serialize};

/// A side of an axis-aligned box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Side {
    #[serde(rename = "-x")]
    NegX,
    #[serde(rename = "+x")]
    PosX,
    #[serde(rename = "-y")]
    NegY,
    #[serde(rename = "+y")]
    PosY,
    #[serde(rename = "-z")]
    NegZ,
    #[serde(rename = "+z")]
    PosZ,
}

impl Side {
    pub const ALL: [Side; 6] =
        [Side::NegX, Side::PosX, Side::NegY, Side::PosY, Side::NegZ, Side::PosZ];

    pub fn as_str(self) -> &'static str {
        ["-x", "+x", "-y", "+y", "-z", "+z"][self as usize]
    }

    /// 0, 1, 2 for x, y, z.
    pub fn axis(self) -> usize {
        self as usize / 2
    }

    /// Whether this is the side at the larger coordinate.
    pub fn is_max(self) -> bool {
        matches!(self, Side::PosX | Side::PosY | Side::PosZ)
    }

    /// −1 or +1.
    pub fn sign(self) -> f64 {
        if self.is_max() { 1.0 } else { -1.0 }
    }

    /// The side on `axis` (0, 1, 2; larger values are taken as z) at the larger or smaller end.
    pub fn of(axis: usize, is_max: bool) -> Side {
        Side::ALL[2 * axis.min(2) + usize::from(is_max)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sides_round_trip_through_axis_and_end() {
        for side in Side::ALL {
            assert_eq!(Side::of(side.axis(), side.is_max()), side);
            let json = serde_json::to_string(&side).expect("json");
            assert_eq!(json, format!("\"{}\"", side.as_str()));
            assert_eq!(serde_json::from_str::<Side>(&json).expect("parse"), side);
        }
        assert_eq!(Side::NegY.sign(), -1.0);
        assert_eq!(Side::PosZ.axis(), 2);
    }
}
