//! Speed of the audio stage of a room job (issue 4 point 10), a bench binary:
//! `cargo bench --bench audio_stage` (`AUDIO_RUNS`, default 5).
//!
//! The paper's UR2 room rendered by our simulator (48 channels at 48 kHz, 0.1 s, order 3, 30 dB
//! SNR, diffuse tail) and taken through the job's audio stages in process, each timed on its
//! own: zero-phase high-pass, beamformer design (weights of every bin, the per-direction
//! normalisers), the super-directive energy map, peak picking with steered refinement,
//! reflectors and the audio room. Prints per stage the best and median of the runs, the stage
//! with and without the design (the service keeps one design per array), and the arithmetic of
//! the map: frames × bins × directions × mics complex multiply–adds.

use std::time::Instant;

use avrecon::core::audio::beamformer::{Beamformer, BeamformerParams};
use avrecon::core::audio::filter::{HighPassParams, high_pass_zero_phase};
use avrecon::core::audio::peaks::{PeakParams, TimeZero, pick_peaks};
use avrecon::core::audio::reflectors::{ReflectorParams, Setup, audio_room, locate_reflectors};
use avrecon::core::audio::rir::Rir;
use avrecon::kinds::room::manifest::{ArrayPreset, ArraySpec};
use avrecon::synth::room_audio::{PaperRoom, paper_scene, render_room_audio};

const C: f64 = 343.0;

fn main() {
    let runs: usize = std::env::var("AUDIO_RUNS").ok().and_then(|v| v.parse().ok()).unwrap_or(5);
    let mics = ArraySpec {
        preset: Some(ArrayPreset::DualCircle48),
        positions_m: None,
        frame: Default::default(),
    }
    .positions_m();
    let mut scene = paper_scene(PaperRoom::Ur2, mics.clone());
    scene.length_s = 0.1;
    let audio = render_room_audio(&scene).expect("UR2 renders");
    let c = scene.array.centre_m;
    let source = [scene.source_m[0] - c[0], scene.source_m[1] - c[1], scene.source_m[2] - c[2]];
    let distance = source.iter().map(|v| v * v).sum::<f64>().sqrt();
    let setup = Setup {
        source_m: source,
        speed_of_sound_mps: C,
        array_height_m: Some(c[2] - scene.room.min_m[2]),
        planar_array: mics.iter().all(|m| (m[2] - mics[0][2]).abs() < 1e-9),
    };
    let rir = Rir::new(audio.sample_rate_hz, audio.channels).expect("rir");
    println!(
        "UR2: {} channels × {} samples at {} Hz; {runs} runs per stage (best / median, ms)",
        rir.channel_count(),
        rir.channels[0].len(),
        rir.sample_rate_hz
    );

    let mut times: Vec<[f64; 5]> = Vec::new();
    let mut last = None;
    for _ in 0..runs {
        let t = Instant::now();
        let filtered = high_pass_zero_phase(&rir, &HighPassParams::default()).expect("high-pass");
        let t_hp = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let bf = Beamformer::new(&mics, rir.sample_rate_hz, C, &BeamformerParams::default())
            .expect("beamformer");
        let t_design = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let map = bf.energy_map(&filtered.channels).expect("map");
        let t_map = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let zero = TimeZero::DirectPath { source_distance_m: distance, speed_of_sound_mps: C };
        let peaks = pick_peaks(
            &map,
            Some((&bf, filtered.channels.as_slice())),
            zero,
            &PeakParams::default(),
        )
        .expect("peaks");
        let t_peaks = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let params = ReflectorParams::default();
        let mut reflectors =
            locate_reflectors(&peaks.reflections, &setup, &params).expect("reflectors");
        let room = audio_room(&mut reflectors, &setup, &params);
        let t_refl = t.elapsed().as_secs_f64();
        times.push([t_hp, t_design, t_map, t_peaks, t_refl]);
        last = Some((bf, map, reflectors.len(), room.boundaries.iter().flatten().count()));
    }
    let Some((bf, map, n_reflectors, n_boundaries)) = last else {
        println!("no runs");
        return;
    };
    // Best and median of one stage (or sum of stages) over the runs, milliseconds.
    let report = |name: &str, mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        println!("  {name:<18} {:8.1} / {:8.1}", v[0] * 1e3, v[v.len() / 2] * 1e3);
        v[0]
    };
    let names = ["high-pass", "beamformer design", "energy map", "peaks", "reflectors + room"];
    let best: Vec<f64> = names
        .iter()
        .enumerate()
        .map(|(k, n)| report(n, times.iter().map(|t| t[k]).collect()))
        .collect();
    report("audio stage", times.iter().map(|t| t.iter().sum()).collect());
    // The service designs a beamformer once per array and keeps it (kinds::room).
    report("… design kept", times.iter().map(|t| t.iter().sum::<f64>() - t[1]).collect());

    let (frames, bins) = (map.n_frames(), bf.band_hz().len());
    let computed_rows = if map.elevation_mirrored {
        map.elevations_rad.iter().filter(|e| **e >= -1e-12).count()
    } else {
        map.n_elevations()
    };
    let directions = computed_rows * map.n_azimuths();
    let macs = frames as f64 * bins as f64 * directions as f64 * mics.len() as f64;
    println!(
        "energy map: {frames} frames × {bins} bins × {directions} directions ({} × {computed_rows} rows{}) × {} mics = {:.2} G complex multiply–adds; {:.2} G/s at the best time",
        map.n_azimuths(),
        if map.elevation_mirrored { ", mirrored" } else { "" },
        mics.len(),
        macs * 1e-9,
        macs * 1e-9 / best[2]
    );
    println!("found {n_reflectors} reflectors, {n_boundaries} boundaries");
}
