//! Fusion of the two halves of a room job's boundaries (the audio-visual paper §3.5 and §4,
//! with materials from their disagreement, which no paper does): per room side, the vision
//! boundary and the audio one, both in the room frame, become one boundary that records which
//! sensors found it, how far each was from the result, and what the disagreement says about the
//! surface.
//!
//! Per side, with `tol = max(tolerance_m, tolerance_fraction · |vision offset|)`:
//! - **both agree** (within `tol`): the audio offset (sound places a wall to millimetres, the
//!   disparity of a vertical stereo pair to centimetres), sources `audio` + `vision`,
//!   confidence `1 − (1 − c_a)(1 − c_v)`;
//! - **vision beyond audio**: the vision depth toward the audio reflection point (the probe)
//!   decides. Vision sees a surface *at* that point: the echo came from an object in front of
//!   the wall (a cabinet), which sound took for the farthest plane — the vision boundary is the
//!   wall (`audio_object`). Vision sees *through* that point: a mirror if the vision side lies
//!   where the opposite side's mirror image would (`2a − opposite`, within `tol`: `glossy`,
//!   `shiny`), glass otherwise; the audio offset is kept, and vision geometry wholly behind it
//!   is dropped by the caller ("through" means by more than `see_through_m` or
//!   `see_through_fraction` of the distance). No depth there (a pole, a featureless patch), or
//!   a gap in between: the measured audio offset is kept without a material (`disagree`);
//! - **vision nearer than audio**: vision bounded the side by something in front of the wall
//!   (furniture, a featureless wall's fallback); the farther audio wall is the room's boundary
//!   — unless vision sees a surface well in front of sound's reflection point (`audio_hidden`):
//!   sound cannot have bounced off a wall behind an opaque surface, so its plane was a
//!   higher-order echo or a phantom, and vision's side stands;
//! - **audio only** / **vision only**: the one that found it. A side vision bounded and sound
//!   found no echo from is marked acoustically **absorbent**.
//!
//! A vision side counts only when a plane bounds it ([`VisionSide::bounded`]); a side vision
//! placed from the point cloud's extent alone is no evidence, and neither is a floor placed from
//! `array_height_m` (that is the manifest, not a measurement: it is used only when nothing else
//! found the floor).
//!
//! Planes (the paper's §3.5; [`super::planes`]): each accepted
//! reflection point is projected onto the segmentation; when its segment's points fit a plane
//! within `segment_max_axis_angle_rad` of the reflector's axis, the plane at sound's offset over
//! that segment's pixels is sound's, otherwise a `patch_m` square at the point. Sound's planes
//! merge with vision's parallel ones within `tolerance` (keeping sound's offset, as the sides
//! do), and the block world is built again from the merged planes in the fused room, so an
//! object only sound found (a glass table) becomes a cuboid.

use crate::core::geometry::Side;

/// Tunables of the fusion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionParams {
    /// Least distance at which the two halves disagree, metres (default 0.10).
    pub tolerance_m: f64,
    /// Disagreement threshold as a fraction of the vision boundary's distance from the top
    /// camera (default 0.03: our vertical-stereo depth is good to about 2 % of range).
    pub tolerance_fraction: f64,
    /// How far beyond sound's wall vision must see toward the echo's point to have seen
    /// through it (glass, mirror), metres (default 0.30) or as a fraction of the point's
    /// distance (default 0.15), whichever is larger: a window or mirror shows what lies a room
    /// away, while vision's own error near the poles (floor, ceiling) reaches a tenth of range.
    pub see_through_m: f64,
    pub see_through_fraction: f64,
    /// A reflection point's segment becomes a plane when its points fit a plane within this
    /// angle of the reflector's axis (audio-visual paper §3.5: the generous σ < 0.3 rad test),
    /// radians (default 0.3).
    pub segment_max_axis_angle_rad: f64,
    /// Side of the square plane placed at a reflection point whose segment fails the test,
    /// metres (default 0.5: the paper's 50 cm × 50 cm).
    pub patch_m: f64,
}

/// The confidence of a surface two independent measurements found: `1 − (1 − a)(1 − b)`.
pub fn either_confidence(a: f64, b: f64) -> f64 {
    1.0 - (1.0 - a) * (1.0 - b)
}

impl FusionParams {
    /// Largest offset difference at which two measurements of a plane at `distance_m` from the
    /// camera agree.
    pub fn tolerance(&self, distance_m: f64) -> f64 {
        self.tolerance_m.max(self.tolerance_fraction * distance_m.abs())
    }
}

impl Default for FusionParams {
    fn default() -> Self {
        Self {
            tolerance_m: 0.10,
            tolerance_fraction: 0.03,
            see_through_m: 0.30,
            see_through_fraction: 0.15,
            segment_max_axis_angle_rad: 0.3,
            patch_m: 0.5,
        }
    }
}

/// What vision says about one side (room frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisionSide {
    pub offset_m: f64,
    pub confidence: f64,
    /// A plane bounds the side (not only the point cloud's extent).
    pub bounded: bool,
}

/// What audio says about one side (room frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AudioSide {
    pub offset_m: f64,
    pub confidence: f64,
    /// A reflector measured it (false: placed from `array_height_m`).
    pub measured: bool,
    /// Vision's look toward the reflector's reflection point, when there is one.
    pub probe: Option<Probe>,
}

/// The vision depth toward a point: the point's distance from the top camera and the range the
/// depth map has along that ray (`None` where it has none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Probe {
    pub distance_m: f64,
    pub range_m: Option<f64>,
    /// Without a range: the pixels there matched, but farther than this (a lower bound: the
    /// outdoors through a window, beyond the pair's reliable range).
    pub beyond_m: Option<f64>,
}

impl Probe {
    /// How far beyond the point vision sees along the ray (positive) or in front of it, with
    /// whether that is a lower bound.
    fn gap_m(&self) -> Option<(f64, bool)> {
        match (self.range_m, self.beyond_m) {
            (Some(r), _) => Some((r - self.distance_m, false)),
            (None, Some(b)) => Some((b - self.distance_m, true)),
            (None, None) => None,
        }
    }
}

/// How the two halves related on a side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    Agree,
    Mirror,
    Glass,
    /// Sound's farthest plane was an object vision also sees; vision's wall is kept.
    AudioObject,
    /// Vision lies beyond sound's wall but has no depth toward it to say why.
    Disagree,
    /// Vision's side is nearer, and vision sees a surface in front of sound's reflection point:
    /// sound's plane is a higher-order echo or a phantom; vision's side is kept.
    AudioHidden,
    /// Vision's side is nearer (furniture in front of the wall, a fallback): sound's wall.
    VisionNearer,
    AudioOnly,
    VisionOnly,
    /// Neither measured it: the vision fallback (or the manifest's floor) is kept.
    Neither,
}

/// One fused side.
#[derive(Debug, Clone, PartialEq)]
pub struct FusedSide {
    pub side: Side,
    pub offset_m: f64,
    pub confidence: f64,
    pub sources: Vec<&'static str>,
    /// Materials the disagreement adds (`glass`; `glossy`, `shiny`; `absorbent`).
    pub materials: Vec<&'static str>,
    pub outcome: Outcome,
    pub audio_m: Option<f64>,
    pub vision_m: Option<f64>,
}

/// Fuse the six sides (in [`Side::ALL`] order).
pub fn fuse_sides(
    vision: &[VisionSide; 6],
    audio: &[Option<AudioSide>; 6],
    params: &FusionParams,
) -> [FusedSide; 6] {
    Side::ALL.map(|side| {
        let k = side as usize;
        let v = vision[k];
        let a = audio[k].filter(|a| a.measured);
        let opposite = k ^ 1;
        let tol = params.tolerance(v.offset_m);
        let fused =
            |offset_m, confidence, sources: Vec<&'static str>, materials, outcome| FusedSide {
                side,
                offset_m,
                confidence,
                sources,
                materials,
                outcome,
                audio_m: a.map(|a| a.offset_m),
                vision_m: v.bounded.then_some(v.offset_m),
            };
        let through = |d: f64| params.see_through_m.max(params.see_through_fraction * d);
        // Sound's wall `a` is seen through to a surface at `seen_m` along the side's axis: a
        // mirror when that is where the opposite side's image in it would be (the farthest
        // surface vision found there, else sound's), else glass; glass when all vision says is
        // that the surface lies beyond its reliable range (`None`).
        let seen_through = |a: AudioSide, seen_m: Option<f64>| {
            let other = match (vision[opposite], audio[opposite]) {
                (o, _) if o.bounded => o.offset_m,
                (_, Some(a)) if a.measured => a.offset_m,
                (o, _) => o.offset_m,
            };
            let image = 2.0 * a.offset_m - other;
            let mirror_tol = tol.max(params.tolerance_fraction * image.abs());
            if seen_m.is_some_and(|seen_m| (seen_m - image).abs() <= mirror_tol) {
                let materials = vec!["glossy", "shiny"];
                fused(a.offset_m, a.confidence, vec!["audio"], materials, Outcome::Mirror)
            } else {
                fused(a.offset_m, a.confidence, vec!["audio"], vec!["glass"], Outcome::Glass)
            }
        };
        match (a, v.bounded) {
            (Some(a), true) => {
                // Positive: vision lies beyond the audio wall, seen from inside the room.
                let beyond = side.sign() * (v.offset_m - a.offset_m);
                if beyond.abs() <= tol {
                    let c = either_confidence(a.confidence, v.confidence);
                    fused(a.offset_m, c, vec!["audio", "vision"], vec![], Outcome::Agree)
                } else if beyond > 0.0 {
                    let at = |d: f64| params.tolerance(d);
                    let seen = a.probe.and_then(|p| p.gap_m().map(|g| (g, p)));
                    match seen {
                        // Vision sees a surface at the echo's point: an object in front.
                        Some(((gap, false), p)) if gap.abs() <= at(p.distance_m) => fused(
                            v.offset_m,
                            v.confidence,
                            vec!["vision"],
                            vec![],
                            Outcome::AudioObject,
                        ),
                        // Vision sees through it: a mirror or glass.
                        Some(((gap, bound), p)) if gap > through(p.distance_m) => {
                            seen_through(a, (!bound).then_some(v.offset_m))
                        }
                        _ => fused(
                            a.offset_m,
                            a.confidence,
                            vec!["audio"],
                            vec![],
                            Outcome::Disagree,
                        ),
                    }
                } else {
                    // Vision sees an opaque surface well in front of the echo's point: sound
                    // cannot have reflected off a wall behind it (a higher-order echo or a
                    // phantom); vision's side stands.
                    let hidden = a.probe.is_some_and(|p| {
                        p.range_m.is_some_and(|r| p.distance_m - r > params.tolerance(p.distance_m))
                    });
                    if hidden {
                        fused(
                            v.offset_m,
                            v.confidence,
                            vec!["vision"],
                            vec![],
                            Outcome::AudioHidden,
                        )
                    } else {
                        fused(
                            a.offset_m,
                            a.confidence,
                            vec!["audio"],
                            vec![],
                            Outcome::VisionNearer,
                        )
                    }
                }
            }
            (Some(a), false) => {
                // No plane of vision's on this side, but its depth toward sound's reflection
                // point may reach far beyond the wall: seen through it, at the coordinate
                // along the side's axis where the ray meets what vision saw.
                match a.probe.and_then(|p| p.gap_m().map(|g| (g, p))) {
                    Some(((gap, bound), p)) if gap > through(p.distance_m) => {
                        let seen_m = a.offset_m * (p.distance_m + gap) / p.distance_m;
                        seen_through(a, (!bound).then_some(seen_m))
                    }
                    _ => fused(a.offset_m, a.confidence, vec!["audio"], vec![], Outcome::AudioOnly),
                }
            }
            (None, true) => fused(
                v.offset_m,
                v.confidence,
                vec!["vision"],
                vec!["absorbent"],
                Outcome::VisionOnly,
            ),
            (None, false) => match audio[k] {
                // The manifest's floor beats the point cloud's extent.
                Some(placed) => {
                    fused(placed.offset_m, placed.confidence, vec![], vec![], Outcome::Neither)
                }
                None => fused(v.offset_m, v.confidence.min(0.2), vec![], vec![], Outcome::Neither),
            },
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const ROOM: [f64; 6] = [-2.0, 2.2, -2.4, 2.6, -1.4, 1.4];

    fn vision_room() -> [VisionSide; 6] {
        ROOM.map(|offset_m| VisionSide { offset_m, confidence: 0.8, bounded: true })
    }

    fn audio_room() -> [Option<AudioSide>; 6] {
        ROOM.map(|offset_m| {
            let probe = Some(Probe {
                distance_m: offset_m.abs(),
                range_m: Some(offset_m.abs()),
                beyond_m: None,
            });
            Some(AudioSide { offset_m, confidence: 0.9, measured: true, probe })
        })
    }

    #[test]
    fn agreeing_sides_take_the_audio_offset_and_both_sources() {
        let mut v = vision_room();
        v[0].offset_m -= 0.04; // vision 4 cm out
        let out = fuse_sides(&v, &audio_room(), &FusionParams::default());
        for f in &out {
            assert_eq!(f.outcome, Outcome::Agree, "{f:?}");
            assert_eq!(f.sources, vec!["audio", "vision"]);
            assert!((f.confidence - 0.98).abs() < 1e-9);
        }
        assert_eq!(out[0].offset_m, -2.0);
        assert_eq!(out[0].vision_m, Some(-2.04));
    }

    #[test]
    fn a_mirror_glass_absorbent_and_furniture_are_told_apart() {
        let mut v = vision_room();
        let mut a = audio_room();
        // +x is a mirror: vision sees the virtual −x wall at 2·2.2 − (−2.0) = 6.4, also toward
        // the echo's point.
        v[1].offset_m = 6.35;
        set_range(&mut a[1], 6.3);
        // +y is glass: vision sees the garden 4 m beyond it.
        v[3].offset_m = 6.6;
        set_range(&mut a[3], 6.5);
        // −x: sound's farthest echo was a cabinet 0.5 m in front of the wall, which vision sees
        // there too; vision's wall stands.
        a[0].as_mut().expect("audio").offset_m = -1.5;
        if let Some(Some(p)) = a[0].as_mut().map(|s| s.probe.as_mut()) {
            *p = Probe { distance_m: 1.5, range_m: Some(1.52), beyond_m: None };
        }
        // +z: vision's ceiling 12 cm high, no depth toward the echo (near the pole).
        v[5].offset_m = 1.52;
        set_range(&mut a[5], f64::NAN);
        // −y: a cabinet in front of the wall bounded vision's side.
        v[2].offset_m = -1.9;

        // −z: neither measured; the manifest's floor is kept.
        v[4].bounded = false;
        a[4] = Some(AudioSide { offset_m: -1.4, confidence: 0.5, measured: false, probe: None });
        let out = fuse_sides(&v, &a, &FusionParams::default());
        assert_eq!(out[1].outcome, Outcome::Mirror);
        assert_eq!(out[1].materials, vec!["glossy", "shiny"]);
        assert_eq!(out[1].offset_m, 2.2);
        assert_eq!(out[3].outcome, Outcome::Glass);
        assert_eq!(out[3].materials, vec!["glass"]);
        assert_eq!(out[2].outcome, Outcome::VisionNearer);
        assert_eq!(out[2].offset_m, -2.4);
        assert_eq!(out[0].outcome, Outcome::AudioObject);
        assert_eq!((out[0].offset_m, out[0].sources.clone()), (-2.0, vec!["vision"]));
        assert_eq!(out[5].outcome, Outcome::Disagree);
        assert_eq!(out[5].offset_m, 1.4);
        assert_eq!(out[4].outcome, Outcome::Neither);
        assert_eq!(out[4].offset_m, -1.4);
        assert!(out[4].sources.is_empty());
        // A ceiling that absorbs sound: vision alone, marked absorbent.
        let mut quiet = audio_room();
        quiet[5] = None;
        let out = fuse_sides(&vision_room(), &quiet, &FusionParams::default());
        assert_eq!(out[5].outcome, Outcome::VisionOnly);
        assert_eq!(out[5].materials, vec!["absorbent"]);
        assert_eq!(out[5].sources, vec!["vision"]);
    }

    #[test]
    fn a_wall_vision_has_no_plane_for_is_still_seen_through() {
        // Neither glass wall nor mirror left vision a plane on its side, but its depth toward
        // sound's reflection point reaches beyond: +y shows a garden 4 m behind the glass, +x
        // (the echo's point 2.2 m away, seen 6.4 m away) the mirror image of the −x wall.
        let mut v = vision_room();
        let mut a = audio_room();
        for k in [1, 3] {
            v[k].bounded = false;
        }
        set_range(&mut a[3], 6.6);
        set_range(&mut a[1], 6.4);
        // −y: no plane either, and vision's depth there is the wall itself.
        v[2].bounded = false;
        // −x: no plane, no range, but matched beyond the pair's reliable range of 8 m.
        v[0].bounded = false;
        set_range(&mut a[0], f64::NAN);
        if let Some(Some(p)) = a[0].as_mut().map(|s| s.probe.as_mut()) {
            p.beyond_m = Some(8.0);
        }
        let out = fuse_sides(&v, &a, &FusionParams::default());
        assert_eq!((out[0].outcome, out[0].materials.clone()), (Outcome::Glass, vec!["glass"]));
        assert_eq!((out[3].outcome, out[3].materials.clone()), (Outcome::Glass, vec!["glass"]));
        assert_eq!(out[3].offset_m, 2.6);
        assert_eq!(out[1].outcome, Outcome::Mirror);
        assert_eq!(out[1].offset_m, 2.2);
        assert_eq!(out[1].vision_m, None);
        assert_eq!((out[2].outcome, out[2].materials.clone()), (Outcome::AudioOnly, vec![]));
    }

    #[test]
    fn an_echo_from_behind_a_surface_vision_sees_is_not_the_wall() {
        // Sound took a higher-order echo for a ceiling 1.1 m above the real one; toward its
        // reflection point vision sees the real ceiling 1.4 m away: vision's side stands.
        let mut a = audio_room();
        let phantom = a[5].as_mut().expect("audio ceiling");
        phantom.offset_m = 2.5;
        phantom.probe = Some(Probe { distance_m: 2.5, range_m: Some(1.41), beyond_m: None });
        let out = fuse_sides(&vision_room(), &a, &FusionParams::default());
        assert_eq!(out[5].outcome, Outcome::AudioHidden);
        assert_eq!((out[5].offset_m, out[5].sources.clone()), (1.4, vec!["vision"]));
        assert_eq!(out[5].audio_m, Some(2.5));
    }

    fn set_range(side: &mut Option<AudioSide>, range_m: f64) {
        if let Some(Some(p)) = side.as_mut().map(|s| s.probe.as_mut()) {
            p.range_m = range_m.is_finite().then_some(range_m);
        }
    }
}
