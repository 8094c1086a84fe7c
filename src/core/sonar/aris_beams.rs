//! Beam-centre angles of every ARIS lens and beam count, transcribed from the tables that Sound
//! Metrics publishes in the ARIS file SDK (SoundMetrics/aris-file-sdk, `beam-width-metrics/*.h`,
//! the "updated" 2018 tables that the SDK's own beam-width loader and its approval tests use).
//! Which table serves which sonar follows the SDK's lookup
//! (`file-utility-code/SoundMetrics.Aris.BeamWidths/Metrics.cs`).
//!
//! Only numbers live here; [`super::aris`] turns them into image-column azimuths.
//!
//! Angle convention of the tables: degrees off the middle of the field of view, indexed by the
//! sonar's beam number. Beam numbers run from right to left (beam 0 is the right-most beam) and
//! the tabulated angle grows with the beam number, so a table angle is positive to the **left**.
//! The sonar frame of this crate measures azimuth positive to the right (SPEC §1): the azimuth of
//! beam `b` is `-centers_deg[b]`.

use super::aris::ArisSystemType;

/// One of the SDK's beam tables.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamTable {
    /// The SDK file the numbers come from.
    pub sdk_file: &'static str,
    /// Beam-centre angle of each beam, degrees, indexed by beam number (SDK convention, see the
    /// module doc); strictly increasing.
    pub centers_deg: &'static [f64],
    /// Smallest tabulated edge angle (the outer edge of beam 0), degrees, SDK convention.
    pub min_edge_deg: f64,
    /// Largest tabulated edge angle (the outer edge of the last beam), degrees, SDK convention.
    pub max_edge_deg: f64,
}

/// The table for a sonar model, beam count and lens, as the SDK's lookup assigns them; `None`
/// for a combination the SDK has no table for (for example an ARIS 3000 with a telephoto lens).
pub fn beam_table(
    system: ArisSystemType,
    beams: usize,
    telephoto: bool,
) -> Option<&'static BeamTable> {
    use ArisSystemType::{Aris1200, Aris1800, Aris3000};
    match (system, beams, telephoto) {
        (Aris1200 | Aris1800, 48, false) => Some(&ARIS1800_1200_48),
        (Aris1200 | Aris1800, 48, true) => Some(&TELEPHOTO_48),
        (Aris1800, 96, false) => Some(&ARIS1800_96),
        (Aris1800, 96, true) => Some(&TELEPHOTO_96),
        (Aris3000, 64, false) => Some(&ARIS3000_64),
        (Aris3000, 128, false) => Some(&ARIS3000_128),
        _ => None,
    }
}

/// ARIS 1200 and 1800, standard lens, 48 beams.
pub const ARIS1800_1200_48: BeamTable = BeamTable {
    sdk_file: "BeamWidths_ARIS1800_1200_48.h",
    centers_deg: &[
        -13.5735, -13.1419, -12.7003, -12.2442, -11.7721, -11.2881, -10.7921, -10.2824, -9.7597,
        -9.2206, -8.6630, -8.0899, -7.5026, -6.9019, -6.2897, -5.6661, -5.0291, -4.3823, -3.7264,
        -3.0632, -2.3931, -1.7170, -1.0343, -0.3461, 0.3461, 1.0343, 1.7170, 2.3931, 3.0632,
        3.7264, 4.3823, 5.0291, 5.6661, 6.2897, 6.9019, 7.5026, 8.0899, 8.6630, 9.2206, 9.7597,
        10.2824, 10.7921, 11.2881, 11.7721, 12.2442, 12.7003, 13.1419, 13.5735,
    ],
    min_edge_deg: -13.7893,
    max_edge_deg: 13.7893,
};

/// ARIS 1800, standard lens, 96 beams.
pub const ARIS1800_96: BeamTable = BeamTable {
    sdk_file: "BeamWidths_ARIS1800_96.h",
    centers_deg: &[
        -13.7490, -13.5347, -13.3174, -13.0975, -12.8758, -12.6498, -12.4197, -12.1855, -11.9476,
        -11.7069, -11.4636, -11.2173, -10.9676, -10.7144, -10.4579, -10.1985, -9.9352, -9.6680,
        -9.3961, -9.1195, -8.8385, -8.5535, -8.2654, -7.9738, -7.6781, -7.3793, -7.0774, -6.7727,
        -6.4652, -6.1549, -5.8416, -5.5246, -5.2046, -4.8824, -4.5578, -4.2310, -3.9019, -3.5711,
        -3.2387, -2.9044, -2.5686, -2.2314, -1.8925, -1.5519, -1.2098, -0.8664, -0.5216, -0.1757,
        0.1706, 0.5169, 0.8628, 1.2076, 1.5510, 1.8931, 2.2337, 2.5726, 2.9098, 3.2456, 3.5799,
        3.9123, 4.2431, 4.5722, 4.8990, 5.2236, 5.5458, 5.8658, 6.1828, 6.4961, 6.8064, 7.1139,
        7.4186, 7.7205, 8.0193, 8.3150, 8.6066, 8.8947, 9.1797, 9.4607, 9.7373, 10.0092, 10.2764,
        10.5397, 10.7991, 11.0556, 11.3088, 11.5585, 11.8048, 12.0481, 12.2888, 12.5267, 12.7609,
        12.9910, 13.2170, 13.4387, 13.6586, 13.8759,
    ],
    min_edge_deg: -13.8562,
    max_edge_deg: 13.9831,
};

/// ARIS 3000, standard lens, 64 beams.
pub const ARIS3000_64: BeamTable = BeamTable {
    sdk_file: "BeamWidths_ARIS3000_64.h",
    centers_deg: &[
        -14.8872, -14.4266, -13.9637, -13.4990, -13.0332, -12.5665, -12.0986, -11.6295, -11.1593,
        -10.6883, -10.2165, -9.7439, -9.2706, -8.7969, -8.3228, -7.8486, -7.3742, -6.8997, -6.4250,
        -5.9502, -5.4753, -5.0003, -4.5251, -4.0499, -3.5745, -3.0991, -2.6234, -2.1473, -1.6708,
        -1.1939, -0.7166, -0.2389, 0.2389, 0.7166, 1.1939, 1.6708, 2.1473, 2.6234, 3.0991, 3.5745,
        4.0499, 4.5251, 5.0003, 5.4753, 5.9502, 6.4250, 6.8997, 7.3742, 7.8486, 8.3228, 8.7969,
        9.2706, 9.7439, 10.2165, 10.6883, 11.1593, 11.6295, 12.0986, 12.5665, 13.0332, 13.4990,
        13.9637, 14.4266, 14.8872,
    ],
    min_edge_deg: -15.1175,
    max_edge_deg: 15.1175,
};

/// ARIS 3000, standard lens, 128 beams.
pub const ARIS3000_128: BeamTable = BeamTable {
    sdk_file: "BeamWidths_ARIS3000_128.h",
    centers_deg: &[
        -15.0068, -14.7768, -14.5462, -14.3150, -14.0833, -13.8511, -13.6186, -13.3858, -13.1528,
        -12.9196, -12.6861, -12.4523, -12.2182, -11.9838, -11.7491, -11.5141, -11.2789, -11.0435,
        -10.8079, -10.5721, -10.3361, -10.0999, -9.8635, -9.6269, -9.3902, -9.1534, -8.9165,
        -8.6795, -8.4424, -8.2053, -7.9682, -7.7310, -7.4938, -7.2566, -7.0193, -6.7820, -6.5446,
        -6.3072, -6.0698, -5.8324, -5.5949, -5.3574, -5.1199, -4.8823, -4.6447, -4.4071, -4.1695,
        -3.9318, -3.6941, -3.4564, -3.2187, -2.9809, -2.7430, -2.5050, -2.2669, -2.0287, -1.7904,
        -1.5520, -1.3135, -1.0749, -0.8362, -0.5974, -0.3585, -0.1196, 0.1194, 0.3584, 0.5973,
        0.8362, 1.0750, 1.3137, 1.5523, 1.7908, 2.0292, 2.2675, 2.5057, 2.7438, 2.9818, 3.2197,
        3.4575, 3.6952, 3.9329, 4.1706, 4.4083, 4.6459, 4.8835, 5.1211, 5.3587, 5.5962, 5.8337,
        6.0712, 6.3086, 6.5460, 6.7834, 7.0208, 7.2581, 7.4954, 7.7326, 7.9698, 8.2070, 8.4441,
        8.6812, 8.9183, 9.1553, 9.3922, 9.6290, 9.8657, 10.1023, 10.3387, 10.5749, 10.8109,
        11.0467, 11.2823, 11.5177, 11.7529, 11.9879, 12.2226, 12.4570, 12.6911, 12.9249, 13.1584,
        13.3916, 13.6246, 13.8574, 14.0899, 14.3221, 14.5538, 14.7850, 15.0156,
    ],
    min_edge_deg: -15.1218,
    max_edge_deg: 15.1306,
};

/// ARIS 1200 and 1800 with the telephoto lens, 48 beams.
pub const TELEPHOTO_48: BeamTable = BeamTable {
    sdk_file: "BeamWidths_ARIS_Telephoto_48.h",
    centers_deg: &[
        -7.339, -7.043, -6.744, -6.443, -6.140, -5.835, -5.529, -5.222, -4.913, -4.602, -4.290,
        -3.975, -3.659, -3.342, -3.025, -2.708, -2.391, -2.074, -1.756, -1.438, -1.119, -0.800,
        -0.480, -0.160, 0.160, 0.480, 0.800, 1.119, 1.438, 1.756, 2.074, 2.391, 2.708, 3.025,
        3.342, 3.659, 3.975, 4.290, 4.602, 4.913, 5.222, 5.529, 5.835, 6.140, 6.443, 6.744, 7.043,
        7.339,
    ],
    min_edge_deg: -7.487,
    max_edge_deg: 7.487,
};

/// ARIS 1800 with the telephoto lens, 96 beams.
pub const TELEPHOTO_96: BeamTable = BeamTable {
    sdk_file: "BeamWidths_ARIS_Telephoto_96.h",
    centers_deg: &[
        -7.419, -7.271, -7.123, -6.974, -6.824, -6.674, -6.523, -6.372, -6.220, -6.068, -5.915,
        -5.763, -5.609, -5.456, -5.302, -5.148, -4.993, -4.838, -4.682, -4.526, -4.370, -4.213,
        -4.055, -3.897, -3.739, -3.581, -3.422, -3.264, -3.105, -2.947, -2.788, -2.630, -2.471,
        -2.313, -2.154, -1.995, -1.836, -1.677, -1.518, -1.359, -1.199, -1.039, -0.880, -0.720,
        -0.560, -0.400, -0.240, -0.080, 0.080, 0.240, 0.400, 0.560, 0.720, 0.880, 1.039, 1.199,
        1.359, 1.518, 1.677, 1.836, 1.995, 2.154, 2.313, 2.471, 2.630, 2.788, 2.947, 3.105, 3.264,
        3.422, 3.581, 3.739, 3.897, 4.055, 4.213, 4.370, 4.526, 4.682, 4.838, 4.993, 5.148, 5.302,
        5.456, 5.609, 5.763, 5.915, 6.068, 6.220, 6.372, 6.523, 6.674, 6.824, 6.974, 7.123, 7.271,
        7.419,
    ],
    min_edge_deg: -7.493,
    max_edge_deg: 7.493,
};

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: [&BeamTable; 6] = [
        &ARIS1800_1200_48,
        &ARIS1800_96,
        &ARIS3000_64,
        &ARIS3000_128,
        &TELEPHOTO_48,
        &TELEPHOTO_96,
    ];

    #[test]
    fn tables_have_the_beam_counts_their_names_say() {
        let counts: Vec<usize> = ALL.iter().map(|t| t.centers_deg.len()).collect();
        assert_eq!(counts, [48, 96, 64, 128, 48, 96]);
    }

    /// Catches transcription slips: centres strictly increase inside the edges, the spacing
    /// changes smoothly, and the tables are nearly mirror-symmetric about the boresight
    /// (the 1800/96 table is offset by about 0.13° at its ends in the SDK itself).
    #[test]
    fn tables_are_monotonic_smooth_and_nearly_symmetric() {
        for t in ALL {
            let c = t.centers_deg;
            let n = c.len();
            assert!(t.min_edge_deg < c[0] && c[n - 1] < t.max_edge_deg, "{}", t.sdk_file);
            let steps: Vec<f64> = c.windows(2).map(|w| w[1] - w[0]).collect();
            assert!(steps.iter().all(|&s| s > 0.0), "{} not increasing", t.sdk_file);
            for w in steps.windows(2) {
                assert!((w[1] / w[0] - 1.0).abs() < 0.12, "{} jumps: {:?}", t.sdk_file, w);
            }
            for i in 0..n / 2 {
                assert!((c[i] + c[n - 1 - i]).abs() < 0.15, "{} beam {i}", t.sdk_file);
            }
        }
    }

    #[test]
    fn lookup_follows_the_sdk() {
        use ArisSystemType::{Aris1200, Aris1800, Aris3000};
        let file = |s, b, t| beam_table(s, b, t).map(|t| t.sdk_file);
        assert_eq!(file(Aris1200, 48, false), Some("BeamWidths_ARIS1800_1200_48.h"));
        assert_eq!(file(Aris1800, 48, true), Some("BeamWidths_ARIS_Telephoto_48.h"));
        assert_eq!(file(Aris1800, 96, true), Some("BeamWidths_ARIS_Telephoto_96.h"));
        assert_eq!(file(Aris3000, 128, false), Some("BeamWidths_ARIS3000_128.h"));
        assert_eq!(file(Aris3000, 64, false), Some("BeamWidths_ARIS3000_64.h"));
        assert_eq!(file(Aris3000, 128, true), None);
        assert_eq!(file(Aris1200, 96, false), None);
        assert_eq!(file(Aris1800, 128, false), None);
    }
}
