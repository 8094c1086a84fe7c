//! Which echo is which wall, for microphones spread over a room: echo labelling and
//! multilateration after Dokmanić, Parhizkar, Walther, Lu and Vetterli, "Acoustic echoes reveal
//! room shape" (PNAS 2013), with the microphones' and the loudspeaker's positions known.
//!
//! An image source `I` (the loudspeaker mirrored in a wall) is heard by microphone `m_k` after
//! `|I − m_k| / c`. The paper labels echoes by testing each combination of one echo per
//! microphone: the distances `c·t_k` together with the microphones' distance matrix must form a
//! Euclidean distance matrix of a point set in 3D (the augmented EDM's rank test). With the
//! microphone positions known that test is the existence of one point at those distances from
//! the microphones, and its residual is the multilateration residual; it is what is tested here.
//!
//! [`label_echoes`]:
//! 1. microphones closer than `station_radius_m` form one *station* (a pair on a stand gives
//!    redundancy, not geometry); hypotheses come from triples of stations, best-conditioned
//!    (largest triangle) first;
//! 2. for a triple, every combination of one echo per station whose times obey the triangle
//!    inequality (`|t_a − t_b| ≤ |m_a − m_b| / c + tolerance`) gives up to two points at those
//!    distances (three spheres meet in two points mirrored in the stations' plane);
//! 3. a point is kept when the loudspeaker and every microphone lie on the room side of its
//!    bisector plane (the wall it implies must enclose them), and when at least `min_stations`
//!    stations heard an echo within `tolerance_s` of the time it predicts;
//! 4. strongest first (stations, then summed level), each point is refined by Gauss–Newton on
//!    all its matched echoes (multilateration), matched again, refined again, and accepted
//!    unless most of its echoes already belong to an accepted point; each echo labels one
//!    image.
//!
//! [`distributed_room`] turns the labelled images into reflectors and the room: nearest image
//! first, a point explained as the image of 2…`max_order` accepted walls is a multiple
//! (`second_order`, `third_order`, `higher_order`), one whose wall would leave a microphone or
//! the loudspeaker outside is rejected (`behind_array`), the rest are first-order reflectors:
//! the wall is the bisector plane of the loudspeaker and the image. Per side the farthest
//! axis-aligned wall is the boundary; nearer ones and tilted planes are objects. (A wall within
//! `snap_to_axes_rad` of an axis was refitted in step 4 with its normal on the axis: one
//! unknown, the wall's coordinate, from every labelled echo time.)

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use super::beamformer::direction_angles;
use super::echoes::{ChannelEchoes, Echo};
use super::reflectors::{
    AudioRoom, Boundary, ElevationSign, Plane, Reason, Reflector, Side, bisector_plane, mirror,
    specular_point,
};
use crate::core::geometry::{centroid, distance};

/// Tunables of echo labelling.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabellingParams {
    /// Microphones closer than this form one station, metres (default 0.25).
    pub station_radius_m: f64,
    /// An echo matches a point when within this of the time it predicts, seconds (default
    /// 0.15 ms ≈ 5 cm of path): the first pass, over each channel's `noise_echoes` earliest
    /// echoes. The timing noise of the responses is then taken as the median residual of the
    /// three best-fitting images found, each fitting at least twice as well as chance would (a
    /// chance match's residuals spread over ± the tolerance), and a second pass
    /// matches within `noise_factor` × that, bounded by `min_tolerance_s` and this; clean
    /// simulated responses are matched within tens of microseconds, where echoes that merely
    /// fall near a point are rare, and measured ones keep the wide tolerance they need.
    pub tolerance_s: f64,
    /// The first pass uses each channel's this many earliest echoes (default 20).
    pub noise_echoes: usize,
    /// See `tolerance_s` (default 5). The second pass also keeps only images whose residual's
    /// root-mean-square is within this many times the noise (or a quarter of its tolerance).
    pub noise_factor: f64,
    /// See `tolerance_s`, seconds (default 50 µs: two echoes closer than their pulses overlap
    /// and shift each other's envelope peak by tens of microseconds).
    pub min_tolerance_s: f64,
    /// At most this many station triples make hypotheses (default 24).
    pub max_triples: usize,
    /// A point needs echoes at this fraction of the stations, and at least 4 (default 0.75).
    pub min_station_fraction: f64,
    /// … and at this fraction of the microphones (default 0.75): the capsules of a station
    /// hear one echo within their spacing / c of each other, which clutter rarely does.
    pub min_microphone_fraction: f64,
    /// After a refinement, a matched echo whose residual exceeds this many robust standard
    /// deviations (1.4826 × the median absolute residual), and `floor_s`, is let go (default 3).
    pub trim_sigmas: f64,
    /// See `trim_sigmas`, seconds (default 30 µs).
    pub trim_floor_s: f64,
    /// An image within this of an accepted one is the same image, metres (default 0.1).
    pub merge_m: f64,
    /// Snap a wall within this of an axis onto it, radians (default 10°; `None` keeps every
    /// wall as measured): its image is then the loudspeaker with one coordinate moved, a
    /// single unknown fitted to every echo, which also matches the echoes better than the
    /// free point does where the microphones see it badly (above or below a level layout).
    pub snap_to_axes_rad: Option<f64>,
    /// An image is a multiple when it lies within `order_tolerance_m` of the loudspeaker's
    /// image in a sequence of 2…`max_order` accepted walls (default 6: a room's echoes of
    /// orders 4–6 are consistent points too, and clear in a clean response).
    pub max_order: usize,
    /// See `max_order`, metres (default 0.1).
    pub order_tolerance_m: f64,
    /// A wall may be placed from a second-order image when its own first-order echo is heard
    /// at this many stations, too few to label it (default 2; see `distributed_room`).
    pub inferred_min_stations: usize,
}

impl Default for LabellingParams {
    fn default() -> Self {
        Self {
            station_radius_m: 0.25,
            tolerance_s: 0.15e-3,
            noise_echoes: 20,
            noise_factor: 5.0,
            min_tolerance_s: 25e-6,
            max_triples: 24,
            min_station_fraction: 0.75,
            min_microphone_fraction: 0.75,
            trim_sigmas: 3.0,
            trim_floor_s: 30e-6,
            merge_m: 0.1,
            snap_to_axes_rad: Some(10.0_f64.to_radians()),
            max_order: 6,
            order_tolerance_m: 0.1,
            inferred_min_stations: 2,
        }
    }
}

/// An image source and the echo that labels it at each microphone.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelledImage {
    pub image_m: [f64; 3],
    /// Per microphone, the index of its echo (into [`ChannelEchoes::echoes`]) and its time.
    pub echoes: Vec<Option<(usize, f64)>>,
    /// Stations that heard it.
    pub stations: usize,
    /// Mean level of its echoes ([`super::echoes::Echo::level`]).
    pub level: f64,
    /// Root-mean-square of the matched times' residuals, seconds.
    pub rms_s: f64,
    /// The fraction of microphones that heard it times `1 − rms / tolerance` (how well their
    /// times fit it), in [0, 1]: the confidence of the wall it makes.
    pub support: f64,
}

/// Microphones grouped into stations (module docs): per microphone, its station.
pub fn stations(mics: &[[f64; 3]], radius_m: f64) -> Vec<usize> {
    let mut station = vec![usize::MAX; mics.len()];
    let mut count = 0;
    for i in 0..mics.len() {
        if station[i] != usize::MAX {
            continue;
        }
        station[i] = count;
        for j in i + 1..mics.len() {
            if station[j] == usize::MAX && distance(mics[i], mics[j]) < radius_m {
                station[j] = count;
            }
        }
        count += 1;
    }
    station
}

fn v(p: [f64; 3]) -> Vector3<f64> {
    Vector3::new(p[0], p[1], p[2])
}

/// The two points at distances `r` from `p` (three spheres), mirrored in the plane of `p`;
/// none when the centres are collinear or the spheres miss each other by more than 5 cm.
fn trilaterate(p: [[f64; 3]; 3], r: [f64; 3]) -> Vec<[f64; 3]> {
    let (p0, p1, p2) = (v(p[0]), v(p[1]), v(p[2]));
    let d = (p1 - p0).norm();
    if d < 1e-6 {
        return Vec::new();
    }
    let ex = (p1 - p0) / d;
    let i = ex.dot(&(p2 - p0));
    let ey = p2 - p0 - i * ex;
    let j = ey.norm();
    if j < 1e-6 {
        return Vec::new();
    }
    let ey = ey / j;
    let ez = ex.cross(&ey);
    let x = (r[0] * r[0] - r[1] * r[1] + d * d) / (2.0 * d);
    let y = (r[0] * r[0] - r[2] * r[2] + i * i + j * j) / (2.0 * j) - i / j * x;
    let z2 = r[0] * r[0] - x * x - y * y;
    if z2 < -0.05 * r[0] {
        return Vec::new();
    }
    let z = z2.max(0.0).sqrt();
    let base = p0 + x * ex + y * ey;
    let a = base + z * ez;
    let b = base - z * ez;
    if z < 1e-6 { vec![[a.x, a.y, a.z]] } else { vec![[a.x, a.y, a.z], [b.x, b.y, b.z]] }
}

/// Least-squares point at distances `c·t` from the microphones (Gauss–Newton from `start`).
fn multilaterate(start: [f64; 3], at: &[([f64; 3], f64)]) -> [f64; 3] {
    let mut x = v(start);
    for _ in 0..8 {
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        for &(m, r) in at {
            let d = x - v(m);
            let len = d.norm().max(1e-9);
            let g = d / len;
            jtj += g * g.transpose();
            jtr += g * (len - r);
        }
        let Some(step) = jtj.lu().solve(&jtr) else { break };
        x -= step;
        if step.norm() < 1e-7 {
            break;
        }
    }
    [x.x, x.y, x.z]
}

/// Whether the loudspeaker and every microphone lie strictly inside `plane` (`n·p < offset`).
fn encloses(plane: &Plane, source_m: [f64; 3], mics: &[[f64; 3]]) -> bool {
    let inside = |p: [f64; 3]| v(plane.normal).dot(&v(p)) < plane.offset_m;
    inside(source_m) && mics.iter().all(|&m| inside(m))
}

/// Which echo of each microphone a candidate image source explains.
pub struct Matcher<'a> {
    mics: &'a [[f64; 3]],
    /// Per microphone, its station ([`stations`]).
    station: Vec<usize>,
    stations: usize,
    channels: &'a [ChannelEchoes],
    /// Per channel, where its echoes are by time.
    index: Vec<TimeIndex>,
    c: f64,
    tolerance_s: f64,
}

/// The echoes of one channel by time, for finding the first echo at or after a time without a
/// binary search (a job tests hundreds of thousands of points against every channel): time
/// `t0 + b·width` onward starts at echo `first[b]`.
struct TimeIndex {
    t0: f64,
    width: f64,
    first: Vec<usize>,
}

impl TimeIndex {
    /// About four buckets per echo, none narrower than `min_width_s`.
    fn new(echoes: &[Echo], min_width_s: f64) -> Self {
        let (Some(a), Some(b)) = (echoes.first(), echoes.last()) else {
            return Self { t0: 0.0, width: 1.0, first: vec![0] };
        };
        let span = (b.time_s - a.time_s).max(0.0);
        let width = (span / (4 * echoes.len()) as f64).max(min_width_s).max(1e-9);
        let buckets = (span / width).floor() as usize + 1;
        let first = (0..buckets)
            .map(|k| {
                let start = a.time_s + k as f64 * width;
                echoes.partition_point(|e| e.time_s < start)
            })
            .collect();
        Self { t0: a.time_s, width, first }
    }

    /// The index of the first echo whose time is at least `t` (as `partition_point`).
    fn first_at(&self, echoes: &[Echo], t: f64) -> usize {
        let b = ((t - self.t0) / self.width).floor();
        if b.is_nan() || b < 0.0 {
            return 0;
        }
        let mut k = self.first[(b as usize).min(self.first.len() - 1)];
        while k > 0 && echoes[k - 1].time_s >= t {
            k -= 1;
        }
        while k < echoes.len() && echoes[k].time_s < t {
            k += 1;
        }
        k
    }
}

impl<'a> Matcher<'a> {
    /// Echoes match within `tolerance_s`; microphones within `params.station_radius_m` are one
    /// station.
    pub fn new(
        mics: &'a [[f64; 3]],
        channels: &'a [ChannelEchoes],
        speed_of_sound_mps: f64,
        tolerance_s: f64,
        params: &LabellingParams,
    ) -> Self {
        let station = stations(mics, params.station_radius_m);
        let stations = station.iter().copied().max().map_or(0, |s| s + 1);
        let index = channels.iter().map(|ch| TimeIndex::new(&ch.echoes, tolerance_s)).collect();
        Self { mics, station, stations, channels, index, c: speed_of_sound_mps, tolerance_s }
    }

    /// How many stations heard an echo within the tolerance of the times `point` predicts.
    pub fn stations_hearing(&self, point: [f64; 3]) -> usize {
        self.stations_heard(&self.matches(point))
    }

    /// Per microphone the echo nearest the time `point` predicts, within the tolerance.
    fn matches(&self, point: [f64; 3]) -> Vec<Option<(usize, f64)>> {
        (0..self.mics.len()).map(|k| self.nearest(k, point)).collect()
    }

    /// [`Self::matches`], or `None` as soon as fewer than `min_mics` microphones can match.
    fn matches_at_least(
        &self,
        point: [f64; 3],
        min_mics: usize,
    ) -> Option<Vec<Option<(usize, f64)>>> {
        let allowed_misses = self.mics.len().saturating_sub(min_mics);
        let mut misses = 0;
        let mut matched = Vec::with_capacity(self.mics.len());
        for k in 0..self.mics.len() {
            let m = self.nearest(k, point);
            if m.is_none() {
                misses += 1;
                if misses > allowed_misses {
                    return None;
                }
            }
            matched.push(m);
        }
        Some(matched)
    }

    /// Microphone `k`'s echo nearest the time `point` predicts, within the tolerance (the
    /// earlier of two equally near).
    fn nearest(&self, k: usize, point: [f64; 3]) -> Option<(usize, f64)> {
        let echoes = &self.channels[k].echoes;
        let t = distance(point, self.mics[k]) / self.c;
        let i = self.index[k].first_at(echoes, t);
        [i.checked_sub(1), Some(i)]
            .into_iter()
            .flatten()
            .filter(|&i| i < echoes.len())
            .map(|i| (i, echoes[i].time_s))
            .filter(|(_, time)| (time - t).abs() <= self.tolerance_s)
            .min_by(|a, b| (a.1 - t).abs().total_cmp(&(b.1 - t).abs()))
    }

    fn stations_heard(&self, matched: &[Option<(usize, f64)>]) -> usize {
        let mut heard = vec![false; self.stations];
        for (k, m) in matched.iter().enumerate() {
            if m.is_some() {
                heard[self.station[k]] = true;
            }
        }
        heard.iter().filter(|&&h| h).count()
    }

    fn level(&self, matched: &[Option<(usize, f64)>]) -> f64 {
        let levels: Vec<f64> = matched
            .iter()
            .zip(self.channels)
            .filter_map(|(m, ch)| m.map(|(i, _)| ch.echoes[i].level))
            .collect();
        if levels.is_empty() { 0.0 } else { levels.iter().sum::<f64>() / levels.len() as f64 }
    }

    fn refine(&self, point: [f64; 3], matched: &[Option<(usize, f64)>]) -> [f64; 3] {
        let at: Vec<([f64; 3], f64)> = self
            .mics
            .iter()
            .zip(matched)
            .filter_map(|(&m, e)| e.map(|(_, t)| (m, self.c * t)))
            .collect();
        if at.len() < 4 { point } else { multilaterate(point, &at) }
    }

    /// `matched` without the echoes whose residual at `point` is an outlier (`trim_sigmas`).
    fn trimmed(
        &self,
        point: [f64; 3],
        matched: &[Option<(usize, f64)>],
        sigmas: f64,
        floor_s: f64,
    ) -> Vec<Option<(usize, f64)>> {
        let residual = |k: usize, t: f64| (distance(point, self.mics[k]) / self.c - t).abs();
        let mut residuals: Vec<f64> = matched
            .iter()
            .enumerate()
            .filter_map(|(k, e)| e.map(|(_, t)| residual(k, t)))
            .collect();
        if residuals.is_empty() {
            return matched.to_vec();
        }
        let mid = residuals.len() / 2;
        let median = *residuals.select_nth_unstable_by(mid, f64::total_cmp).1;
        let limit = (sigmas * 1.4826 * median).max(floor_s);
        matched
            .iter()
            .enumerate()
            .map(|(k, e)| e.filter(|(_, t)| residual(k, *t) <= limit))
            .collect()
    }

    fn rms_s(&self, point: [f64; 3], matched: &[Option<(usize, f64)>]) -> f64 {
        let residuals: Vec<f64> = self
            .mics
            .iter()
            .zip(matched)
            .filter_map(|(&m, e)| e.map(|(_, t)| distance(point, m) / self.c - t))
            .collect();
        if residuals.is_empty() {
            return 0.0;
        }
        (residuals.iter().map(|r| r * r).sum::<f64>() / residuals.len() as f64).sqrt()
    }
}

/// The image sources the echoes of spread microphones agree on (module docs). `mics`,
/// `source_m` in one frame; `channels[k]` are microphone k's echoes, times from the emission.
pub fn label_echoes(
    mics: &[[f64; 3]],
    source_m: [f64; 3],
    channels: &[ChannelEchoes],
    speed_of_sound_mps: f64,
    params: &LabellingParams,
) -> Labelling {
    let wide = params.tolerance_s;
    // The first pass, for the noise, on each channel's earliest echoes only: echoes grow
    // denser with time (as t²), so the first are where chance fits are rarest, and they hold
    // the nearest walls' echoes (the strongest, with spreading undone, may all be late
    // multiples in a reflective room).
    let earliest: Vec<ChannelEchoes> = channels
        .iter()
        .map(|ch| ChannelEchoes {
            direct_s: ch.direct_s,
            echoes: ch.echoes.iter().take(params.noise_echoes).copied().collect(),
        })
        .collect();
    // Echoes that fall near a point by chance spread evenly over ± the tolerance, a residual
    // rms of tolerance / √3; the room's own images fit far better. Only those count, and a
    // chance fit must not take the echoes of a true image.
    let chance_rms_s = wide / 3.0_f64.sqrt();
    let first = label_within(
        mics,
        source_m,
        &earliest,
        speed_of_sound_mps,
        params,
        wide,
        0.5 * chance_rms_s,
    );
    let mut best: Vec<f64> = first.iter().map(|i| i.rms_s).collect();
    best.sort_by(f64::total_cmp);
    best.truncate(3);
    let noise_s = best.get(best.len() / 2).copied().unwrap_or(f64::INFINITY);
    let tolerance_s = (params.noise_factor * noise_s).clamp(params.min_tolerance_s, wide);
    // Echoes that merely fall near a point fit it worse than the room's own images do.
    let max_rms_s = (params.noise_factor * noise_s).max(0.25 * tolerance_s);
    let images =
        label_within(mics, source_m, channels, speed_of_sound_mps, params, tolerance_s, max_rms_s);
    Labelling { images, tolerance_s }
}

/// What [`label_echoes`] found, and the tolerance its last pass matched echoes within.
#[derive(Debug, Clone, PartialEq)]
pub struct Labelling {
    pub images: Vec<LabelledImage>,
    pub tolerance_s: f64,
}

/// [`label_echoes`] with echoes matching within `tolerance_s`.
fn label_within(
    mics: &[[f64; 3]],
    source_m: [f64; 3],
    channels: &[ChannelEchoes],
    speed_of_sound_mps: f64,
    params: &LabellingParams,
    tolerance_s: f64,
    max_rms_s: f64,
) -> Vec<LabelledImage> {
    let trim_floor_s = params.trim_floor_s.min(tolerance_s);
    let c = speed_of_sound_mps;
    let matcher = Matcher::new(mics, channels, c, tolerance_s, params);
    let (station, count) = (&matcher.station, matcher.stations);
    if count < 4 || channels.len() != mics.len() {
        return Vec::new();
    }
    let min_stations = 4.max((params.min_station_fraction * count as f64).ceil() as usize);
    let min_mics = 4.max((params.min_microphone_fraction * mics.len() as f64).ceil() as usize);
    let enough = |matched: &[Option<(usize, f64)>], matcher: &Matcher<'_>| {
        matcher.stations_heard(matched) >= min_stations
            && matched.iter().flatten().count() >= min_mics
    };
    // One microphone per station (its first) makes the hypotheses.
    let reps: Vec<usize> =
        (0..count).map(|s| station.iter().position(|&t| t == s).unwrap_or(0)).collect();
    let mut triples: Vec<([usize; 3], f64)> = Vec::new();
    for a in 0..count {
        for b in a + 1..count {
            for d in b + 1..count {
                let (pa, pb, pd) = (v(mics[reps[a]]), v(mics[reps[b]]), v(mics[reps[d]]));
                let area = 0.5 * (pb - pa).cross(&(pd - pa)).norm();
                triples.push(([reps[a], reps[b], reps[d]], area));
            }
        }
    }
    triples.sort_by(|x, y| y.1.total_cmp(&x.1));
    triples.truncate(params.max_triples);
    // Triples in parallel, their hypotheses in triple order (the sort below is stable).
    let mut hypotheses: Vec<([f64; 3], usize, f64)> = triples
        .par_iter()
        .map(|(triple, _)| {
            let enough = |matched: &[Option<(usize, f64)>]| enough(matched, &matcher);
            triple_hypotheses(*triple, &matcher, source_m, tolerance_s, min_mics, enough)
        })
        .collect::<Vec<_>>()
        .concat();
    hypotheses.sort_by(|x, y| y.1.cmp(&x.1).then(y.2.total_cmp(&x.2)));
    let mut used: Vec<Vec<bool>> = channels.iter().map(|ch| vec![false; ch.echoes.len()]).collect();
    let mut out: Vec<LabelledImage> = Vec::new();
    for (point, _, _) in hypotheses {
        if out.iter().any(|o| distance(o.image_m, point) < params.merge_m) {
            continue;
        }
        let mut matched = matcher.matches(point);
        let mut refined = matcher.refine(point, &matched);
        for _ in 0..3 {
            matched = matcher.matches(refined);
            matched = matcher.trimmed(refined, &matched, params.trim_sigmas, trim_floor_s);
            refined = matcher.refine(refined, &matched);
        }
        matched = matcher.matches(refined);
        matched = matcher.trimmed(refined, &matched, params.trim_sigmas, trim_floor_s);
        if let Some(axis) =
            params.snap_to_axes_rad.and_then(|tol| near_axis(source_m, refined, tol))
        {
            for _ in 0..3 {
                let w = fit_axis_wall(&matched, mics, source_m, refined, axis, c);
                refined = source_m;
                refined[axis] = 2.0 * w - source_m[axis];
                matched = matcher.matches(refined);
                matched = matcher.trimmed(refined, &matched, params.trim_sigmas, trim_floor_s);
            }
        }
        if out.iter().any(|o| distance(o.image_m, refined) < params.merge_m) {
            continue;
        }
        // Each echo labels one image: drop echoes another image took, then test again.
        let free: Vec<Option<(usize, f64)>> =
            matched.iter().enumerate().map(|(k, m)| m.filter(|(i, _)| !used[k][*i])).collect();
        let heard = matcher.stations_heard(&free);
        if !enough(&free, &matcher) || 2 * heard < matcher.stations_heard(&matched) {
            continue;
        }
        let Some(plane) = bisector_plane(source_m, refined) else { continue };
        let rms_s = matcher.rms_s(refined, &free);
        if !encloses(&plane, source_m, mics) || rms_s > max_rms_s {
            continue;
        }
        for (k, m) in free.iter().enumerate() {
            if let Some((i, _)) = m {
                used[k][*i] = true;
            }
        }
        out.push(LabelledImage {
            image_m: refined,
            stations: heard,
            level: matcher.level(&free),
            rms_s,
            support: free.iter().flatten().count() as f64 / mics.len() as f64
                * (1.0 - rms_s / tolerance_s).clamp(0.0, 1.0),
            echoes: free,
        });
    }
    out
}

/// Step 2 of [`label_echoes`] for one triple of microphones: every point its echoes' times
/// place that encloses the room and that `enough` microphones hear, with how many heard it
/// and their echoes' mean level.
fn triple_hypotheses(
    [a, b, d]: [usize; 3],
    matcher: &Matcher<'_>,
    source_m: [f64; 3],
    tolerance_s: f64,
    min_mics: usize,
    enough: impl Fn(&[Option<(usize, f64)>]) -> bool,
) -> Vec<([f64; 3], usize, f64)> {
    let (mics, channels, c) = (matcher.mics, matcher.channels, matcher.c);
    let (ea, eb, ed) = (&channels[a].echoes, &channels[b].echoes, &channels[d].echoes);
    let ab = distance(mics[a], mics[b]) / c + tolerance_s;
    let ad = distance(mics[a], mics[d]) / c + tolerance_s;
    let bd = distance(mics[b], mics[d]) / c + tolerance_s;
    let mut out = Vec::new();
    for x in ea {
        let ys = within(eb, x.time_s - ab, x.time_s + ab);
        for y in ys.iter().filter(|y| (x.time_s - y.time_s).abs() <= ab) {
            let lo = (x.time_s - ad).max(y.time_s - bd);
            let hi = (x.time_s + ad).min(y.time_s + bd);
            for z in within(ed, lo, hi)
                .iter()
                .filter(|z| (x.time_s - z.time_s).abs() <= ad && (y.time_s - z.time_s).abs() <= bd)
            {
                let r = [c * x.time_s, c * y.time_s, c * z.time_s];
                for point in trilaterate([mics[a], mics[b], mics[d]], r) {
                    let Some(plane) = bisector_plane(source_m, point) else { continue };
                    if !encloses(&plane, source_m, mics) {
                        continue;
                    }
                    let Some(matched) = matcher.matches_at_least(point, min_mics) else {
                        continue;
                    };
                    if enough(&matched) {
                        let heard = matched.iter().flatten().count();
                        out.push((point, heard, matcher.level(&matched)));
                    }
                }
            }
        }
    }
    out
}

/// The echoes of a channel (sorted by time) from `lo_s` to `hi_s`, and a few nanoseconds either
/// side: the caller tests the exact condition.
fn within(echoes: &[Echo], lo_s: f64, hi_s: f64) -> &[Echo] {
    const SLACK_S: f64 = 1e-9;
    let start = echoes.partition_point(|e| e.time_s < lo_s - SLACK_S);
    let end = echoes.partition_point(|e| e.time_s <= hi_s + SLACK_S);
    &echoes[start..end.max(start)]
}

/// The axis a bisector wall of `source_m` and `image_m` lies within `tolerance_rad` of.
fn near_axis(source_m: [f64; 3], image_m: [f64; 3], tolerance_rad: f64) -> Option<usize> {
    let plane = bisector_plane(source_m, image_m)?;
    (0..3).find(|&a| plane.normal[a].abs() >= tolerance_rad.cos())
}

/// The wall with its normal on `axis` that best explains the matched echoes: the image is the
/// loudspeaker with that coordinate moved to `2w − s`, so `w` is fitted to the times by a few
/// Gauss–Newton steps from `image_m`'s value.
fn fit_axis_wall(
    matched: &[Option<(usize, f64)>],
    mics: &[[f64; 3]],
    source_m: [f64; 3],
    image_m: [f64; 3],
    axis: usize,
    c: f64,
) -> f64 {
    let mut w = 0.5 * (image_m[axis] + source_m[axis]);
    for _ in 0..8 {
        let (mut jtj, mut jtr) = (0.0, 0.0);
        for (m, e) in mics.iter().zip(matched) {
            let Some((_, t)) = e else { continue };
            let mut p = source_m;
            p[axis] = 2.0 * w - source_m[axis];
            let d = v(p) - v(*m);
            let len = d.norm().max(1e-9);
            let g = 2.0 * d[axis] / len;
            jtj += g * g;
            jtr += g * (len - c * t);
        }
        if jtj <= 1e-12 {
            break;
        }
        let step = jtr / jtj;
        w -= step;
        if step.abs() < 1e-8 {
            break;
        }
    }
    w
}

/// A search for `target` among the loudspeaker's images in sequences of accepted walls
/// ([`Multiples::explain`]).
struct Multiples<'p> {
    planes: &'p [(usize, Plane)],
    source: [f64; 3],
    target: [f64; 3],
    /// A branch ends where its image lies farther than this from the loudspeaker (in a convex
    /// room each further reflection moves an image away).
    reach: f64,
    tolerance_m: f64,
}

impl Multiples<'_> {
    /// A sequence of two or more accepted walls whose image of the loudspeaker lies within
    /// `tolerance_m` of the target: the box's images of any order first
    /// ([`Multiples::box_image`]), then the shortest sequence of 2…`max_order` planes of any
    /// orientation (none twice in a row), orders tried in turn, each depth first.
    fn explain(&self, max_order: usize) -> Option<Vec<usize>> {
        if let Some(seq) = self.box_image() {
            return Some(seq);
        }
        let mut seq = Vec::new();
        (2..=max_order)
            .any(|order| {
                seq.clear();
                self.search(self.source, order, &mut seq)
            })
            .then_some(seq)
    }

    /// The target as an image of the box of accepted axis walls, of any order. Along an axis
    /// with walls at `lo < s < hi` (`s` the loudspeaker's coordinate, `L = hi − lo`) the images
    /// are `s + 2kL` (`2|k|` reflections, alternating) and `2·lo − s + 2kL` (`|2k − 1|`), and
    /// reflections in different axes commute, so each axis is solved on its own: the
    /// flutter between two parallel walls reaches orders no search over sequences could.
    /// The sequence lists each axis's reflections in turn; `None` below order 2.
    fn box_image(&self) -> Option<Vec<usize>> {
        let mut seq = Vec::new();
        let mut found = [0.0; 3];
        for (a, at_a) in found.iter_mut().enumerate() {
            let (s, target) = (self.source[a], self.target[a]);
            let walls = |sign: f64| {
                self.planes
                    .iter()
                    .filter(move |(_, p)| p.normal[a] == sign)
                    .map(move |(i, p)| (*i, p.offset_m * sign))
            };
            // (coordinate, reflections): none, one in any wall of this axis, or the lattice.
            let mut options: Vec<(f64, Vec<usize>)> = vec![(s, Vec::new())];
            options.extend(walls(-1.0).chain(walls(1.0)).map(|(i, w)| (2.0 * w - s, vec![i])));
            for (lo_i, lo) in walls(-1.0).filter(|&(_, lo)| lo < s) {
                for (hi_i, hi) in walls(1.0).filter(|&(_, hi)| hi > s) {
                    let span = 2.0 * (hi - lo);
                    for (base, odd) in [(s, false), (2.0 * lo - s, true)] {
                        let k = ((target - base) / span).round();
                        let count = if odd { (2.0 * k - 1.0).abs() } else { 2.0 * k.abs() };
                        if count > 64.0 {
                            continue;
                        }
                        // Odd images with k ≥ 1 start and end on `hi`, others with k ≤ 0 on
                        // `lo`; even ones start on `lo` going up (k > 0), on `hi` going down.
                        let first_hi = if odd { k >= 1.0 } else { k < 0.0 };
                        let pair = if first_hi { [hi_i, lo_i] } else { [lo_i, hi_i] };
                        let path = (0..count as usize).map(|r| pair[r % 2]).collect();
                        options.push((base + k * span, path));
                    }
                }
            }
            let (at, path) = options
                .into_iter()
                .min_by(|x, y| (x.0 - target).abs().total_cmp(&(y.0 - target).abs()))?;
            *at_a = at;
            seq.extend(path);
        }
        (seq.len() >= 2 && distance(found, self.target) <= self.tolerance_m).then_some(seq)
    }

    fn search(&self, image: [f64; 3], depth: usize, seq: &mut Vec<usize>) -> bool {
        for (i, plane) in self.planes {
            if seq.last() == Some(i) {
                continue;
            }
            let next = mirror(plane, image);
            if distance(next, self.source) > self.reach {
                continue;
            }
            seq.push(*i);
            let found = if depth == 1 {
                distance(next, self.target) <= self.tolerance_m
            } else {
                self.search(next, depth - 1, seq)
            };
            if found {
                return true;
            }
            seq.pop();
        }
        false
    }
}

/// A plane within a hair of an axis is on it (the bisector of two points that differ on one
/// coordinate only).
fn on_axis(plane: Plane) -> Plane {
    snap(plane, Some(1e-4))
}

/// `plane` turned onto the axis its normal is within `tolerance_rad` of, about the point of it
/// nearest the origin (an inferred wall is the bisector of two measured images, tilted by their
/// errors).
fn snap(plane: Plane, tolerance_rad: Option<f64>) -> Plane {
    let Some(tolerance) = tolerance_rad else { return plane };
    match (0..3).find(|&a| plane.normal[a].abs() >= tolerance.cos()) {
        Some(a) => {
            let mut normal = [0.0; 3];
            normal[a] = plane.normal[a].signum();
            // The coordinate where the plane crosses the axis through the origin.
            Plane { normal, offset_m: plane.offset_m / plane.normal[a].abs() }
        }
        None => plane,
    }
}

/// A wall that makes `image` a second-order image with an accepted wall `W` (through `W` then
/// it, or it then `W`, within `order_tolerance_m`), when that wall lies on an axis, encloses
/// the microphones and the loudspeaker, its own first-order image is nearer than `image` and
/// heard, faintly, at `inferred_min_stations` or more stations, and it lies behind no accepted
/// wall facing its way: the wall, `W`'s reflector index, and whether the new wall comes first.
/// (A floor under absorbent panels is heard mostly through its multiples with the ceiling;
/// without this, the multiple would be taken for a floor 50 cm too low.) One image is the only
/// evidence for such a wall: enough for the one coordinate of an axis wall, not for a tilted
/// plane's three unknowns, which a faint echo heard by chance at two stations would otherwise
/// place, explaining a true first-order wall away as its multiple.
fn inferred_wall(
    accepted: &[(usize, Plane)],
    source_m: [f64; 3],
    image_m: [f64; 3],
    mics: &[[f64; 3]],
    heard: &dyn Fn([f64; 3]) -> usize,
    params: &LabellingParams,
) -> Option<(Plane, usize, bool)> {
    let mut best: Option<(Plane, usize, bool, usize)> = None;
    for &(j, w) in accepted {
        // image = W(P(S)): P(S) = W(image); image = P(W(S)): P bisects W(S) and image.
        let candidates = [
            (bisector_plane(source_m, mirror(&w, image_m)), true),
            (bisector_plane(mirror(&w, source_m), image_m), false),
        ];
        for (plane, wall_first) in candidates {
            let Some(p) = plane.map(|p| snap(p, params.snap_to_axes_rad)) else { continue };
            // On an axis, and still making `image` once snapped there (a plane tilted by more
            // than a measurement's error is not that axis's wall).
            let made = if wall_first {
                mirror(&w, mirror(&p, source_m))
            } else {
                mirror(&p, mirror(&w, source_m))
            };
            if p.normal.iter().all(|n| n.abs() != 1.0)
                || distance(made, image_m) > params.order_tolerance_m
            {
                continue;
            }
            let same =
                v(p.normal).dot(&v(w.normal)) > 0.99 && (p.offset_m - w.offset_m).abs() < 0.1;
            // A wall behind an accepted one facing the same way would be hidden by it.
            let hidden = accepted.iter().any(|(_, a)| {
                v(p.normal).dot(&v(a.normal)) > 0.99 && p.offset_m > a.offset_m - 0.1
            });
            if same || hidden || !encloses(&p, source_m, mics) {
                continue;
            }
            // Its own echo comes before the multiple through it and W.
            let own = mirror(&p, source_m);
            if distance(own, source_m) >= distance(image_m, source_m) - params.order_tolerance_m {
                continue;
            }
            let stations = heard(own);
            if stations >= params.inferred_min_stations && best.is_none_or(|b| stations > b.3) {
                best = Some((p, j, wall_first, stations));
            }
        }
    }
    best.map(|(p, j, first, _)| (p, j, first))
}

/// Reflectors and the room from labelled images (module docs), in the frame of `mics` and
/// `source_m`; reflection points, directions and times are those of the path to the
/// microphones' centroid.
pub fn distributed_room(
    images: &[LabelledImage],
    mics: &[[f64; 3]],
    source_m: [f64; 3],
    speed_of_sound_mps: f64,
    heard: &dyn Fn([f64; 3]) -> usize,
    params: &LabellingParams,
) -> (AudioRoom, Vec<Reflector>) {
    let c = speed_of_sound_mps;
    let centre = centroid(mics);
    let mut order: Vec<usize> = (0..images.len()).collect();
    order.sort_by(|&a, &b| {
        distance(images[a].image_m, source_m).total_cmp(&distance(images[b].image_m, source_m))
    });
    let tolerance_m = params.order_tolerance_m;
    let mut reflectors: Vec<Reflector> = Vec::new();
    let mut accepted: Vec<(usize, Plane)> = Vec::new();
    // Walls placed from a multiple (their own echo heard too faintly to be labelled).
    let mut inferred: Vec<usize> = Vec::new();
    let build = |image_m: [f64; 3], plane: Plane, level: f64, support: f64| {
        let (azimuth_rad, elevation_rad) =
            direction_angles([0, 1, 2].map(|a| image_m[a] - centre[a]));
        Reflector {
            toa_s: distance(image_m, centre) / c,
            azimuth_rad,
            elevation_rad,
            amplitude: level,
            image_source_m: image_m,
            point_m: specular_point(&plane, centre, image_m),
            plane,
            accepted: true,
            reason: None,
            elevation_sign: ElevationSign::Measured,
            explained_by: Vec::new(),
            support: Some(support),
        }
    };
    for &i in &order {
        let image = &images[i];
        let Some(plane) = bisector_plane(source_m, image.image_m).map(on_axis) else { continue };
        let mut r = build(image.image_m, plane, image.level, image.support);
        let multiples = Multiples {
            planes: &accepted,
            source: source_m,
            target: image.image_m,
            reach: distance(image.image_m, source_m) + tolerance_m,
            tolerance_m,
        };
        if let Some(seq) = multiples.explain(params.max_order) {
            r.accepted = false;
            r.reason = Some(match seq.len() {
                2 => Reason::SecondOrder,
                3 => Reason::ThirdOrder,
                _ => Reason::HigherOrder,
            });
            r.explained_by = seq;
        } else if !encloses(&plane, source_m, mics) || r.point_m.is_none() {
            r.accepted = false;
            r.reason = Some(Reason::BehindArray);
        } else if let Some((wall, through, wall_first)) =
            inferred_wall(&accepted, source_m, image.image_m, mics, heard, params)
        {
            let k = reflectors.len();
            // Half what the multiple it comes from has: its own echo was too faint to label.
            reflectors.push(build(mirror(&wall, source_m), wall, image.level, 0.5 * image.support));
            accepted.push((k, wall));
            inferred.push(k);
            r.accepted = false;
            r.reason = Some(Reason::SecondOrder);
            r.explained_by = if wall_first { vec![k, through] } else { vec![through, k] };
        } else {
            accepted.push((reflectors.len(), plane));
        }
        reflectors.push(r);
    }
    // Per side, the farthest axis-aligned wall; nearer ones and tilted planes are objects.
    let mut boundaries: [Option<Boundary>; 6] = [None; 6];
    for &(i, plane) in &accepted {
        let Some(axis) = (0..3).find(|&a| plane.normal[a].abs() == 1.0) else { continue };
        let side = Side::ALL[2 * axis + usize::from(plane.normal[axis] > 0.0)];
        let coordinate = plane.offset_m * plane.normal[axis];
        let farther =
            boundaries[side as usize].is_none_or(|b| (coordinate - b.offset_m) * side.sign() > 0.0);
        if farther {
            let echo_order = if inferred.contains(&i) { 2 } else { 1 };
            boundaries[side as usize] =
                Some(Boundary { side, offset_m: coordinate, reflector: Some(i), echo_order });
        }
    }
    let object_planes = accepted
        .iter()
        .map(|(i, _)| *i)
        .filter(|i| boundaries.iter().flatten().all(|b| b.reflector != Some(*i)))
        .collect();
    (AudioRoom { boundaries, object_planes, ambiguous: Vec::new() }, reflectors)
}

#[cfg(test)]
mod tests {
    use super::super::echoes::Echo;
    use super::*;

    /// Six stands of two capsules 4 cm apart, like dEchorate's, in a 5 × 6 × 2.5 m room whose
    /// corner is the origin, the loudspeaker at (2, 4.5, 1.4).
    fn setup() -> (Vec<[f64; 3]>, [f64; 3], [f64; 3]) {
        let stands = [
            [0.86, 3.9, 1.04],
            [0.82, 2.24, 0.98],
            [2.18, 1.73, 1.16],
            [3.34, 2.36, 1.31],
            [3.77, 3.96, 0.91],
            [3.13, 3.37, 1.46],
        ];
        let mut mics = Vec::new();
        for s in stands {
            mics.push(s);
            mics.push([s[0] + 0.04, s[1], s[2]]);
        }
        (mics, [2.0, 4.5, 1.4], [5.0, 6.0, 2.5])
    }

    fn images_of_box(s: [f64; 3], size: [f64; 3]) -> Vec<[f64; 3]> {
        let mut out = Vec::new();
        for a in 0..3 {
            let mut lo = s;
            lo[a] = -s[a];
            let mut hi = s;
            hi[a] = 2.0 * size[a] - s[a];
            out.push(lo);
            out.push(hi);
        }
        out
    }

    #[test]
    fn the_walls_of_a_box_come_from_echoes_among_clutter() {
        let (mics, source, size) = setup();
        let c = 343.0;
        let mut images = images_of_box(source, size);
        // Two second-order images (west then ceiling, south then east).
        images.push([-source[0], source[1], 2.0 * size[2] - source[2]]);
        images.push([2.0 * size[0] - source[0], -source[1], source[2]]);
        // Per channel: every image's echo (±4 µs, the scatter of picked times in a clean simulated response), and clutter at deterministic times.
        let channels: Vec<ChannelEchoes> = mics
            .iter()
            .enumerate()
            .map(|(k, m)| {
                let mut echoes: Vec<Echo> = images
                    .iter()
                    .enumerate()
                    .map(|(j, p)| Echo {
                        time_s: distance(*p, *m) / c
                            + 4e-6 * (((k * 7 + j * 3) % 5) as f64 - 2.0) / 2.0,
                        level: 0.5,
                    })
                    .collect();
                for q in 0..12u64 {
                    // Scattered without a pattern across channels (a multiplicative hash).
                    let h = (q * 12 + k as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40;
                    let t = 0.006 + 0.05 * (h as f64 / f64::from(1u32 << 24));
                    echoes.push(Echo { time_s: t, level: 0.3 });
                }
                echoes.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
                ChannelEchoes { direct_s: distance(source, *m) / c, echoes }
            })
            .collect();
        let params = LabellingParams::default();
        let labelled = label_echoes(&mics, source, &channels, c, &params);
        let matcher = Matcher::new(&mics, &channels, c, labelled.tolerance_s, &params);
        let heard = |p: [f64; 3]| matcher.stations_hearing(p);
        let (room, reflectors) =
            distributed_room(&labelled.images, &mics, source, c, &heard, &params);
        for side in Side::ALL {
            let truth = if side.sign() < 0.0 { 0.0 } else { size[side.axis()] };
            let b = room.boundary(side).unwrap_or_else(|| panic!("{side:?} missing"));
            assert!((b.offset_m - truth).abs() < 0.01, "{side:?}: {} vs {truth}", b.offset_m);
        }
        let multiples = reflectors.iter().filter(|r| r.reason == Some(Reason::SecondOrder)).count();
        assert_eq!(multiples, 2, "{reflectors:#?}");
        assert!(room.object_planes.is_empty(), "{:?}", room.object_planes);
    }

    #[test]
    fn three_spheres_meet_in_two_mirrored_points() {
        let p = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let target = [0.3, 0.4, 1.2];
        let r = p.map(|q| distance(q, target));
        let points = trilaterate(p, r);
        assert_eq!(points.len(), 2);
        assert!(points.iter().any(|q| distance(*q, target) < 1e-9), "{points:?}");
        assert!(points.iter().any(|q| distance(*q, [0.3, 0.4, -1.2]) < 1e-9), "{points:?}");
    }

    #[test]
    fn a_box_explains_its_images_of_any_order() {
        // A narrow room (3.76 m in y): its y flutter reaches order 7 within 80 ms.
        let (lo, hi) = ([0.0, 0.0, 0.0], [11.3, 3.76, 4.36]);
        let s = [1.29, 1.74, 3.77];
        let axis_plane = |a: usize, sign: f64, at: f64| {
            let mut normal = [0.0; 3];
            normal[a] = sign;
            Plane { normal, offset_m: sign * at }
        };
        let planes: Vec<(usize, Plane)> = (0..3)
            .flat_map(|a| [axis_plane(a, -1.0, lo[a]), axis_plane(a, 1.0, hi[a])])
            .enumerate()
            .collect();
        let explain = |target: [f64; 3]| {
            Multiples { planes: &planes, source: s, target, reach: 1e3, tolerance_m: 0.1 }
                .explain(2)
        };
        let l = hi[1] - lo[1];
        // Seven reflections between the y walls, the first in y = 0: −s − 6L.
        let flutter = [s[0], -s[1] - 6.0 * l, s[2]];
        // One in x = 11.3, four in y (s + 4L).
        let mixed = [2.0 * hi[0] - s[0], s[1] + 4.0 * l, s[2]];
        for (target, order) in [(flutter, 7), (mixed, 5)] {
            let seq = explain(target).expect("an image of the box");
            assert_eq!(seq.len(), order, "{seq:?}");
            assert!(seq.windows(2).all(|w| w[0] != w[1]), "{seq:?}");
            let made = seq.iter().fold(s, |p, &i| mirror(&planes[i].1, p));
            assert!(distance(made, target) < 1e-9, "{made:?} for {target:?}");
        }
        // Half a metre off every image, and a first-order image: not multiples.
        assert_eq!(explain([flutter[0], flutter[1] + 0.5, flutter[2]]), None);
        assert_eq!(explain([s[0], s[1], 2.0 * hi[2] - s[2]]), None);
    }

    #[test]
    fn stands_of_close_capsules_are_one_station() {
        let (mics, _, _) = setup();
        let station = stations(&mics, 0.25);
        assert_eq!(station, vec![0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5]);
    }

    #[test]
    fn the_time_index_finds_what_a_binary_search_finds() {
        // Clustered times (echoes come in bursts), a repeated time, and queries before, among,
        // on and after them.
        let mut state = 7_u64;
        let mut uniform = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut times: Vec<f64> =
            (0..200).map(|k| 0.003 + 0.0004 * (k / 10) as f64 + 1e-5 * uniform()).collect();
        times.push(times[50]);
        times.sort_by(f64::total_cmp);
        let echoes: Vec<Echo> = times.iter().map(|&t| Echo { time_s: t, level: 1.0 }).collect();
        for width in [25e-6, 1e-3] {
            let index = TimeIndex::new(&echoes, width);
            let mut queries: Vec<f64> = (0..2000).map(|_| 0.012 * uniform()).collect();
            queries.extend(&times);
            queries.extend([-1.0, 0.0, 1.0, f64::INFINITY]);
            for t in queries {
                let expected = echoes.partition_point(|e| e.time_s < t);
                assert_eq!(index.first_at(&echoes, t), expected, "t = {t}, width {width}");
            }
        }
        let none = TimeIndex::new(&[], 25e-6);
        assert_eq!(none.first_at(&[], 0.01), 0);
    }
}
