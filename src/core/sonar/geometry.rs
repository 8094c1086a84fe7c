//! The imaging geometry of a forward-looking sonar (SPEC §1 sonar frame, §3 sonar job) and the
//! polar image it produces. Shared by the simulator, the ARIS reader and the measurement code.
//!
//! Sonar frame: +y boresight, +x right, +z up. Azimuth θ from +y toward +x, elevation φ from the
//! x–y plane toward +z: `p = r (cos φ sin θ, cos φ cos θ, sin φ)` (paper eq. 4).
//! A polar image has one row per range bin (row 0 nearest) and one column per beam (column 0 the
//! leftmost, most negative azimuth).

use nalgebra::{Point3, Vector3};

/// Where each pixel of a polar image looks.
#[derive(Debug, Clone, PartialEq)]
pub struct SonarGeometry {
    /// Near edge of row 0, metres.
    pub range_min_m: f64,
    /// Far edge of the last row, metres.
    pub range_max_m: f64,
    /// Number of range bins (image rows).
    pub rows: usize,
    /// Azimuth of each beam centre (image column), radians, strictly increasing.
    pub beam_azimuths_rad: Vec<f64>,
    /// Full elevation aperture, radians; elevations lie in `[-fov/2, +fov/2]`.
    pub elevation_fov_rad: f64,
}

impl SonarGeometry {
    /// Uniform beams: column j of N at `−fov/2 + j·fov/(N−1)` (SPEC §3).
    pub fn uniform(
        range_min_m: f64,
        range_max_m: f64,
        rows: usize,
        beams: usize,
        azimuth_fov_rad: f64,
        elevation_fov_rad: f64,
    ) -> Self {
        let beam_azimuths_rad = (0..beams)
            .map(|j| {
                if beams == 1 {
                    0.0
                } else {
                    -azimuth_fov_rad / 2.0 + j as f64 * azimuth_fov_rad / (beams - 1) as f64
                }
            })
            .collect();
        Self { range_min_m, range_max_m, rows, beam_azimuths_rad, elevation_fov_rad }
    }

    pub fn beams(&self) -> usize {
        self.beam_azimuths_rad.len()
    }

    /// Range bin height Δ = (range_max − range_min) / rows.
    pub fn range_step_m(&self) -> f64 {
        (self.range_max_m - self.range_min_m) / self.rows as f64
    }

    /// Range at the centre of row `row` (fractional rows allowed, for sub-pixel features).
    pub fn range_of_row(&self, row: f64) -> f64 {
        self.range_min_m + (row + 0.5) * self.range_step_m()
    }

    /// Fractional row whose centre lies at `range_m`.
    pub fn row_of_range(&self, range_m: f64) -> f64 {
        (range_m - self.range_min_m) / self.range_step_m() - 0.5
    }

    /// Azimuth at fractional column `col`, interpolating linearly between beam centres
    /// (and extrapolating with the end spacing outside them).
    pub fn azimuth_of_col(&self, col: f64) -> f64 {
        let az = &self.beam_azimuths_rad;
        match az.len() {
            0 => 0.0,
            1 => az[0],
            n => {
                let j = (col.floor() as isize).clamp(0, n as isize - 2) as usize;
                let t = col - j as f64;
                az[j] + t * (az[j + 1] - az[j])
            }
        }
    }

    /// Fractional column whose azimuth is `azimuth_rad` (inverse of [`Self::azimuth_of_col`]).
    pub fn col_of_azimuth(&self, azimuth_rad: f64) -> f64 {
        let az = &self.beam_azimuths_rad;
        match az.len() {
            0 => 0.0,
            1 => 0.0,
            n => {
                let j = az.partition_point(|&a| a <= azimuth_rad).saturating_sub(1).min(n - 2);
                j as f64 + (azimuth_rad - az[j]) / (az[j + 1] - az[j])
            }
        }
    }

    /// Azimuth limits of the fan: from the first to the last beam centre.
    pub fn azimuth_limits_rad(&self) -> (f64, f64) {
        let az = &self.beam_azimuths_rad;
        (az.first().copied().unwrap_or(0.0), az.last().copied().unwrap_or(0.0))
    }

    /// Whether a point of the sonar frame lies inside the insonified volume.
    pub fn contains(&self, p_in_sonar: &Point3<f64>) -> bool {
        let s = Spherical::from_point(p_in_sonar);
        let (az_min, az_max) = self.azimuth_limits_rad();
        s.range_m >= self.range_min_m
            && s.range_m < self.range_max_m
            && s.azimuth_rad >= az_min
            && s.azimuth_rad <= az_max
            && s.elevation_rad.abs() <= self.elevation_fov_rad / 2.0
    }
}

/// Range, azimuth and elevation of a point in the sonar frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spherical {
    pub range_m: f64,
    pub azimuth_rad: f64,
    pub elevation_rad: f64,
}

impl Spherical {
    /// Paper eq. 4: `p = r (cos φ sin θ, cos φ cos θ, sin φ)`.
    pub fn to_point(&self) -> Point3<f64> {
        let (r, th, ph) = (self.range_m, self.azimuth_rad, self.elevation_rad);
        Point3::new(r * ph.cos() * th.sin(), r * ph.cos() * th.cos(), r * ph.sin())
    }

    /// Inverse of [`Self::to_point`] (paper eq. 5, written with `atan2` so it holds in every
    /// quadrant).
    pub fn from_point(p: &Point3<f64>) -> Self {
        let v: Vector3<f64> = p.coords;
        let range_m = v.norm();
        let horizontal = (v.x * v.x + v.y * v.y).sqrt();
        Self { range_m, azimuth_rad: v.x.atan2(v.y), elevation_rad: v.z.atan2(horizontal) }
    }
}

/// A polar sonar image: `rows × cols` intensities in row-major order, row 0 nearest, column 0
/// leftmost. Intensities are linear in `[0, 1]` whatever the bit depth of the file.
#[derive(Debug, Clone, PartialEq)]
pub struct PolarImage {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f32>,
}

impl PolarImage {
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self { rows, cols, data: vec![0.0; rows * cols] }
    }

    pub fn get(&self, row: usize, col: usize) -> f32 {
        self.data[row * self.cols + col]
    }

    pub fn set(&mut self, row: usize, col: usize, value: f32) {
        self.data[row * self.cols + col] = value;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spherical_round_trip_and_axes() {
        let s = Spherical { range_m: 2.0, azimuth_rad: 0.3, elevation_rad: -0.1 };
        let back = Spherical::from_point(&s.to_point());
        assert!((back.range_m - 2.0).abs() < 1e-12);
        assert!((back.azimuth_rad - 0.3).abs() < 1e-12);
        assert!((back.elevation_rad + 0.1).abs() < 1e-12);
        let boresight = Spherical { range_m: 1.0, azimuth_rad: 0.0, elevation_rad: 0.0 }.to_point();
        assert!((boresight - Point3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn uniform_beams_sit_on_the_fov_edges_and_invert() {
        let g = SonarGeometry::uniform(0.5, 5.0, 100, 128, 30f64.to_radians(), 14f64.to_radians());
        assert!((g.beam_azimuths_rad[0] + 15f64.to_radians()).abs() < 1e-12);
        assert!((g.beam_azimuths_rad[127] - 15f64.to_radians()).abs() < 1e-12);
        for col in [0.0, 3.25, 64.5, 127.0] {
            assert!((g.col_of_azimuth(g.azimuth_of_col(col)) - col).abs() < 1e-9);
        }
        assert!((g.range_of_row(0.0) - (0.5 + 0.045 / 2.0)).abs() < 1e-12);
        assert!((g.row_of_range(g.range_of_row(42.3)) - 42.3).abs() < 1e-9);
    }
}
