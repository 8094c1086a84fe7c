//! The scene's objects as geometry in the world frame: corners, triangles and edges of the
//! solids (prism, cube, tetrahedron, mesh) and the seabed plane. No ray casting here.

use nalgebra::{Point3, Rotation3, Vector3};

use super::SynthError;
use super::scene::{ObjectSpec, RotationSpec};
use crate::core::geometry::pose::rotation_from_ypr_deg;

/// Reflectivity of an object that does not state one.
pub const DEFAULT_REFLECTIVITY: f64 = 1.0;
/// Reflectivity of a seabed that does not state one.
pub const DEFAULT_SEABED_REFLECTIVITY: f64 = 0.8;

/// A closed or open triangle surface in world coordinates, with the edges a measurement of
/// its corners would connect.
#[derive(Debug, Clone, PartialEq)]
pub struct Solid {
    pub kind: &'static str,
    pub vertices: Vec<Point3<f64>>,
    pub triangles: Vec<[usize; 3]>,
    pub edges: Vec<[usize; 2]>,
    pub reflectivity: f64,
}

/// The horizontal plane `z = z_m`, optionally limited to `[min, max]` in x and y.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seabed {
    pub z_m: f64,
    pub extent: Option<([f64; 2], [f64; 2])>,
    pub reflectivity: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    Solid(Solid),
    Seabed(Seabed),
}

fn rotation_of(spec: &Option<RotationSpec>, field: String) -> Result<Rotation3<f64>, SynthError> {
    match spec {
        None => Ok(Rotation3::identity()),
        Some(r) => r.rotation().map_err(|e| SynthError::Invalid { field, message: e.to_string() }),
    }
}

fn place(local: &[[f64; 3]], rotation: &Rotation3<f64>, position_m: [f64; 3]) -> Vec<Point3<f64>> {
    let t = Vector3::from(position_m);
    local.iter().map(|v| Point3::from(rotation * Vector3::from(*v) + t)).collect()
}

/// Corners of an equilateral triangle of side `side` centred on the origin, one along +x.
fn triangle_corners(side: f64, z: f64) -> [[f64; 3]; 3] {
    let r = side / 3f64.sqrt();
    [[r, 0.0, z], [-r / 2.0, side / 2.0, z], [-r / 2.0, -side / 2.0, z]]
}

/// The world geometry of object `index` with the target in its unturned position.
///
/// # Errors
/// [`SynthError::Invalid`] for a rotation that cannot be built (normally caught by validation).
pub fn build(index: usize, spec: &ObjectSpec) -> Result<Shape, SynthError> {
    let field = |f: &str| format!("/objects/{index}/{f}");
    let refl = |r: Option<f64>| r.unwrap_or(DEFAULT_REFLECTIVITY);
    Ok(match spec {
        ObjectSpec::Prism(p) => {
            let [a, b, c] = triangle_corners(p.side_m, 0.0);
            let [d, e, f] = triangle_corners(p.side_m, p.height_m);
            let rot = rotation_from_ypr_deg([p.yaw_deg, 0.0, 0.0]);
            Shape::Solid(Solid {
                kind: "prism",
                vertices: place(&[a, b, c, d, e, f], &rot, p.position_m),
                // Bottom 0-1-2, top 3-4-5, outward normals.
                triangles: vec![
                    [0, 2, 1],
                    [3, 4, 5],
                    [0, 1, 4],
                    [0, 4, 3],
                    [1, 2, 5],
                    [1, 5, 4],
                    [2, 0, 3],
                    [2, 3, 5],
                ],
                edges: vec![[0, 1], [1, 2], [2, 0], [3, 4], [4, 5], [5, 3], [0, 3], [1, 4], [2, 5]],
                reflectivity: refl(p.reflectivity),
            })
        }
        ObjectSpec::Cube(c) => {
            let h = c.size_m / 2.0;
            let s = c.size_m;
            // Vertex k: x = ±h by bit 0, y = ±h by bit 1, z = 0 or s by bit 2.
            let local: Vec<[f64; 3]> = (0..8)
                .map(|k| {
                    let sign = |bit: usize| if k & bit == 0 { -h } else { h };
                    [sign(1), sign(2), if k & 4 == 0 { 0.0 } else { s }]
                })
                .collect();
            let rot = rotation_of(&c.rotation, field("rotation"))?;
            Shape::Solid(Solid {
                kind: "cube",
                vertices: place(&local, &rot, c.position_m),
                triangles: vec![
                    [0, 2, 3],
                    [0, 3, 1],
                    [4, 5, 7],
                    [4, 7, 6],
                    [0, 1, 5],
                    [0, 5, 4],
                    [2, 6, 7],
                    [2, 7, 3],
                    [0, 4, 6],
                    [0, 6, 2],
                    [1, 3, 7],
                    [1, 7, 5],
                ],
                edges: vec![
                    [0, 1],
                    [1, 3],
                    [3, 2],
                    [2, 0],
                    [4, 5],
                    [5, 7],
                    [7, 6],
                    [6, 4],
                    [0, 4],
                    [1, 5],
                    [2, 6],
                    [3, 7],
                ],
                reflectivity: refl(c.reflectivity),
            })
        }
        ObjectSpec::Tetrahedron(t) => {
            let [a, b, c] = triangle_corners(t.edge_m, 0.0);
            let apex = [0.0, 0.0, t.edge_m * (2.0f64 / 3.0).sqrt()];
            let rot = rotation_of(&t.rotation, field("rotation"))?;
            Shape::Solid(Solid {
                kind: "tetrahedron",
                vertices: place(&[a, b, c, apex], &rot, t.position_m),
                triangles: vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]],
                edges: vec![[0, 1], [1, 2], [2, 0], [0, 3], [1, 3], [2, 3]],
                reflectivity: refl(t.reflectivity),
            })
        }
        ObjectSpec::Seabed(s) => Shape::Seabed(Seabed {
            z_m: s.z_m,
            extent: s.extent.map(|e| (e.min_m, e.max_m)),
            reflectivity: s.reflectivity.unwrap_or(DEFAULT_SEABED_REFLECTIVITY),
        }),
        ObjectSpec::Mesh(m) => {
            let rot = rotation_of(&m.rotation, field("rotation"))?;
            let vertices = place(&m.vertices_m, &rot, m.position_m.unwrap_or([0.0; 3]));
            let edges = feature_edges(&vertices, &m.triangles);
            Shape::Solid(Solid {
                kind: "mesh",
                vertices,
                triangles: m.triangles.clone(),
                edges,
                reflectivity: refl(m.reflectivity),
            })
        }
    })
}

/// Unique triangle edges, without those between two coplanar triangles (the diagonals of
/// quads), which are not edges of the object.
fn feature_edges(vertices: &[Point3<f64>], triangles: &[[usize; 3]]) -> Vec<[usize; 2]> {
    let normal = |t: &[usize; 3]| {
        let [a, b, c] = t.map(|i| vertices[i]);
        (b - a).cross(&(c - a)).try_normalize(1e-15)
    };
    let mut by_edge: std::collections::BTreeMap<[usize; 2], Vec<usize>> = Default::default();
    for (k, t) in triangles.iter().enumerate() {
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            if a != b {
                by_edge.entry([a.min(b), a.max(b)]).or_default().push(k);
            }
        }
    }
    by_edge
        .into_iter()
        .filter(|(_, tris)| match tris.as_slice() {
            [s, t] => match (normal(&triangles[*s]), normal(&triangles[*t])) {
                (Some(n), Some(m)) => n.dot(&m).abs() < 1.0 - 1e-9,
                _ => true,
            },
            _ => true,
        })
        .map(|(e, _)| e)
        .collect()
}

impl Solid {
    /// Indices of the corners at the solid's greatest height (within 1 mm).
    pub fn top_vertices(&self) -> Vec<usize> {
        let top = self.vertices.iter().map(|v| v.z).fold(f64::NEG_INFINITY, f64::max);
        (0..self.vertices.len()).filter(|&i| self.vertices[i].z >= top - 1e-3).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::sonar::scene::{CubeSpec, MeshSpec, PrismSpec, TetrahedronSpec};

    fn solid(spec: ObjectSpec) -> Solid {
        match build(0, &spec).expect("builds") {
            Shape::Solid(s) => s,
            Shape::Seabed(_) => panic!("not a solid"),
        }
    }

    /// Closed, outward-facing: the signed volume from the triangles equals the known volume.
    fn signed_volume(s: &Solid) -> f64 {
        s.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| s.vertices[i].coords);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    #[test]
    fn paper_prism_has_the_table_ii_top_corners_and_outward_faces() {
        let s = solid(ObjectSpec::Prism(PrismSpec {
            position_m: [1.5, 1.5, 0.0],
            yaw_deg: 0.0,
            side_m: 0.110,
            height_m: 0.220,
            reflectivity: None,
        }));
        let top: Vec<_> = s.top_vertices().iter().map(|&i| s.vertices[i]).collect();
        // Ground truth of the paper's Table II (p, q, r), printed there to 1 mm.
        let table = [[1.564, 1.500, 0.220], [1.468, 1.555, 0.220], [1.468, 1.445, 0.220]];
        for (p, t) in top.iter().zip(table) {
            assert!((p - Point3::from(t)).norm() < 1e-3, "{p} vs {t:?}");
        }
        let volume = 3f64.sqrt() / 4.0 * 0.11 * 0.11 * 0.22;
        assert!((signed_volume(&s) / volume - 1.0).abs() < 1e-9);
        assert_eq!(s.edges.len(), 9);
    }

    #[test]
    fn cube_and_tetrahedron_are_closed_with_outward_faces() {
        let rotation = Some(RotationSpec::from_ypr_deg([20.0, 10.0, 5.0]));
        let cube = solid(ObjectSpec::Cube(CubeSpec {
            position_m: [0.3, 1.0, -0.2],
            size_m: 0.2,
            rotation,
            reflectivity: None,
        }));
        assert!((signed_volume(&cube) / 0.008 - 1.0).abs() < 1e-9);
        let a = 0.3;
        let tet = solid(ObjectSpec::Tetrahedron(TetrahedronSpec {
            position_m: [0.0, 2.0, 0.0],
            edge_m: a,
            rotation: None,
            reflectivity: None,
        }));
        assert!((signed_volume(&tet) / (a * a * a / (6.0 * 2f64.sqrt())) - 1.0).abs() < 1e-9);
        for e in &tet.edges {
            assert!(((tet.vertices[e[0]] - tet.vertices[e[1]]).norm() - a).abs() < 1e-12);
        }
        assert_eq!(tet.top_vertices(), vec![3]);
    }

    #[test]
    fn mesh_edges_skip_quad_diagonals() {
        let quad = solid(ObjectSpec::Mesh(MeshSpec {
            vertices_m: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            position_m: Some([0.0, 0.0, 1.0]),
            rotation: None,
            reflectivity: Some(0.5),
        }));
        assert_eq!(quad.edges, vec![[0, 1], [0, 3], [1, 2], [2, 3]]);
        assert_eq!(quad.vertices[2], Point3::new(1.0, 1.0, 1.0));
    }
}
