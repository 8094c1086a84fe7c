//! `floor_plan.png`: the room result seen from above, drawn from the result JSON itself, so the
//! picture shows exactly what the result says and a person checks it at a glance.
//!
//! Looking down −z: +x to the right, +y up; a light grid every metre (darker every 5 m) and
//! the origin's axes (+x red, +y green). Each boundary of `room.boundaries` is a thick line on
//! its side, coloured by what measured it (vision green, sound orange, both purple, neither —
//! placed from `array_height_m` — grey); a wall side with no boundary (`null`) is not drawn.
//! Vertical planes of `planes` that are not boundaries are thin dark lines over their extent;
//! cuboids are filled tan rectangles; the top camera a black disc, the bottom camera a black
//! ring, the array centre a blue disc, the loudspeaker a red disc, each reflection point of an
//! accepted reflector a small orange dot. Only finite numbers are drawn, and the view is limited
//! to [`MAX_EXTENT_M`] about the sensors, so a wrong far plane shows as a line running off the
//! edge rather than shrinking the room to a dot.

use image::{Rgb, RgbImage};
use imageproc::drawing::{
    draw_filled_circle_mut, draw_filled_rect_mut, draw_hollow_circle_mut, draw_hollow_rect_mut,
    draw_line_segment_mut,
};
use imageproc::rect::Rect;
use serde_json::Value;

/// The longest side of the picture, pixels.
const MAX_PIXELS: f64 = 900.0;
/// The most pixels per metre (a small room is not blown up past this).
const MAX_SCALE: f64 = 160.0;
/// Margin around what is drawn, metres.
const MARGIN_M: f64 = 0.5;
/// The view extends at most this far from the sensors (or the origin), metres.
pub const MAX_EXTENT_M: f64 = 25.0;

const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const GRID: Rgb<u8> = Rgb([232, 232, 232]);
const GRID_5: Rgb<u8> = Rgb([200, 200, 200]);
const VISION: Rgb<u8> = Rgb([34, 139, 34]);
const AUDIO: Rgb<u8> = Rgb([232, 120, 20]);
const BOTH: Rgb<u8> = Rgb([128, 48, 160]);
const PLACED: Rgb<u8> = Rgb([150, 150, 150]);
const PLANE: Rgb<u8> = Rgb([60, 60, 60]);
const CUBOID: Rgb<u8> = Rgb([222, 196, 150]);
const CUBOID_EDGE: Rgb<u8> = Rgb([140, 100, 50]);

fn num(v: &Value) -> Option<f64> {
    v.as_f64().filter(|x| x.is_finite())
}

fn xy(v: &Value) -> Option<[f64; 2]> {
    Some([num(&v[0])?, num(&v[1])?])
}

/// Metres to pixels: x right, y up.
struct View {
    min: [f64; 2],
    max: [f64; 2],
    scale: f64,
    size: (u32, u32),
}

impl View {
    fn fit(points: &[[f64; 2]], centre: [f64; 2]) -> Self {
        let clamp = |p: [f64; 2]| {
            [
                p[0].clamp(centre[0] - MAX_EXTENT_M, centre[0] + MAX_EXTENT_M),
                p[1].clamp(centre[1] - MAX_EXTENT_M, centre[1] + MAX_EXTENT_M),
            ]
        };
        let (mut min, mut max) =
            ([centre[0] - 1.0, centre[1] - 1.0], [centre[0] + 1.0, centre[1] + 1.0]);
        for p in points.iter().copied().map(clamp) {
            for k in 0..2 {
                min[k] = min[k].min(p[k]);
                max[k] = max[k].max(p[k]);
            }
        }
        let (min, max) =
            ([min[0] - MARGIN_M, min[1] - MARGIN_M], [max[0] + MARGIN_M, max[1] + MARGIN_M]);
        let span = (max[0] - min[0]).max(max[1] - min[1]);
        let scale = (MAX_PIXELS / span).min(MAX_SCALE);
        let size = (
            ((max[0] - min[0]) * scale).round().max(1.0) as u32,
            ((max[1] - min[1]) * scale).round().max(1.0) as u32,
        );
        Self { min, max, scale, size }
    }

    fn px(&self, p: [f64; 2]) -> (f32, f32) {
        let x = (p[0] - self.min[0]) * self.scale;
        let y = (self.max[1] - p[1]) * self.scale;
        // Far points stay a few pixels off the canvas: a line toward them runs off its edge.
        let limit = f64::from(self.size.0.max(self.size.1)) * 4.0;
        (x.clamp(-limit, limit) as f32, y.clamp(-limit, limit) as f32)
    }
}

/// A line `width` pixels wide (parallel offsets of a one-pixel line).
fn thick_line(img: &mut RgbImage, a: (f32, f32), b: (f32, f32), width: i32, colour: Rgb<u8>) {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let length = (dx * dx + dy * dy).sqrt().max(1e-6);
    let (nx, ny) = (-dy / length, dx / length);
    for k in -(width / 2)..=(width - 1) / 2 {
        let o = k as f32;
        draw_line_segment_mut(
            img,
            (a.0 + nx * o, a.1 + ny * o),
            (b.0 + nx * o, b.1 + ny * o),
            colour,
        );
    }
}

/// The colour of what measured a boundary or plane, from its `sources`.
fn source_colour(sources: &Value) -> Rgb<u8> {
    let has = |s: &str| sources.as_array().is_some_and(|a| a.iter().any(|v| v == s));
    match (has("vision"), has("audio")) {
        (true, true) => BOTH,
        (true, false) => VISION,
        (false, true) => AUDIO,
        (false, false) => PLACED,
    }
}

/// The floor plan of a room result (module docs), as PNG bytes.
///
/// # Errors
/// When the PNG cannot be encoded.
pub fn render(result: &Value) -> Result<Vec<u8>, String> {
    let sensors = &result["sensors"];
    let sensor_points: Vec<[f64; 2]> =
        ["top_camera_m", "bottom_camera_m", "array_centre_m", "source_m"]
            .iter()
            .filter_map(|k| xy(&sensors[*k]))
            .collect();
    let centre = if sensor_points.is_empty() {
        [0.0, 0.0]
    } else {
        let n = sensor_points.len() as f64;
        [
            sensor_points.iter().map(|p| p[0]).sum::<f64>() / n,
            sensor_points.iter().map(|p| p[1]).sum::<f64>() / n,
        ]
    };
    let room = &result["room"];
    let (room_min, room_max) = (&room["min_m"], &room["max_m"]);
    let mut points = sensor_points.clone();
    points.push([0.0, 0.0]);
    for corner in [room_min, room_max] {
        for (k, v) in [0usize, 1].iter().map(|k| (*k, num(&corner[*k]))) {
            if let Some(v) = v {
                let mut p = centre;
                p[k] = v;
                points.push(p);
            }
        }
    }
    let planes = result["planes"].as_array().cloned().unwrap_or_default();
    let cuboids = result["cuboids"].as_array().cloned().unwrap_or_default();
    for c in &cuboids {
        points.extend([xy(&c["min_m"]), xy(&c["max_m"])].into_iter().flatten());
    }
    for p in &planes {
        if p["role"] == "object" && p["axis"] != "z" {
            points.extend([xy(&p["bounds_min_m"]), xy(&p["bounds_max_m"])].into_iter().flatten());
        }
    }
    let view = View::fit(&points, centre);
    let mut img = RgbImage::from_pixel(view.size.0, view.size.1, WHITE);

    // The metre grid and the origin's axes.
    let (w, h) = (view.size.0 as f32, view.size.1 as f32);
    for m in (view.min[0].ceil() as i64)..=(view.max[0].floor() as i64) {
        let (x, _) = view.px([m as f64, 0.0]);
        draw_line_segment_mut(&mut img, (x, 0.0), (x, h), if m % 5 == 0 { GRID_5 } else { GRID });
    }
    for m in (view.min[1].ceil() as i64)..=(view.max[1].floor() as i64) {
        let (_, y) = view.px([0.0, m as f64]);
        draw_line_segment_mut(&mut img, (0.0, y), (w, y), if m % 5 == 0 { GRID_5 } else { GRID });
    }
    let origin = view.px([0.0, 0.0]);
    thick_line(&mut img, origin, view.px([0.5, 0.0]), 2, Rgb([220, 30, 30]));
    thick_line(&mut img, origin, view.px([0.0, 0.5]), 2, Rgb([30, 170, 30]));

    // Cuboids under everything else.
    for c in &cuboids {
        let (Some(a), Some(b)) = (xy(&c["min_m"]), xy(&c["max_m"])) else { continue };
        let (p, q) = (view.px([a[0], b[1]]), view.px([b[0], a[1]]));
        let (width, height) = ((q.0 - p.0).max(1.0) as u32, (q.1 - p.1).max(1.0) as u32);
        let rect = Rect::at(p.0 as i32, p.1 as i32).of_size(width, height);
        draw_filled_rect_mut(&mut img, rect, CUBOID);
        draw_hollow_rect_mut(&mut img, rect, CUBOID_EDGE);
    }

    // Object planes: a segment across their extent at their offset.
    for p in planes.iter().filter(|p| p["role"] == "object") {
        let (Some(lo), Some(hi), Some(offset)) =
            (xy(&p["bounds_min_m"]), xy(&p["bounds_max_m"]), num(&p["offset_m"]))
        else {
            continue;
        };
        let (a, b) = match p["axis"].as_str() {
            Some("x") => ([offset, lo[1]], [offset, hi[1]]),
            Some("y") => ([lo[0], offset], [hi[0], offset]),
            _ => continue,
        };
        thick_line(&mut img, view.px(a), view.px(b), 2, PLANE);
    }

    // The room's walls: each side at its offset, between the neighbouring sides (or the view's
    // edge where a neighbour is not known).
    let coordinate = |v: &Value, k: usize, fallback: f64| num(&v[k]).unwrap_or(fallback);
    let (x0, x1) = (coordinate(room_min, 0, view.min[0]), coordinate(room_max, 0, view.max[0]));
    let (y0, y1) = (coordinate(room_min, 1, view.min[1]), coordinate(room_max, 1, view.max[1]));
    for b in room["boundaries"].as_array().into_iter().flatten() {
        let Some(offset) = num(&b["offset_m"]) else { continue };
        let (a, z) = match b["side"].as_str() {
            Some("-x" | "+x") => ([offset, y0], [offset, y1]),
            Some("-y" | "+y") => ([x0, offset], [x1, offset]),
            _ => continue,
        };
        thick_line(&mut img, view.px(a), view.px(z), 5, source_colour(&b["sources"]));
    }

    // Reflection points of accepted reflectors.
    for r in result["reflectors"].as_array().into_iter().flatten() {
        if r["accepted"] == false {
            continue;
        }
        if let Some(p) = xy(&r["point_m"]) {
            let (x, y) = view.px(p);
            draw_filled_circle_mut(&mut img, (x as i32, y as i32), 3, AUDIO);
        }
    }

    // The sensors on top.
    let radius = ((0.08 * view.scale) as i32).clamp(4, 9);
    let disc = |img: &mut RgbImage, key: &str, colour: Rgb<u8>| {
        if let Some(p) = xy(&sensors[key]) {
            let (x, y) = view.px(p);
            draw_filled_circle_mut(img, (x as i32, y as i32), radius, colour);
        }
    };
    disc(&mut img, "top_camera_m", Rgb([0, 0, 0]));
    disc(&mut img, "array_centre_m", Rgb([40, 90, 220]));
    disc(&mut img, "source_m", Rgb([210, 30, 30]));
    if let Some(p) = xy(&sensors["bottom_camera_m"]) {
        let (x, y) = view.px(p);
        draw_hollow_circle_mut(&mut img, (x as i32, y as i32), radius + 3, Rgb([0, 0, 0]));
    }

    let mut png = Vec::new();
    image::DynamicImage::ImageRgb8(img)
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| format!("floor plan PNG: {e}"))?;
    Ok(png)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn decode(png: &[u8]) -> RgbImage {
        image::load_from_memory(png).expect("png").to_rgb8()
    }

    #[test]
    fn a_four_by_three_room_is_drawn_to_scale_with_its_walls_coloured_by_source() {
        let result = json!({
            "room": {"min_m": [-1.0, -1.0, -1.2], "max_m": [3.0, 2.0, 1.6], "boundaries": [
                {"side": "-x", "offset_m": -1.0, "sources": ["vision"]},
                {"side": "+x", "offset_m": 3.0, "sources": ["audio"]},
                {"side": "-y", "offset_m": -1.0, "sources": ["vision", "audio"]},
                {"side": "+y", "offset_m": 2.0, "sources": []},
            ]},
            "planes": [], "cuboids": [{"min_m": [0.5, 0.5, -1.2], "max_m": [1.5, 1.0, -0.4]}],
            "reflectors": [],
            "sensors": {"top_camera_m": [0.0, 0.0, 0.0], "bottom_camera_m": null,
                        "array_centre_m": null, "source_m": null},
        });
        let img = decode(&render(&result).expect("renders"));
        // 4 m + 2 × 0.5 m margin wide, 3 m + 1 m high, at 160 px/m.
        assert_eq!(img.dimensions(), (800, 640));
        let at =
            |x: f64, y: f64| *img.get_pixel(((x + 1.5) * 160.0) as u32, ((2.5 - y) * 160.0) as u32);
        assert_eq!(at(-1.0, 0.5), VISION, "-x seen");
        assert_eq!(at(3.0 - 0.004, 0.5), AUDIO, "+x heard");
        assert_eq!(at(1.0, -1.0), BOTH, "-y both");
        assert_eq!(at(1.0, 2.0), PLACED, "+y placed");
        assert_eq!(at(1.0, 0.75), CUBOID, "the cuboid inside");
        assert_eq!(at(0.0, 0.0), Rgb([0, 0, 0]), "the camera at the origin");
        assert_eq!(at(2.5, 1.5), WHITE, "empty floor");
    }

    #[test]
    fn a_missing_side_is_not_drawn_and_a_far_plane_does_not_shrink_the_room() {
        let result = json!({
            "room": {"min_m": [-1.0, null, -1.0], "max_m": [2.0, 6900.0, 2.0], "boundaries": [
                {"side": "-x", "offset_m": -1.0, "sources": ["vision"]},
                {"side": "+y", "offset_m": 6900.0, "sources": ["vision"]},
            ]},
            "planes": [], "cuboids": [], "reflectors": [],
            "sensors": {"top_camera_m": [0.0, 0.0, 0.0]},
        });
        let img = decode(&render(&result).expect("renders"));
        let (w, h) = img.dimensions();
        assert!(w <= 900 && h <= 900, "{w}×{h}");
        // The view stops at MAX_EXTENT_M: at least 10 px per metre remain.
        assert!(f64::from(h) / (MAX_EXTENT_M + 1.0 + 2.0 * MARGIN_M) >= 10.0);
        let greens = img.pixels().filter(|p| **p == VISION).count();
        assert!(greens > 0, "-x is drawn");
        assert!(img.pixels().all(|p| *p != AUDIO && *p != PLACED));
    }
}
