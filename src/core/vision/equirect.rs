//! Equirectangular images and the vertical stereo rig (SPEC §1): pixel ↔ ray, the two cameras'
//! polar angles of a 3D point, range from vertical disparity, and resampling an image under a
//! rotation. Everything vision does to a 360° image goes through these few functions, so the
//! conventions live in one place.
//!
//! Conventions: an image is W×H with W = 2H; column u, row v (0-based, pixel centres at +0.5).
//! Azimuth `λ = 2π(u+0.5)/W − π` from +y toward +x; polar angle `θ = π(v+0.5)/H` from +z (row 0
//! is the zenith). Ray `d = (sin θ sin λ, sin θ cos λ, cos θ)`. Fractional pixel coordinates
//! follow the same formulas, so `u = W(λ+π)/(2π) − 0.5`, `v = Hθ/π − 0.5`.

use nalgebra::{Rotation3, Vector3};
use rayon::prelude::*;

/// The size of an equirectangular image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Equirect {
    pub width: usize,
    pub height: usize,
}

impl Equirect {
    pub fn new(width: usize, height: usize) -> Self {
        Self { width, height }
    }

    /// Azimuth λ (radians) of a (fractional) column.
    pub fn azimuth(&self, u: f64) -> f64 {
        2.0 * std::f64::consts::PI * (u + 0.5) / self.width as f64 - std::f64::consts::PI
    }

    /// Polar angle θ (radians from +z) of a (fractional) row.
    pub fn polar(&self, v: f64) -> f64 {
        std::f64::consts::PI * (v + 0.5) / self.height as f64
    }

    /// Fractional column of an azimuth, in `[-0.5, W − 0.5)` after wrapping.
    pub fn column(&self, azimuth: f64) -> f64 {
        let tau = 2.0 * std::f64::consts::PI;
        let wrapped = (azimuth + std::f64::consts::PI).rem_euclid(tau);
        self.width as f64 * wrapped / tau - 0.5
    }

    /// Fractional row of a polar angle.
    pub fn row(&self, polar: f64) -> f64 {
        self.height as f64 * polar / std::f64::consts::PI - 0.5
    }

    /// Unit ray through a (fractional) pixel.
    ///
    /// ```
    /// use avrecon::core::vision::equirect::Equirect;
    /// let image = Equirect::new(8, 4);
    /// // The image centre looks along +y, the horizon.
    /// let d = image.ray(3.5, 1.5);
    /// assert!((d.y - 1.0).abs() < 1e-12 && d.x.abs() < 1e-12 && d.z.abs() < 1e-12);
    /// ```
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        direction(self.azimuth(u), self.polar(v))
    }

    /// The (fractional) pixel `(u, v)` a direction falls on; `None` for a zero vector.
    pub fn pixel(&self, d: &Vector3<f64>) -> Option<(f64, f64)> {
        let (azimuth, polar) = angles(d)?;
        Some((self.column(azimuth), self.row(polar)))
    }

    /// Row-major index of the pixel nearest the one a direction falls on (columns wrap, rows
    /// clamp); `None` for a zero vector.
    pub fn nearest_index(&self, d: &Vector3<f64>) -> Option<usize> {
        let (u, v) = self.pixel(d)?;
        let u = (u.round() as i64).rem_euclid(self.width as i64) as usize;
        let v = (v.round().max(0.0) as usize).min(self.height.saturating_sub(1));
        Some(v * self.width + u)
    }
}

/// The rays through the pixel centres of an image, from tables of the sines and cosines of its
/// columns' azimuths and its rows' polar angles: [`Rays::ray`] is [`Equirect::ray`] at a whole
/// pixel, to the last bit, without a sine or a cosine per pixel.
#[derive(Debug, Clone)]
pub struct Rays {
    /// `(sin λ, cos λ)` per column.
    azimuth: Vec<(f64, f64)>,
    /// `(sin θ, cos θ)` per row.
    polar: Vec<(f64, f64)>,
}

impl Rays {
    pub fn new(image: Equirect) -> Self {
        Self {
            azimuth: (0..image.width).map(|u| image.azimuth(u as f64).sin_cos()).collect(),
            polar: (0..image.height).map(|v| image.polar(v as f64).sin_cos()).collect(),
        }
    }

    /// The unit ray through the centre of pixel `(u, v)`.
    ///
    /// ```
    /// use avrecon::core::vision::equirect::{Equirect, Rays};
    /// let image = Equirect::new(8, 4);
    /// assert_eq!(Rays::new(image).ray(5, 1), image.ray(5.0, 1.0));
    /// ```
    #[inline]
    pub fn ray(&self, u: usize, v: usize) -> Vector3<f64> {
        let ((sl, cl), (st, ct)) = (self.azimuth[u], self.polar[v]);
        Vector3::new(st * sl, st * cl, ct)
    }
}

/// Unit direction of azimuth λ and polar angle θ.
pub fn direction(azimuth: f64, polar: f64) -> Vector3<f64> {
    let (sl, cl) = azimuth.sin_cos();
    let (st, ct) = polar.sin_cos();
    Vector3::new(st * sl, st * cl, ct)
}

/// `(azimuth λ, polar θ)` of a direction; `None` for a zero or non-finite vector.
pub fn angles(d: &Vector3<f64>) -> Option<(f64, f64)> {
    let n = d.norm();
    if !(n > 0.0 && n.is_finite()) {
        return None;
    }
    let azimuth = d.x.atan2(d.y);
    let polar = (d.z / n).clamp(-1.0, 1.0).acos();
    Some((azimuth, polar))
}

/// Range from the top camera of a point seen at polar angle `theta_top` in the top image and
/// `theta_top + disparity` in the bottom image, `baseline_m` below it (SPEC §1, paper eq. 1/3):
/// `r_t = B / (sin θ_t / tan(θ_t + d) − cos θ_t)`. The disparity is negative for a bottom camera
/// below the top one (a point is seen nearer the zenith from below). `None` when the rays do not
/// meet in front of the cameras (zero or wrong-signed disparity).
///
/// ```
/// use avrecon::core::vision::equirect::{range_from_disparity, stereo_polar_angles};
/// use nalgebra::Vector3;
/// let p = Vector3::new(0.3, 2.0, -0.4);
/// let (top, bottom) = stereo_polar_angles(&p, 0.2).unwrap();
/// let r = range_from_disparity(top, bottom - top, 0.2).unwrap();
/// assert!((r - p.norm()).abs() < 1e-9);
/// ```
pub fn range_from_disparity(theta_top: f64, disparity: f64, baseline_m: f64) -> Option<f64> {
    let denominator = theta_top.sin() / (theta_top + disparity).tan() - theta_top.cos();
    let range = baseline_m / denominator;
    (range.is_finite() && range > 0.0).then_some(range)
}

/// Polar angles `(θ_top, θ_bottom)` of a point given in the top camera's frame, for a bottom
/// camera `baseline_m` below the top one along −z. `None` at a camera centre.
pub fn stereo_polar_angles(p_in_top: &Vector3<f64>, baseline_m: f64) -> Option<(f64, f64)> {
    let (_, top) = angles(p_in_top)?;
    let (_, bottom) = angles(&(p_in_top + Vector3::new(0.0, 0.0, baseline_m)))?;
    Some((top, bottom))
}

/// Resample an equirectangular image under a rotation: the output pixel with ray `d` takes the
/// input's colour along `src_from_dst · d` (bilinear, wrapping in azimuth). `pixels` is row-major
/// with `channels` interleaved values per pixel.
///
/// # Panics
/// When `pixels.len() != width · height · channels`.
pub fn rotate(
    image: Equirect,
    pixels: &[f32],
    channels: usize,
    src_from_dst: &Rotation3<f64>,
) -> Vec<f32> {
    assert_eq!(pixels.len(), image.width * image.height * channels, "pixel buffer size");
    let rays = Rays::new(image);
    let mut out = vec![0.0f32; pixels.len()];
    out.par_chunks_mut(image.width * channels).enumerate().for_each(|(v, row)| {
        for (u, value) in row.chunks_exact_mut(channels).enumerate() {
            if let Some((su, sv)) = image.pixel(&(src_from_dst * rays.ray(u, v))) {
                sample_bilinear(image, pixels, channels, su, sv, value);
            }
        }
    });
    out
}

/// Bilinear sample at a fractional pixel, wrapping in azimuth and clamping at the poles.
pub fn sample_bilinear(
    image: Equirect,
    pixels: &[f32],
    channels: usize,
    u: f64,
    v: f64,
    out: &mut [f32],
) {
    let (w, h) = (image.width as i64, image.height as i64);
    let v = v.clamp(0.0, (h - 1) as f64);
    let (u0, v0) = (u.floor(), v.floor());
    let (fu, fv) = ((u - u0) as f32, (v - v0) as f32);
    let (u0, v0) = (u0 as i64, v0 as i64);
    let column = |u: i64| u.rem_euclid(w) as usize;
    let row = |v: i64| v.clamp(0, h - 1) as usize;
    for (c, value) in out.iter_mut().enumerate().take(channels) {
        let at = |uu: i64, vv: i64| pixels[(row(vv) * image.width + column(uu)) * channels + c];
        let top = at(u0, v0) * (1.0 - fu) + at(u0 + 1, v0) * fu;
        let bottom = at(u0, v0 + 1) * (1.0 - fu) + at(u0 + 1, v0 + 1) * fu;
        *value = top * (1.0 - fv) + bottom * fv;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_and_ray_are_inverse() {
        let image = Equirect::new(64, 32);
        for &(u, v) in &[(0.0, 0.0), (10.25, 3.5), (63.0, 31.0), (31.5, 15.5)] {
            let (pu, pv) = image.pixel(&image.ray(u, v)).expect("non-zero ray");
            assert!((pu - u).abs() < 1e-9 && (pv - v).abs() < 1e-9, "({u},{v}) → ({pu},{pv})");
        }
    }

    #[test]
    fn the_ray_table_is_the_ray_of_every_pixel() {
        let image = Equirect::new(64, 32);
        let rays = Rays::new(image);
        for (u, v) in (0..64).flat_map(|u| (0..32).map(move |v| (u, v))) {
            assert_eq!(rays.ray(u, v), image.ray(u as f64, v as f64), "({u},{v})");
        }
    }

    #[test]
    fn spec_axes() {
        let image = Equirect::new(400, 200);
        // Column W/4 − 0.5 looks toward −x (azimuth −π/2), row 0 near +z.
        let d = image.ray(99.5, 99.5);
        assert!((d.x + 1.0).abs() < 1e-12);
        assert!(image.ray(0.0, 0.0).z > 0.99);
    }

    #[test]
    fn disparity_is_negative_for_a_lower_bottom_camera() {
        // A point on the horizon of the top camera is seen above the horizon from below.
        let (top, bottom) =
            stereo_polar_angles(&Vector3::new(0.0, 3.0, 0.0), 0.2).expect("off-centre");
        assert!(bottom < top);
        assert!(range_from_disparity(top, 0.0, 0.2).is_none());
        assert!(range_from_disparity(top, 0.01, 0.2).is_none());
        let r = range_from_disparity(top, bottom - top, 0.2).expect("meets");
        assert!((r - 3.0).abs() < 1e-9);
    }

    #[test]
    fn rotation_round_trip_keeps_a_smooth_image() {
        let image = Equirect::new(128, 64);
        // A smooth function of direction: its rotated image is the function of the rotated ray.
        let f = |d: Vector3<f64>| (0.5 + 0.3 * d.x + 0.2 * d.y * d.z) as f32;
        let pixels: Vec<f32> = (0..64)
            .flat_map(|v| (0..128).map(move |u| (u, v)))
            .map(|(u, v)| f(image.ray(u as f64, v as f64)))
            .collect();
        let r = Rotation3::from_euler_angles(0.05, -0.03, 0.6);
        let rotated = rotate(image, &pixels, 1, &r);
        let mut worst = 0.0f32;
        for v in 4..60 {
            for u in 0..128 {
                let want = f(r * image.ray(u as f64, v as f64));
                worst = worst.max((rotated[v * 128 + u] - want).abs());
            }
        }
        assert!(worst < 0.01, "worst {worst}");
    }
}
