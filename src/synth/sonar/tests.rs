//! Behaviour of the whole simulator: where echoes land, elevation collapse, shadows, noise,
//! determinism, the example scenes and the files it writes.

use nalgebra::{Point3, Vector3};

use super::*;

const PRISM_2VIEWS: &str = include_str!("../../../examples/sonar-prism-2views/scene.json");
const PRISM_3VIEWS: &str = include_str!("../../../examples/sonar-prism-3views/scene.json");
const SHAPES: &str = include_str!("../../../examples/sonar-shapes/scene.json");

fn quiet() -> NoiseParams {
    NoiseParams { seed: 5, speckle: false, speckle_looks: 1.0, background_level: 0.0 }
}

fn sensor(rows: usize, beams: usize) -> SensorParams {
    SensorParams {
        range_min_m: 1.0,
        range_max_m: 2.0,
        rows,
        beams,
        azimuth_fov_deg: 30.0,
        elevation_fov_deg: 14.0,
        gain_db: 0.0,
        ..SensorParams::default()
    }
}

fn ypr(position_m: [f64; 3], ypr_deg: [f64; 3]) -> PoseSpec {
    PoseSpec { position_m, rotation: RotationSpec::from_ypr_deg(ypr_deg) }
}

fn scene(sensor: SensorParams, objects: Vec<ObjectSpec>, poses: &[PoseSpec]) -> SonarScene {
    SonarScene {
        name: None,
        sensor,
        objects,
        views: poses.iter().map(|&pose| ViewSpec { pose, turntable_yaw_deg: 0.0 }).collect(),
        turntable: None,
        noise: quiet(),
        render: RenderParams::default(),
        truth: TruthSpec::default(),
    }
}

fn quad(corners: [Point3<f64>; 4]) -> ObjectSpec {
    ObjectSpec::Mesh(MeshSpec {
        vertices_m: corners.iter().map(|p| [p.x, p.y, p.z]).collect(),
        triangles: vec![[0, 1, 2], [0, 2, 3]],
        position_m: None,
        rotation: None,
        reflectivity: None,
    })
}

/// A square of side `size_m` centred on `p_in_sonar`, facing the sonar, placed by `pose`.
fn facet(pose: &PoseSpec, p_in_sonar: Point3<f64>, size_m: f64) -> ObjectSpec {
    let n = p_in_sonar.coords.normalize();
    let u = n.cross(&Vector3::z()).normalize() * (size_m / 2.0);
    let v = n.cross(&u).normalize() * (size_m / 2.0);
    let world = pose.pose().expect("pose");
    quad([(u + v), (u - v), (-u - v), (-u + v)].map(|d| world.to_world(&(p_in_sonar + d))))
}

fn at(range_m: f64, azimuth_rad: f64, elevation_rad: f64) -> Point3<f64> {
    Spherical { range_m, azimuth_rad, elevation_rad }.to_point()
}

fn nonzero(frame: &PolarImage) -> Vec<(usize, usize)> {
    (0..frame.rows)
        .flat_map(|i| (0..frame.cols).map(move |j| (i, j)))
        .filter(|&(i, j)| frame.get(i, j) > 0.0)
        .collect()
}

#[test]
fn a_small_facet_lands_in_the_pixel_the_geometry_predicts() {
    let s = sensor(200, 32);
    let g = s.geometry();
    let spacing = g.beam_azimuths_rad[1] - g.beam_azimuths_rad[0];
    let pose = ypr([0.4, -0.2, 0.9], [25.0, -20.0, 5.0]);
    for (row, col, elevation_deg) in [(37, 20, 3.0), (150, 3, -5.5), (99, 31, 0.0)] {
        let range_m = g.range_of_row(row as f64);
        let p =
            at(range_m, g.beam_azimuths_rad[col] + 0.1 * spacing, f64::to_radians(elevation_deg));
        let mut sc = scene(s.clone(), vec![facet(&pose, p, 0.6 * spacing * range_m)], &[pose]);
        sc.render.azimuth_rays = 8;
        let capture = render(&sc).expect("renders");
        let frame = &capture.frames[0];
        assert_eq!(nonzero(frame), vec![(row, col)], "facet at row {row}, col {col}");
        // The geometry's inverse maps the facet back onto the same pixel.
        assert_eq!(g.row_of_range(range_m).round() as usize, row);
        assert_eq!(g.col_of_azimuth(Spherical::from_point(&p).azimuth_rad).round() as usize, col);
    }
}

#[test]
fn echoes_at_one_range_and_beam_but_different_elevations_add_up() {
    let s = sensor(100, 16);
    let g = s.geometry();
    let pose = ypr([0.0; 3], [0.0; 3]);
    let (row, col) = (40, 7);
    let r = g.range_of_row(row as f64);
    let lower = facet(&pose, at(r, g.beam_azimuths_rad[col], (-4f64).to_radians()), 0.01);
    let upper = facet(&pose, at(r, g.beam_azimuths_rad[col], 3f64.to_radians()), 0.015);
    let value = |objects: Vec<ObjectSpec>| {
        let mut sc = scene(s.clone(), objects, &[pose]);
        sc.sensor.gain_db = 20.0;
        let frame = render(&sc).expect("renders").frames.remove(0);
        assert_eq!(nonzero(&frame), vec![(row, col)]);
        f64::from(frame.get(row, col))
    };
    let (a, b) = (value(vec![lower.clone()]), value(vec![upper.clone()]));
    let both = value(vec![lower, upper]);
    assert!(a > 0.01 && b > 0.01 && a + b < 1.0, "{a} {b}");
    assert!((both - (a + b)).abs() <= 2.0 / 65535.0, "{both} vs {a} + {b}");
}

#[test]
fn an_occluder_casts_an_acoustic_shadow_on_what_lies_behind() {
    let s = sensor(200, 33);
    let g = s.geometry();
    let pose = ypr([0.0; 3], [0.0; 3]);
    let wall = quad(
        [[-1.0, 1.8, -1.0], [1.0, 1.8, -1.0], [1.0, 1.8, 1.0], [-1.0, 1.8, 1.0]].map(Point3::from),
    );
    let post = quad(
        [[-0.03, 1.3, -1.0], [0.03, 1.3, -1.0], [0.03, 1.3, 1.0], [-0.03, 1.3, 1.0]]
            .map(Point3::from),
    );
    let frame =
        |objects| render(&scene(s.clone(), objects, &[pose])).expect("renders").frames.remove(0);
    let (behind, free) = (16, 27);
    // The wall lies at 1.8 m / (cos θ cos φ): 1.80–1.85 m over these beams and the aperture.
    let wall_rows = || g.row_of_range(1.8).floor() as usize..=g.row_of_range(1.86).ceil() as usize;
    let sum =
        |f: &PolarImage, col: usize| wall_rows().map(|i| f64::from(f.get(i, col))).sum::<f64>();
    let open = frame(vec![wall.clone()]);
    assert!(sum(&open, behind) > 0.01, "the wall is seen without the post");
    let post_row = g.row_of_range(1.3).round() as usize;
    let beyond = g.row_of_range(1.35).ceil() as usize;
    // Both orders: the nearest surface must win whatever order the objects come in.
    for objects in [vec![wall.clone(), post.clone()], vec![post, wall]] {
        let shadowed = frame(objects);
        assert!(f64::from(shadowed.get(post_row, behind)) > 0.0, "the post itself echoes");
        assert!((beyond..g.rows).all(|i| shadowed.get(i, behind) == 0.0), "shadow behind it");
        assert!(sum(&shadowed, free) > 0.01, "beams beside the post see the wall");
    }
}

#[test]
fn same_seed_gives_the_same_bytes_and_another_seed_does_not() {
    let sc = SonarScene::from_json(PRISM_2VIEWS).expect("example parses");
    let a = files(&render(&sc).expect("renders")).expect("encodes");
    let b = files(&render(&sc).expect("renders")).expect("encodes");
    assert_eq!(a, b);
    let mut other = sc.clone();
    other.noise.seed += 1;
    let c = files(&render(&other).expect("renders")).expect("encodes");
    assert_eq!(a.len(), c.len());
    assert_ne!(a[0].1, c[0].1, "frame_0.png must change with the seed");
    assert_eq!(a.last(), c.last(), "truth.json does not depend on the seed");
}

#[test]
fn background_noise_has_its_mean_and_speckle_has_unit_mean_in_the_frame() {
    let mut empty = scene(sensor(256, 64), vec![], &[ypr([0.0; 3], [0.0; 3])]);
    empty.noise =
        NoiseParams { seed: 9, speckle: true, speckle_looks: 1.0, background_level: 0.05 };
    let f = &render(&empty).expect("renders").frames[0];
    let mean = f.data.iter().map(|&v| f64::from(v)).sum::<f64>() / f.data.len() as f64;
    assert!((mean / 0.05 - 1.0).abs() < 0.03, "background mean {mean}");

    // A seabed seen at a grazing angle fills many pixels; speckle multiplies each by a
    // unit-mean, unit-variance (one look) factor.
    let seabed = ObjectSpec::Seabed(SeabedSpec { z_m: -0.5, extent: None, reflectivity: None });
    let mut sc = scene(sensor(128, 64), vec![seabed], &[ypr([0.0; 3], [0.0, -20.0, 0.0])]);
    sc.sensor.gain_db = 20.0;
    let clean = render(&sc).expect("renders").frames.remove(0);
    // Same seed, so the same sub-rays: only the speckle differs.
    sc.noise = NoiseParams { speckle: true, speckle_looks: 1.0, ..quiet() };
    let noisy = render(&sc).expect("renders").frames.remove(0);
    let ratios: Vec<f64> = clean
        .data
        .iter()
        .zip(&noisy.data)
        .filter(|(c, _)| **c > 0.002)
        .map(|(c, n)| f64::from(*n) / f64::from(*c))
        .collect();
    assert!(ratios.len() > 3000, "{} seabed pixels", ratios.len());
    assert!(noisy.data.iter().all(|&v| v < 1.0), "no clamping, or the statistics are biased");
    let m = ratios.iter().sum::<f64>() / ratios.len() as f64;
    let var = ratios.iter().map(|r| (r - m) * (r - m)).sum::<f64>() / ratios.len() as f64;
    assert!((m - 1.0).abs() < 0.05, "speckle mean {m}");
    assert!((var - 1.0).abs() < 0.15, "speckle variance {var}");
}

/// Pixel (row, col) of each truth point in frame `k`, from the geometry.
fn truth_pixels(capture: &SonarCapture, k: usize) -> Vec<(f64, f64)> {
    let points = capture.truth["points_m"].as_array().expect("points");
    points
        .iter()
        .map(|p| {
            let p: [f64; 3] = serde_json::from_value(p.clone()).expect("xyz");
            let s = Spherical::from_point(&capture.world_from_sonar[k].to_sensor(&Point3::from(p)));
            (
                capture.geometry.row_of_range(s.range_m),
                capture.geometry.col_of_azimuth(s.azimuth_rad),
            )
        })
        .collect()
}

#[test]
fn the_paper_prism_is_bright_where_its_corners_project_and_shadows_the_seabed() {
    let sc = SonarScene::from_json(PRISM_2VIEWS).expect("example parses");
    let capture = render(&sc).expect("renders");
    assert_eq!(capture.frames.len(), 2);
    for (k, f) in capture.frames.iter().enumerate() {
        let px = truth_pixels(&capture, k);
        assert_eq!(px.len(), 3, "the prism's three top corners");
        let rows = px.iter().map(|p| p.0);
        let cols = px.iter().map(|p| p.1);
        let (r0, r1) = (rows.clone().fold(f64::INFINITY, f64::min), rows.fold(0.0, f64::max));
        let (c0, c1) = (cols.clone().fold(f64::INFINITY, f64::min), cols.fold(0.0, f64::max));
        assert!(r0 > 10.0 && r1 < f.rows as f64 - 10.0 && c0 > 5.0 && c1 < f.cols as f64 - 5.0);
        let window = |rows: std::ops::Range<usize>, cols: std::ops::Range<usize>| {
            let n = (rows.len() * cols.len()) as f64;
            let v: Vec<f64> = rows
                .flat_map(|i| cols.clone().map(move |j| (i, j)))
                .map(|(i, j)| f64::from(f.get(i, j)))
                .collect();
            (v.iter().sum::<f64>() / n, v.iter().copied().fold(0.0, f64::max))
        };
        let (prism_mean, prism_max) =
            window(r0 as usize..r1 as usize + 1, c0 as usize..c1 as usize + 1);
        let mut sorted = f.data.clone();
        sorted.sort_by(f32::total_cmp);
        let median = f64::from(sorted[sorted.len() / 2]);
        assert!(prism_max > 0.6, "view {k}: brightest prism pixel {prism_max}");
        assert!(prism_mean > 4.0 * median, "view {k}: prism {prism_mean} vs median {median}");
        // Behind the prism (longer range, same beams) the seabed is in its shadow; the same
        // ranges in beams well to the side show the seabed. Looking 54–60° down, the side faces
        // image up to ~60 rows (0.12 m) past the top corners, the shadow after them.
        let centre_col = ((c0 + c1) / 2.0) as usize;
        let shadow_rows = r1 as usize + 75..r1 as usize + 115;
        let side = if centre_col > f.cols / 2 { centre_col - 40 } else { centre_col + 40 };
        let (behind, _) = window(shadow_rows.clone(), centre_col - 2..centre_col + 3);
        let (beside, _) = window(shadow_rows, side - 2..side + 3);
        assert!(behind < 0.5 * beside, "view {k}: shadow {behind} vs seabed {beside}");
    }
}

#[test]
fn a_corner_behind_the_prism_is_not_visible_in_the_truth() {
    // Three views of the prism, each with a face square to the sonar: the bottom corner behind
    // that face is hidden (a different one in each view); the top corners are all in sight over
    // the top face, and so are the two bottom corners of the front face.
    let mut sc = SonarScene::from_json(PRISM_3VIEWS).expect("example parses");
    sc.truth.points = TruthPoints::Vertices;
    let capture = render(&sc).expect("renders");
    let mut hidden_per_view = Vec::new();
    for view in capture.truth["views"].as_array().expect("views") {
        let hidden: Vec<usize> = view["points"]
            .as_array()
            .expect("points")
            .iter()
            .enumerate()
            .filter(|(_, p)| p["visible"] == false)
            .map(|(i, _)| i)
            .collect();
        hidden_per_view.push(hidden);
    }
    let z = |i: usize| capture.truth["points_m"][i][2].as_f64().expect("z");
    for hidden in &hidden_per_view {
        assert_eq!(hidden.len(), 1, "{hidden_per_view:?}");
        assert_eq!(z(hidden[0]), 0.0, "a bottom corner: {hidden_per_view:?}");
    }
    let mut all: Vec<usize> = hidden_per_view.concat();
    all.sort_unstable();
    all.dedup();
    assert_eq!(all.len(), 3, "{hidden_per_view:?}");
}

#[test]
fn the_other_examples_render_with_their_truth_in_view() {
    for (text, views, points) in [(PRISM_3VIEWS, 3, 3), (SHAPES, 2, 5)] {
        let sc = SonarScene::from_json(text).expect("example parses");
        let capture = render(&sc).expect("renders");
        assert_eq!(capture.frames.len(), views);
        assert_eq!(capture.truth["points_m"].as_array().map(Vec::len), Some(points));
        for view in capture.truth["views"].as_array().expect("views") {
            for p in view["points"].as_array().expect("points") {
                assert_eq!(p["in_fan"], true, "{p}");
            }
        }
    }
}

#[test]
fn turning_the_target_looks_like_the_sonar_at_the_manifest_pose() {
    let prism = ObjectSpec::Prism(PrismSpec {
        position_m: [1.5, 1.5, 0.0],
        yaw_deg: 10.0,
        side_m: 0.11,
        height_m: 0.22,
        reflectivity: None,
    });
    let pose = ypr([0.67, 0.67, 0.79], [-45.0, -30.0, 0.0]);
    let mut turned = scene(sensor(256, 64), vec![prism], &[pose]);
    turned.sensor.gain_db = 25.0;
    turned.views[0].turntable_yaw_deg = 40.0;
    let a = render(&turned).expect("renders");
    let mut moved = turned.clone();
    moved.views[0] = ViewSpec {
        pose: serde_json::from_value(a.manifest["views"][0]["pose"].clone()).expect("pose"),
        turntable_yaw_deg: 0.0,
    };
    let b = render(&moved).expect("renders");
    let total: f64 = a.frames[0].data.iter().map(|&v| f64::from(v)).sum();
    let diff: f64 =
        a.frames[0].data.iter().zip(&b.frames[0].data).map(|(x, y)| f64::from((x - y).abs())).sum();
    assert!(total > 1.0, "the prism is seen ({total})");
    assert!(diff <= 1e-3 * total, "{diff} of {total}");
    // ...and not like the unturned target.
    let mut unturned = turned.clone();
    unturned.views[0].turntable_yaw_deg = 0.0;
    let c = render(&unturned).expect("renders");
    let diff: f64 =
        a.frames[0].data.iter().zip(&c.frames[0].data).map(|(x, y)| f64::from((x - y).abs())).sum();
    assert!(diff > 0.2 * total);
}

#[test]
fn files_are_a_sonar_job_with_16_bit_frames_and_the_truth() {
    let sc = SonarScene::from_json(PRISM_2VIEWS).expect("example parses");
    let capture = render(&sc).expect("renders");
    let out = files(&capture).expect("encodes");
    let names: Vec<&str> = out.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["frame_0.png", "frame_1.png", "manifest.json", "truth.json"]);
    for (k, (_, bytes)) in out[..2].iter().enumerate() {
        let img = image::load_from_memory(bytes).expect("png").into_luma16();
        assert_eq!((img.height() as usize, img.width() as usize), (512, 128));
        let f = &capture.frames[k];
        for (i, j) in [(0, 0), (100, 5), (300, 64), (511, 127)] {
            let stored = img.get_pixel(j as u32, i as u32).0[0];
            assert_eq!(f64::from(stored), (f64::from(f.get(i, j)) * 65535.0).round());
        }
    }
    let manifest: Value = serde_json::from_slice(&out[2].1).expect("json");
    assert_eq!(manifest["kind"], "sonar");
    assert_eq!(manifest["options"], json!({}));
    for key in ["range_min_m", "range_max_m", "azimuth_fov_deg", "elevation_fov_deg"] {
        assert!(manifest["sensor"][key].is_f64(), "{key}");
    }
    for (k, view) in manifest["views"].as_array().expect("views").iter().enumerate() {
        assert_eq!(view["frame"], k);
        let pose: PoseSpec = serde_json::from_value(view["pose"].clone()).expect("SPEC pose");
        let expected = &capture.world_from_sonar[k];
        assert!((pose.pose().expect("pose").position_m() - expected.position_m()).norm() < 1e-12);
    }
    let truth: Value = serde_json::from_slice(&out[3].1).expect("json");
    assert_eq!(manifest["truth"], truth);
    // The example is the paper's setup: its truth is Table II's ground truth.
    let table = [[1.564, 1.500, 0.220], [1.468, 1.555, 0.220], [1.468, 1.445, 0.220]];
    let points: Vec<[f64; 3]> = serde_json::from_value(truth["points_m"].clone()).expect("xyz");
    assert_eq!(points.len(), 3);
    for (p, t) in points.iter().zip(table) {
        assert!((Vector3::from(*p) - Vector3::from(t)).norm() < 1e-3, "{p:?}");
    }
    assert_eq!(truth["edges"].as_array().map(Vec::len), Some(3));
}

#[test]
fn eight_bit_output_is_quantised_to_255_levels() {
    let mut sc = SonarScene::from_json(PRISM_2VIEWS).expect("example parses");
    sc.sensor.bit_depth = 8;
    let capture = render(&sc).expect("renders");
    assert!(capture.frames[0].data.iter().all(|&v| (v * 255.0 - (v * 255.0).round()).abs() < 1e-4));
    let out = files(&capture).expect("encodes");
    let img = image::load_from_memory(&out[0].1).expect("png");
    assert_eq!(img.color(), image::ColorType::L8);
}

#[test]
fn render_refuses_an_invalid_scene_built_in_code() {
    let mut sc = scene(sensor(64, 16), vec![], &[ypr([0.0; 3], [0.0; 3])]);
    sc.render.elevation_rays = 0;
    match render(&sc) {
        Err(SynthError::Invalid { field, .. }) => assert_eq!(field, "/render/elevation_rays"),
        other => panic!("{other:?}"),
    }
}
