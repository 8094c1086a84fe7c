//! A generic glTF 2.0 binary (`.glb`) scene writer: boxes, quads, triangle soups, markers, point
//! sets and line sets, each a named node with a JSON `extras` object, grouped under parent nodes.
//!
//! This module knows geometry and colours only. What a room or a sonar result looks like as a
//! scene (node names such as `boundary:-x` or `point:5`, which fields go into `extras`, a colour
//! per label) is decided by the callers; this file never mentions rooms or sonar.
//!
//! # Frames
//! Coordinates come in the product's z-up frame (SPEC §1), in metres, as `f64`. glTF is y-up, so
//! every node hangs under one root node named [`ROOT_NODE_NAME`] (`avrecon:z_up`) whose rotation,
//! −90° about x, maps `(x, y, z) ↦ (x, z, −y)`. Vertex data stays in the z-up frame and every
//! other node has the identity transform, so a vertex position read from the file is a position
//! in the z-up frame, and any viewer that applies node transforms shows the model upright.
//!
//! # File layout
//! One scene whose only node is the root; one buffer, stored in the GLB `BIN` chunk. Each
//! primitive gets its own buffer views, each starting on a 4-byte boundary: `POSITION` (`f32`
//! VEC3, `byteStride` 12, exact `min`/`max`), for triangles also `NORMAL` (flat, unit length) and
//! indices (`u16`, or `u32` above 65 535 vertices). Points and lines carry positions only.
//! Triangles are wound counter-clockwise seen from their front side, as glTF requires. There is
//! one metallic-roughness material per distinct (colour, double-sidedness), matte and non-metallic,
//! alpha-blended when alpha < 1. The JSON chunk is padded with spaces and the `BIN` chunk with
//! zeros to multiples of 4 bytes; an empty scene has no `BIN` chunk and no buffer.
//!
//! Values are written as `f32`; a coordinate that is not finite, or not finite once converted to
//! `f32`, is rejected when its shape is added, so any scene that was built writes a valid file.

use std::collections::{HashMap, HashSet};

use gltf_json::accessor::{ComponentType, GenericComponentType, Type};
use gltf_json::buffer::{Stride, Target, View};
use gltf_json::extras::RawValue;
use gltf_json::material::{AlphaMode, PbrBaseColorFactor, PbrMetallicRoughness, StrengthFactor};
use gltf_json::mesh::{Mode, Primitive, Semantic};
use gltf_json::scene::UnitQuaternion;
use gltf_json::validation::{Checked, USize64};
use gltf_json::{Accessor, Asset, Buffer, Index, Material, Mesh, Node, Root, Scene};
use serde_json::Value;

/// Name of the root node that turns the z-up data into glTF's y-up frame.
pub const ROOT_NODE_NAME: &str = "avrecon:z_up";

/// Rotation of the root node as a glTF quaternion `[x, y, z, w]`: −90° about x.
const Z_UP_TO_Y_UP_XYZW: [f32; 4] =
    [-std::f32::consts::FRAC_1_SQRT_2, 0.0, 0.0, std::f32::consts::FRAC_1_SQRT_2];

const GENERATOR: &str = concat!(env!("CARGO_PKG_NAME"), " ", env!("CARGO_PKG_VERSION"));
const GLB_MAGIC: &[u8; 4] = b"glTF";
const GLB_VERSION: u32 = 2;
const CHUNK_JSON: &[u8; 4] = b"JSON";
const CHUNK_BIN: &[u8; 4] = b"BIN\0";
/// Largest vertex count indexed with `u16` (65 535 itself is the primitive-restart value).
const MAX_U16_VERTICES: usize = 65_535;

/// A linear-space RGBA colour, each component in `[0, 1]` (glTF `baseColorFactor`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rgba {
    /// Red, linear.
    pub r: f32,
    /// Green, linear.
    pub g: f32,
    /// Blue, linear.
    pub b: f32,
    /// Opacity; below 1 the material is alpha-blended.
    pub a: f32,
}

impl Rgba {
    /// A colour from linear components.
    pub const fn new(r: f32, g: f32, b: f32, a: f32) -> Self {
        Self { r, g, b, a }
    }

    /// An opaque colour from linear components.
    pub const fn opaque(r: f32, g: f32, b: f32) -> Self {
        Self { r, g, b, a: 1.0 }
    }

    /// An opaque colour from an sRGB hex code such as `0x4e79a7` (as palettes are written),
    /// converted to linear components.
    pub fn from_srgb_hex(rgb: u32) -> Self {
        let channel = |shift: u32| srgb_to_linear(((rgb >> shift) & 0xff) as f32 / 255.0);
        Self::opaque(channel(16), channel(8), channel(0))
    }

    /// The same colour with opacity `a`.
    pub const fn with_alpha(self, a: f32) -> Self {
        Self { a, ..self }
    }

    fn is_valid(&self) -> bool {
        [self.r, self.g, self.b, self.a].iter().all(|c| (0.0..=1.0).contains(c))
    }

    /// Bit pattern used to merge equal colours into one material (`-0.0` counts as `0.0`).
    fn key(&self) -> [u32; 4] {
        [self.r, self.g, self.b, self.a].map(|c| (c + 0.0).to_bits())
    }
}

fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }
}

/// Which way the faces of a [`Shape::Box`] point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Facing {
    /// Front faces point away from the box centre: a solid seen from outside (cuboids).
    Outward,
    /// Front faces point toward the box centre: an enclosure seen from inside (room boundaries).
    Inward,
}

/// Geometry of one node, in the z-up frame, metres.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// An axis-aligned box: 12 triangles (24 vertices, flat normals). Needs `min_m < max_m` on
    /// every axis.
    Box { min_m: [f64; 3], max_m: [f64; 3], facing: Facing },
    /// A planar convex quadrilateral (a rectangle, a patch, a wall) with its corners in order
    /// around its edge. Its front side is the one from which the corners run counter-clockwise
    /// (right-hand rule); `double_sided` makes the back side visible too.
    Quad { corners_m: [[f64; 3]; 4], double_sided: bool },
    /// Separate triangles, each front side given by the right-hand rule on its corners, flat
    /// shaded. No triangle may be degenerate.
    Triangles { triangles_m: Vec<[[f64; 3]; 3]>, double_sided: bool },
    /// A small solid octahedron centred on `centre_m` reaching `size_m / 2` along each axis, so
    /// that a single point or a sensor is visible in viewers that do not draw points.
    Marker { centre_m: [f64; 3], size_m: f64 },
    /// A `POINTS` primitive.
    Points { points_m: Vec<[f64; 3]> },
    /// A `LINES` primitive, one segment per pair of end points.
    Lines { segments_m: Vec<[[f64; 3]; 2]> },
}

impl Shape {
    /// The edges of a pyramid frustum drawn as [`Shape::Lines`]: one edge from `apex_m` to each
    /// corner and the four edges of the quadrilateral through `corners_m` (in order).
    pub fn frustum(apex_m: [f64; 3], corners_m: [[f64; 3]; 4]) -> Self {
        let mut segments_m: Vec<[[f64; 3]; 2]> = corners_m.iter().map(|&c| [apex_m, c]).collect();
        segments_m.extend((0..4).map(|i| [corners_m[i], corners_m[(i + 1) % 4]]));
        Self::Lines { segments_m }
    }
}

/// A node of a [`SceneBuilder`], usable as the parent of later nodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct NodeId(usize);

impl NodeId {
    /// The root node ([`ROOT_NODE_NAME`]) of every scene.
    pub const ROOT: NodeId = NodeId(0);
}

/// Why a node could not be added or a scene could not be written.
#[derive(Debug, thiserror::Error)]
pub enum GlbError {
    #[error("node name must not be empty")]
    EmptyName,
    #[error("node name {0:?} is already used in this scene")]
    DuplicateName(String),
    #[error("node {name:?}: its parent does not belong to this scene")]
    UnknownParent { name: String },
    #[error("node {name:?}: extras must be a JSON object or null")]
    ExtrasNotObject { name: String },
    #[error("node {name:?}: colour components must lie in [0, 1], got {colour:?}")]
    InvalidColour { name: String, colour: Rgba },
    #[error("node {name:?}: coordinate {value} is not a finite 32-bit float")]
    NonFinite { name: String, value: f64 },
    #[error("node {name:?}: {reason}")]
    InvalidShape { name: String, reason: &'static str },
    #[error("scene too large for a .glb file")]
    TooLarge,
    #[error("serialising the glTF JSON: {0}")]
    Json(#[from] serde_json::Error),
}

/// Builds a scene node by node, then writes it with [`SceneBuilder::to_glb`].
///
/// ```
/// use avrecon::core::export::glb::{Facing, NodeId, Rgba, SceneBuilder, Shape};
/// use serde_json::{Value, json};
///
/// let mut scene = SceneBuilder::new();
/// let cuboids = scene.add_group(NodeId::ROOT, "cuboids", Value::Null)?;
/// let (min_m, max_m) = ([0.0, 0.0, 0.0], [1.0, 0.5, 0.8]);
/// let table = Shape::Box { min_m, max_m, facing: Facing::Outward };
/// let red = Rgba::opaque(0.8, 0.2, 0.2);
/// scene.add(cuboids, "cuboid:0", table, red, json!({"label": "table"}))?;
/// let glb = scene.to_glb()?;
/// assert_eq!(&glb[0..4], b"glTF");
/// # Ok::<(), avrecon::core::export::glb::GlbError>(())
/// ```
#[derive(Debug, Clone)]
pub struct SceneBuilder {
    nodes: Vec<NodeEntry>,
    names: HashSet<String>,
    materials: Vec<MaterialKey>,
    material_of: HashMap<([u32; 4], bool), usize>,
    scene_extras: Option<Box<RawValue>>,
}

#[derive(Debug, Clone)]
struct NodeEntry {
    name: String,
    extras: Option<Box<RawValue>>,
    children: Vec<usize>,
    mesh: Option<MeshData>,
}

#[derive(Debug, Clone, Copy)]
struct MaterialKey {
    colour: Rgba,
    double_sided: bool,
}

/// One primitive, ready to write: `normals` and `indices` are empty for points and lines.
#[derive(Debug, Clone)]
struct MeshData {
    mode: Mode,
    positions: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    indices: Vec<u32>,
    material: usize,
}

impl Default for SceneBuilder {
    fn default() -> Self {
        Self::new()
    }
}

impl SceneBuilder {
    /// An empty scene holding only the root node [`NodeId::ROOT`].
    pub fn new() -> Self {
        let root = NodeEntry {
            name: ROOT_NODE_NAME.to_owned(),
            extras: None,
            children: Vec::new(),
            mesh: None,
        };
        Self {
            nodes: vec![root],
            names: HashSet::from([ROOT_NODE_NAME.to_owned()]),
            materials: Vec::new(),
            material_of: HashMap::new(),
            scene_extras: None,
        }
    }

    /// Attaches `extras` (a JSON object, or null for none) to the glTF scene itself.
    ///
    /// # Errors
    /// [`GlbError::ExtrasNotObject`] when `extras` is neither an object nor null.
    pub fn set_scene_extras(&mut self, extras: Value) -> Result<(), GlbError> {
        self.scene_extras = raw_extras("scene", extras)?;
        Ok(())
    }

    /// Adds a node without geometry under `parent`, to group later nodes (`boundaries`,
    /// `cuboids`, …).
    ///
    /// # Errors
    /// As for [`SceneBuilder::add`], except that there is no shape or colour to reject.
    pub fn add_group(
        &mut self,
        parent: NodeId,
        name: &str,
        extras: Value,
    ) -> Result<NodeId, GlbError> {
        let extras = self.check_node(parent, name, extras)?;
        Ok(self.push_node(parent, name, extras, None))
    }

    /// Adds a node named exactly `name` under `parent`, drawing `shape` in `colour`, with
    /// `extras` (a JSON object, or null for none) as the node's `extras`. A point or line set
    /// with no elements, or a triangle soup with no triangles, becomes a node without a mesh.
    ///
    /// # Errors
    /// Nothing is added when: `name` is empty ([`GlbError::EmptyName`]) or already used
    /// ([`GlbError::DuplicateName`]); `parent` comes from another scene
    /// ([`GlbError::UnknownParent`]); `extras` is not an object or null
    /// ([`GlbError::ExtrasNotObject`]); a colour component is outside `[0, 1]`
    /// ([`GlbError::InvalidColour`]); a coordinate is not finite as `f32`
    /// ([`GlbError::NonFinite`]); or the shape is degenerate: an empty or inverted box, a
    /// quadrilateral that is not convex, a zero-area triangle, a marker size that is not positive
    /// ([`GlbError::InvalidShape`]).
    pub fn add(
        &mut self,
        parent: NodeId,
        name: &str,
        shape: Shape,
        colour: Rgba,
        extras: Value,
    ) -> Result<NodeId, GlbError> {
        let extras = self.check_node(parent, name, extras)?;
        if !colour.is_valid() {
            return Err(GlbError::InvalidColour { name: name.to_owned(), colour });
        }
        let mesh = match build_geometry(name, &shape)? {
            Some((mode, positions, normals, indices, double_sided)) => {
                if u32::try_from(positions.len()).is_err() {
                    return Err(GlbError::TooLarge);
                }
                let material = self.material_index(colour, double_sided);
                Some(MeshData { mode, positions, normals, indices, material })
            }
            None => None,
        };
        Ok(self.push_node(parent, name, extras, mesh))
    }

    /// Writes the scene as a `.glb` file.
    ///
    /// # Errors
    /// [`GlbError::TooLarge`] when the file would exceed the 4 GiB a GLB header can describe;
    /// [`GlbError::Json`] if the JSON cannot be serialised.
    pub fn to_glb(&self) -> Result<Vec<u8>, GlbError> {
        let mut root = Root {
            asset: Asset { generator: Some(GENERATOR.to_owned()), ..Asset::default() },
            ..Root::default()
        };
        let materials: Vec<Index<Material>> =
            self.materials.iter().map(|key| root.push(material_json(key))).collect();
        let mut bin = Vec::new();
        for (i, entry) in self.nodes.iter().enumerate() {
            let mesh = match &entry.mesh {
                Some(data) => {
                    let material = materials.get(data.material).copied();
                    Some(push_mesh(&mut root, &mut bin, &entry.name, data, material)?)
                }
                None => None,
            };
            let children =
                entry.children.iter().map(|&c| gltf_index(c)).collect::<Result<_, _>>()?;
            root.nodes.push(Node {
                name: Some(entry.name.clone()),
                extras: entry.extras.clone(),
                mesh,
                children: if entry.children.is_empty() { None } else { Some(children) },
                rotation: (i == 0).then_some(UnitQuaternion(Z_UP_TO_Y_UP_XYZW)),
                ..Node::default()
            });
        }
        let scene = root.push(Scene {
            extensions: None,
            extras: self.scene_extras.clone(),
            name: Some("avrecon".to_owned()),
            nodes: vec![gltf_index(0)?],
        });
        root.scene = Some(scene);
        if !bin.is_empty() {
            root.push(Buffer {
                byte_length: USize64::from(bin.len()),
                name: None,
                uri: None,
                extensions: None,
                extras: None,
            });
        }
        assemble_glb(&root.to_vec()?, &bin)
    }

    fn material_index(&mut self, colour: Rgba, double_sided: bool) -> usize {
        let key = (colour.key(), double_sided);
        if let Some(&i) = self.material_of.get(&key) {
            return i;
        }
        self.materials.push(MaterialKey { colour, double_sided });
        let i = self.materials.len() - 1;
        self.material_of.insert(key, i);
        i
    }

    /// Checks a new node's name and parent and converts its extras, changing nothing.
    fn check_node(
        &self,
        parent: NodeId,
        name: &str,
        extras: Value,
    ) -> Result<Option<Box<RawValue>>, GlbError> {
        if name.is_empty() {
            return Err(GlbError::EmptyName);
        }
        if self.names.contains(name) {
            return Err(GlbError::DuplicateName(name.to_owned()));
        }
        if parent.0 >= self.nodes.len() {
            return Err(GlbError::UnknownParent { name: name.to_owned() });
        }
        raw_extras(name, extras)
    }

    /// Adds a node that [`SceneBuilder::check_node`] accepted.
    fn push_node(
        &mut self,
        parent: NodeId,
        name: &str,
        extras: Option<Box<RawValue>>,
        mesh: Option<MeshData>,
    ) -> NodeId {
        let id = self.nodes.len();
        self.nodes.push(NodeEntry { name: name.to_owned(), extras, children: Vec::new(), mesh });
        self.nodes[parent.0].children.push(id);
        self.names.insert(name.to_owned());
        NodeId(id)
    }
}

fn raw_extras(name: &str, extras: Value) -> Result<Option<Box<RawValue>>, GlbError> {
    match extras {
        Value::Null => Ok(None),
        Value::Object(_) => Ok(Some(serde_json::value::to_raw_value(&extras)?)),
        _ => Err(GlbError::ExtrasNotObject { name: name.to_owned() }),
    }
}

/// Mode, positions, normals, indices and double-sidedness of a shape; `None` when it is empty.
type Geometry = (Mode, Vec<[f32; 3]>, Vec<[f32; 3]>, Vec<u32>, bool);

/// Collects triangles with flat normals; each face is wound counter-clockwise around its normal.
#[derive(Default)]
struct TriangleMesh {
    positions: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    indices: Vec<u32>,
}

impl TriangleMesh {
    /// A convex planar polygon with corners counter-clockwise around the unit `normal`.
    fn push_face(&mut self, corners: &[[f32; 3]], normal: [f64; 3]) -> Result<(), GlbError> {
        let base = u32::try_from(self.positions.len()).map_err(|_| GlbError::TooLarge)?;
        let normal = normal.map(|c| c as f32);
        self.positions.extend_from_slice(corners);
        self.normals.extend(std::iter::repeat_n(normal, corners.len()));
        for k in 1..corners.len().saturating_sub(1) {
            let k = u32::try_from(k).map_err(|_| GlbError::TooLarge)?;
            self.indices.extend([base, base + k, base + k + 1]);
        }
        Ok(())
    }

    fn into_geometry(self, double_sided: bool) -> Geometry {
        (Mode::Triangles, self.positions, self.normals, self.indices, double_sided)
    }
}

fn build_geometry(name: &str, shape: &Shape) -> Result<Option<Geometry>, GlbError> {
    let invalid = |reason| GlbError::InvalidShape { name: name.to_owned(), reason };
    let f32s = |p: &[f64; 3]| to_f32(name, p);
    match shape {
        Shape::Box { min_m, max_m, facing } => {
            let (lo, hi) = (f32s(min_m)?, f32s(max_m)?);
            if (0..3).any(|a| lo[a] >= hi[a]) {
                return Err(invalid("box needs min_m < max_m on every axis"));
            }
            let mut mesh = TriangleMesh::default();
            for axis in 0..3 {
                let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
                for side in [-1.0, 1.0] {
                    let at = |du: usize, dv: usize| {
                        let mut p = [0.0; 3];
                        p[axis] = if side > 0.0 { hi[axis] } else { lo[axis] };
                        p[u] = [lo[u], hi[u]][du];
                        p[v] = [lo[v], hi[v]][dv];
                        p
                    };
                    // Counter-clockwise around +axis, since e_u × e_v = e_axis.
                    let mut corners = [at(0, 0), at(1, 0), at(1, 1), at(0, 1)];
                    let front = match facing {
                        Facing::Outward => side,
                        Facing::Inward => -side,
                    };
                    if front < 0.0 {
                        corners.reverse();
                    }
                    let mut normal = [0.0; 3];
                    normal[axis] = front;
                    mesh.push_face(&corners, normal)?;
                }
            }
            Ok(Some(mesh.into_geometry(false)))
        }
        Shape::Quad { corners_m, double_sided } => {
            let c = corners_m;
            let corners = [f32s(&c[0])?, f32s(&c[1])?, f32s(&c[2])?, f32s(&c[3])?];
            let normal = unit(cross(sub(c[2], c[0]), sub(c[3], c[1])))
                .ok_or_else(|| invalid("quad has no area"))?;
            let convex = [(1, 2), (2, 3)]
                .iter()
                .all(|&(i, j)| dot(cross(sub(c[i], c[0]), sub(c[j], c[0])), normal) > 0.0);
            if !convex {
                return Err(invalid("quad corners must go in order around a convex quadrilateral"));
            }
            let mut mesh = TriangleMesh::default();
            mesh.push_face(&corners, normal)?;
            Ok(Some(mesh.into_geometry(*double_sided)))
        }
        Shape::Triangles { triangles_m, double_sided } => {
            if triangles_m.is_empty() {
                return Ok(None);
            }
            let mut mesh = TriangleMesh::default();
            for t in triangles_m {
                let corners = [f32s(&t[0])?, f32s(&t[1])?, f32s(&t[2])?];
                let normal = unit(cross(sub(t[1], t[0]), sub(t[2], t[0])))
                    .ok_or_else(|| invalid("triangle has no area"))?;
                mesh.push_face(&corners, normal)?;
            }
            Ok(Some(mesh.into_geometry(*double_sided)))
        }
        Shape::Marker { centre_m, size_m } => {
            f32s(centre_m)?;
            if !(size_m.is_finite() && *size_m > 0.0) {
                return Err(invalid("marker size must be positive and finite"));
            }
            let mut mesh = TriangleMesh::default();
            for signs in 0..8u8 {
                let s = [0, 1, 2].map(|a| if signs & (1 << a) == 0 { 1.0 } else { -1.0 });
                let tip = |a: usize| {
                    let mut p = *centre_m;
                    p[a] += s[a] * size_m / 2.0;
                    f32s(&p)
                };
                // The x, y, z tips run counter-clockwise around (1, 1, 1); an odd number of
                // negative signs mirrors the face, so swap two corners back.
                let mut corners = [tip(0)?, tip(1)?, tip(2)?];
                if s[0] * s[1] * s[2] < 0.0 {
                    corners.swap(1, 2);
                }
                mesh.push_face(&corners, s.map(|c| c / 3f64.sqrt()))?;
            }
            Ok(Some(mesh.into_geometry(false)))
        }
        Shape::Points { points_m } => {
            if points_m.is_empty() {
                return Ok(None);
            }
            let positions = points_m.iter().map(f32s).collect::<Result<_, _>>()?;
            Ok(Some((Mode::Points, positions, Vec::new(), Vec::new(), false)))
        }
        Shape::Lines { segments_m } => {
            if segments_m.is_empty() {
                return Ok(None);
            }
            let positions = segments_m.iter().flatten().map(f32s).collect::<Result<_, _>>()?;
            Ok(Some((Mode::Lines, positions, Vec::new(), Vec::new(), false)))
        }
    }
}

fn to_f32(name: &str, p: &[f64; 3]) -> Result<[f32; 3], GlbError> {
    let mut out = [0.0f32; 3];
    for (o, &value) in out.iter_mut().zip(p) {
        *o = value as f32;
        if !o.is_finite() {
            return Err(GlbError::NonFinite { name: name.to_owned(), value });
        }
    }
    Ok(out)
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn unit(a: [f64; 3]) -> Option<[f64; 3]> {
    let norm = dot(a, a).sqrt();
    (norm.is_finite() && norm > 0.0).then(|| a.map(|c| c / norm))
}

fn material_json(key: &MaterialKey) -> Material {
    let Rgba { r, g, b, a } = key.colour;
    let hex = [r, g, b, a].map(|c| format!("{:02x}", (c * 255.0).round() as u8)).concat();
    let sided = if key.double_sided { ":double_sided" } else { "" };
    Material {
        name: Some(format!("rgba:{hex}{sided}")),
        alpha_mode: Checked::Valid(if a < 1.0 { AlphaMode::Blend } else { AlphaMode::Opaque }),
        double_sided: key.double_sided,
        pbr_metallic_roughness: PbrMetallicRoughness {
            base_color_factor: PbrBaseColorFactor([r, g, b, a]),
            metallic_factor: StrengthFactor(0.0),
            roughness_factor: StrengthFactor(1.0),
            ..PbrMetallicRoughness::default()
        },
        ..Material::default()
    }
}

fn gltf_index<T>(i: usize) -> Result<Index<T>, GlbError> {
    u32::try_from(i).map(Index::new).map_err(|_| GlbError::TooLarge)
}

fn push_mesh(
    root: &mut Root,
    bin: &mut Vec<u8>,
    name: &str,
    data: &MeshData,
    material: Option<Index<Material>>,
) -> Result<Index<Mesh>, GlbError> {
    let mut attributes = std::collections::BTreeMap::new();
    let (min, max) = bounds(&data.positions);
    let positions = push_vec3(root, bin, &data.positions, Some((min, max)))?;
    attributes.insert(Checked::Valid(Semantic::Positions), positions);
    if !data.normals.is_empty() {
        let normals = push_vec3(root, bin, &data.normals, None)?;
        attributes.insert(Checked::Valid(Semantic::Normals), normals);
    }
    let indices = if data.indices.is_empty() {
        None
    } else {
        Some(push_indices(root, bin, &data.indices, data.positions.len())?)
    };
    Ok(root.push(Mesh {
        extensions: None,
        extras: None,
        name: Some(name.to_owned()),
        primitives: vec![Primitive {
            attributes,
            extensions: None,
            extras: None,
            indices,
            material,
            mode: Checked::Valid(data.mode),
            targets: None,
        }],
        weights: None,
    }))
}

fn bounds(points: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    let mut min = [f32::INFINITY; 3];
    let mut max = [f32::NEG_INFINITY; 3];
    for p in points {
        for a in 0..3 {
            min[a] = min[a].min(p[a]);
            max[a] = max[a].max(p[a]);
        }
    }
    (min, max)
}

/// Appends `bytes` as a new buffer view starting on a 4-byte boundary.
fn push_view(
    root: &mut Root,
    bin: &mut Vec<u8>,
    bytes: &[u8],
    stride: Option<usize>,
    target: Target,
) -> Result<Index<View>, GlbError> {
    bin.resize(bin.len().next_multiple_of(4), 0);
    let offset = bin.len();
    bin.extend_from_slice(bytes);
    if u32::try_from(bin.len()).is_err() {
        return Err(GlbError::TooLarge);
    }
    Ok(root.push(View {
        buffer: gltf_index(0)?,
        byte_length: USize64::from(bytes.len()),
        byte_offset: Some(USize64::from(offset)),
        byte_stride: stride.map(Stride),
        name: None,
        target: Some(Checked::Valid(target)),
        extensions: None,
        extras: None,
    }))
}

fn push_vec3(
    root: &mut Root,
    bin: &mut Vec<u8>,
    values: &[[f32; 3]],
    min_max: Option<([f32; 3], [f32; 3])>,
) -> Result<Index<Accessor>, GlbError> {
    let bytes: Vec<u8> = values.iter().flatten().flat_map(|c| c.to_le_bytes()).collect();
    let view = push_view(root, bin, &bytes, Some(12), Target::ArrayBuffer)?;
    let json = |v: [f32; 3]| Value::from(v.map(f64::from).to_vec());
    Ok(root.push(Accessor {
        buffer_view: Some(view),
        byte_offset: None,
        count: USize64::from(values.len()),
        component_type: Checked::Valid(GenericComponentType(ComponentType::F32)),
        extensions: None,
        extras: None,
        type_: Checked::Valid(Type::Vec3),
        min: min_max.map(|(min, _)| json(min)),
        max: min_max.map(|(_, max)| json(max)),
        name: None,
        normalized: false,
        sparse: None,
    }))
}

fn push_indices(
    root: &mut Root,
    bin: &mut Vec<u8>,
    indices: &[u32],
    vertex_count: usize,
) -> Result<Index<Accessor>, GlbError> {
    let (component, bytes): (ComponentType, Vec<u8>) = if vertex_count <= MAX_U16_VERTICES {
        let narrow = indices.iter().map(|&i| u16::try_from(i).map(u16::to_le_bytes));
        let bytes = narrow.collect::<Result<Vec<_>, _>>().map_err(|_| GlbError::TooLarge)?;
        (ComponentType::U16, bytes.concat())
    } else {
        (ComponentType::U32, indices.iter().flat_map(|i| i.to_le_bytes()).collect())
    };
    let view = push_view(root, bin, &bytes, None, Target::ElementArrayBuffer)?;
    Ok(root.push(Accessor {
        buffer_view: Some(view),
        byte_offset: None,
        count: USize64::from(indices.len()),
        component_type: Checked::Valid(GenericComponentType(component)),
        extensions: None,
        extras: None,
        type_: Checked::Valid(Type::Scalar),
        min: None,
        max: None,
        name: None,
        normalized: false,
        sparse: None,
    }))
}

/// The GLB container: 12-byte header, JSON chunk padded with spaces, `BIN` chunk (when there is
/// binary data) padded with zeros.
fn assemble_glb(json: &[u8], bin: &[u8]) -> Result<Vec<u8>, GlbError> {
    let json_len = json.len().next_multiple_of(4);
    let bin_len = bin.len().next_multiple_of(4);
    let total = 12 + 8 + json_len + if bin.is_empty() { 0 } else { 8 + bin_len };
    let len32 = |n: usize| u32::try_from(n).map(u32::to_le_bytes).map_err(|_| GlbError::TooLarge);
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(GLB_MAGIC);
    out.extend_from_slice(&GLB_VERSION.to_le_bytes());
    out.extend_from_slice(&len32(total)?);
    out.extend_from_slice(&len32(json_len)?);
    out.extend_from_slice(CHUNK_JSON);
    out.extend_from_slice(json);
    out.resize(20 + json_len, b' ');
    if !bin.is_empty() {
        out.extend_from_slice(&len32(bin_len)?);
        out.extend_from_slice(CHUNK_BIN);
        out.extend_from_slice(bin);
        out.resize(total, 0);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use gltf_json::validation::Validate;
    use serde_json::json;

    /// A `.glb` taken apart, with every container rule checked on the way.
    struct Parsed {
        root: Root,
        bin: Vec<u8>,
        json_padding: usize,
        bin_padding: usize,
    }

    fn u32_at(bytes: &[u8], at: usize) -> usize {
        u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes")) as usize
    }

    fn parse(glb: &[u8]) -> Parsed {
        assert_eq!(&glb[0..4], b"glTF");
        assert_eq!(u32_at(glb, 4), 2, "GLB version");
        assert_eq!(u32_at(glb, 8), glb.len(), "header length");
        let json_len = u32_at(glb, 12);
        assert_eq!(&glb[16..20], b"JSON");
        assert_eq!(json_len % 4, 0);
        let json = &glb[20..20 + json_len];
        let end = json.iter().rposition(|&b| b == b'}').expect("a JSON object") + 1;
        assert!(json[end..].iter().all(|&b| b == b' '), "JSON padded with spaces");
        let json_padding = json_len - end;
        assert!(json_padding < 4);
        let root = Root::from_slice(&json[..end]).expect("gltf-json parses the JSON chunk");
        let rest = &glb[20 + json_len..];
        let (bin, bin_padding) = if rest.is_empty() {
            assert!(root.buffers.is_empty(), "no BIN chunk, no buffer");
            (Vec::new(), 0)
        } else {
            let bin_len = u32_at(rest, 0);
            assert_eq!(&rest[4..8], b"BIN\0");
            assert_eq!(rest.len(), 8 + bin_len, "BIN is the last chunk");
            assert_eq!(bin_len % 4, 0);
            assert_eq!(root.buffers.len(), 1);
            assert!(root.buffers[0].uri.is_none());
            let used = root.buffers[0].byte_length.0 as usize;
            assert!(used <= bin_len && bin_len - used < 4);
            assert!(rest[8 + used..].iter().all(|&b| b == 0), "BIN padded with zeros");
            (rest[8..8 + used].to_vec(), bin_len - used)
        };
        let mut problems = Vec::new();
        root.validate(&root, gltf_json::Path::new, &mut |path, error| {
            problems.push(format!("{}: {error:?}", path()));
        });
        assert!(problems.is_empty(), "gltf-json validation: {problems:?}");
        Parsed { root, bin, json_padding, bin_padding }
    }

    impl Parsed {
        fn node(&self, name: &str) -> (usize, &Node) {
            let found =
                self.root.nodes.iter().enumerate().find(|(_, n)| n.name.as_deref() == Some(name));
            found.unwrap_or_else(|| panic!("no node {name:?}"))
        }

        fn primitive(&self, name: &str) -> &Primitive {
            let mesh = self.node(name).1.mesh.expect("node has a mesh");
            let mesh = &self.root.meshes[mesh.value()];
            assert_eq!(mesh.primitives.len(), 1);
            &mesh.primitives[0]
        }

        fn attribute(&self, name: &str, semantic: Semantic) -> Option<&Accessor> {
            let index = self.primitive(name).attributes.get(&Checked::Valid(semantic))?;
            Some(&self.root.accessors[index.value()])
        }

        /// Bytes of element `i` of `accessor`, following its view's offset and stride.
        fn element(&self, accessor: &Accessor, i: usize, size: usize) -> &[u8] {
            let view = &self.root.buffer_views[accessor.buffer_view.expect("a view").value()];
            let stride = view.byte_stride.map_or(size, |s| s.0);
            let start = view.byte_offset.map_or(0, |o| o.0 as usize)
                + accessor.byte_offset.map_or(0, |o| o.0 as usize)
                + i * stride;
            assert!(
                start + size
                    <= view.byte_offset.map_or(0, |o| o.0 as usize) + view.byte_length.0 as usize
            );
            &self.bin[start..start + size]
        }

        fn vec3s(&self, accessor: &Accessor) -> Vec<[f32; 3]> {
            assert!(matches!(
                accessor.component_type,
                Checked::Valid(GenericComponentType(ComponentType::F32))
            ));
            assert!(matches!(accessor.type_, Checked::Valid(Type::Vec3)));
            (0..accessor.count.0 as usize)
                .map(|i| {
                    let bytes = self.element(accessor, i, 12);
                    [0, 1, 2]
                        .map(|k| f32::from_le_bytes(bytes[4 * k..4 * k + 4].try_into().expect("4")))
                })
                .collect()
        }

        fn positions(&self, name: &str) -> Vec<[f32; 3]> {
            self.vec3s(self.attribute(name, Semantic::Positions).expect("POSITION"))
        }

        fn indices(&self, name: &str) -> Vec<u32> {
            let index = self.primitive(name).indices.expect("indices");
            let accessor = &self.root.accessors[index.value()];
            let size = match accessor.component_type {
                Checked::Valid(GenericComponentType(ComponentType::U16)) => 2,
                Checked::Valid(GenericComponentType(ComponentType::U32)) => 4,
                _ => panic!("unexpected index type"),
            };
            (0..accessor.count.0 as usize)
                .map(|i| {
                    let b = self.element(accessor, i, size);
                    if size == 2 {
                        u32::from(u16::from_le_bytes([b[0], b[1]]))
                    } else {
                        u32_at(b, 0) as u32
                    }
                })
                .collect()
        }

        /// Triangles as written: positions looked up through the index accessor.
        fn triangles(&self, name: &str) -> Vec<[[f64; 3]; 3]> {
            assert!(matches!(self.primitive(name).mode, Checked::Valid(Mode::Triangles)));
            let positions = self.positions(name);
            let indices = self.indices(name);
            assert_eq!(indices.len() % 3, 0);
            indices
                .chunks(3)
                .map(|t| [0, 1, 2].map(|k| positions[t[k] as usize].map(f64::from)))
                .collect()
        }

        fn extras(&self, name: &str) -> Option<Value> {
            let raw = self.node(name).1.extras.as_ref()?;
            Some(serde_json::from_str(raw.get()).expect("extras are JSON"))
        }

        fn material(&self, name: &str) -> &Material {
            &self.root.materials[self.primitive(name).material.expect("a material").value()]
        }
    }

    fn geometric_normal(t: &[[f64; 3]; 3]) -> [f64; 3] {
        cross(sub(t[1], t[0]), sub(t[2], t[0]))
    }

    fn centroid(t: &[[f64; 3]; 3]) -> [f64; 3] {
        [0, 1, 2].map(|a| (t[0][a] + t[1][a] + t[2][a]) / 3.0)
    }

    const RED: Rgba = Rgba::opaque(0.8, 0.1, 0.1);
    const GLASS: Rgba = Rgba::new(0.6, 0.8, 0.9, 0.3);

    fn cuboid(min_m: [f64; 3], max_m: [f64; 3], facing: Facing) -> Shape {
        Shape::Box { min_m, max_m, facing }
    }

    fn single(shape: Shape) -> Parsed {
        let mut scene = SceneBuilder::new();
        scene.add(NodeId::ROOT, "it", shape, RED, Value::Null).expect("valid shape");
        parse(&scene.to_glb().expect("writes"))
    }

    /// A scene with every kind of element, also the one given to the Khronos validator.
    fn everything() -> SceneBuilder {
        let mut scene = SceneBuilder::new();
        scene.set_scene_extras(json!({"kind": "test"})).expect("object");
        let boundaries = scene.add_group(NodeId::ROOT, "boundaries", json!({})).expect("group");
        let room = cuboid([-2.5, -3.0, -1.2], [2.5, 3.0, 1.4], Facing::Inward);
        let extras = json!({"min_m": [-2.5, -3.0, -1.2], "sources": ["audio", "vision"]});
        scene.add(boundaries, "room", room, Rgba::from_srgb_hex(0xdddddd), extras).expect("room");
        let wall = [[-2.5, -3.0, -1.2], [-2.5, 3.0, -1.2], [-2.5, 3.0, 1.4], [-2.5, -3.0, 1.4]];
        let quad = Shape::Quad { corners_m: wall, double_sided: true };
        let extras = json!({"offset_m": -2.5, "materials": ["glass"], "confidence": 0.9});
        scene.add(boundaries, "boundary:-x", quad, GLASS, extras).expect("quad");
        let cuboids = scene.add_group(NodeId::ROOT, "cuboids", Value::Null).expect("group");
        let table = cuboid([0.1, 0.2, -1.2], [1.1, 0.9, -0.45], Facing::Outward);
        scene.add(cuboids, "cuboid:3", table, RED, json!({"label": "table"})).expect("box");
        let prism = Shape::Triangles {
            triangles_m: vec![[[0.0, 1.35, 0.0], [0.2, 1.35, 0.0], [0.1, 1.35, 0.2]]],
            double_sided: false,
        };
        scene.add(NodeId::ROOT, "object:prism", prism, RED, Value::Null).expect("triangle");
        let camera = Shape::Marker { centre_m: [0.0, 0.0, 0.0], size_m: 0.05 };
        let sensor =
            scene.add(NodeId::ROOT, "sensor:top_camera", camera, RED, json!({})).expect("marker");
        let corners = [[-0.1, 0.3, -0.1], [0.1, 0.3, -0.1], [0.1, 0.3, 0.1], [-0.1, 0.3, 0.1]];
        let frustum = Shape::frustum([0.0; 3], corners);
        scene.add(sensor, "sensor:top_camera:frustum", frustum, RED, Value::Null).expect("lines");
        let points = Shape::Points { points_m: vec![[0.5, 1.35, 0.1], [0.6, 1.4, 0.12]] };
        scene
            .add(NodeId::ROOT, "points", points, GLASS, json!({"residual_m": 0.01}))
            .expect("points");
        let edges = Shape::Lines { segments_m: vec![[[0.0; 3], [1.0, 0.0, 0.0]]] };
        scene
            .add(NodeId::ROOT, "edges", edges, Rgba::opaque(0.0, 0.0, 0.0), Value::Null)
            .expect("lines");
        let nothing = Shape::Points { points_m: Vec::new() };
        scene
            .add(NodeId::ROOT, "point:none", nothing, RED, json!({"why": "empty"}))
            .expect("empty");
        scene
    }

    #[test]
    fn container_chunks_are_padded_in_every_case() {
        let mut json_paddings = HashSet::new();
        for k in 0..4 {
            let mut scene = SceneBuilder::new();
            scene.set_scene_extras(json!({"pad": "p".repeat(k)})).expect("object");
            // One triangle: its 3 u16 indices end the buffer at 2 mod 4.
            let t = Shape::Triangles {
                triangles_m: vec![[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]],
                double_sided: false,
            };
            scene.add(NodeId::ROOT, "t", t, RED, Value::Null).expect("triangle");
            let parsed = parse(&scene.to_glb().expect("writes"));
            assert_eq!(parsed.bin_padding, 2);
            for view in &parsed.root.buffer_views {
                assert_eq!(view.byte_offset.map_or(0, |o| o.0) % 4, 0, "views start 4-aligned");
            }
            json_paddings.insert(parsed.json_padding);
        }
        assert_eq!(json_paddings.len(), 4, "extras of 0..4 bytes exercise every JSON padding");
    }

    #[test]
    fn empty_scene_is_just_the_root_without_a_bin_chunk() {
        let glb = SceneBuilder::new().to_glb().expect("writes");
        let parsed = parse(&glb);
        assert_eq!(glb.len(), 20 + u32_at(&glb, 12));
        assert_eq!(parsed.root.nodes.len(), 1);
        assert_eq!(parsed.root.nodes[0].name.as_deref(), Some(ROOT_NODE_NAME));
        assert!(parsed.root.meshes.is_empty() && parsed.root.accessors.is_empty());
        assert_eq!(parsed.root.asset.version, "2.0");
    }

    #[test]
    fn names_extras_and_hierarchy_round_trip() {
        let parsed = parse(&everything().to_glb().expect("writes"));
        let root = &parsed.root;
        assert_eq!(root.scene.map(|s| s.value()), Some(0));
        assert_eq!(root.scenes[0].nodes.iter().map(|n| n.value()).collect::<Vec<_>>(), [0]);
        let scene_extras = root.scenes[0].extras.as_ref().expect("scene extras").get();
        assert_eq!(
            serde_json::from_str::<Value>(scene_extras).expect("JSON"),
            json!({"kind": "test"})
        );
        let child_names = |name: &str| -> Vec<String> {
            let children = parsed.node(name).1.children.clone().unwrap_or_default();
            children.iter().map(|c| root.nodes[c.value()].name.clone().expect("named")).collect()
        };
        assert_eq!(
            child_names(ROOT_NODE_NAME),
            [
                "boundaries",
                "cuboids",
                "object:prism",
                "sensor:top_camera",
                "points",
                "edges",
                "point:none"
            ]
        );
        assert_eq!(child_names("boundaries"), ["room", "boundary:-x"]);
        assert_eq!(child_names("cuboids"), ["cuboid:3"]);
        assert_eq!(child_names("sensor:top_camera"), ["sensor:top_camera:frustum"]);
        assert_eq!(
            parsed.extras("boundary:-x"),
            Some(json!({"offset_m": -2.5, "materials": ["glass"], "confidence": 0.9}))
        );
        assert_eq!(parsed.extras("cuboid:3"), Some(json!({"label": "table"})));
        assert_eq!(parsed.extras("boundaries"), Some(json!({})));
        assert_eq!(parsed.extras("cuboids"), None);
        assert_eq!(parsed.extras("point:none"), Some(json!({"why": "empty"})));
        assert!(parsed.node("point:none").1.mesh.is_none(), "an empty point set has no mesh");
        assert!(parsed.node("cuboids").1.mesh.is_none());
        for (i, node) in root.nodes.iter().enumerate() {
            assert!(node.translation.is_none() && node.scale.is_none() && node.matrix.is_none());
            assert_eq!(node.rotation.is_some(), i == 0, "only the root rotates");
        }
    }

    #[test]
    fn root_rotation_maps_z_up_to_y_up() {
        let parsed = parse(&SceneBuilder::new().to_glb().expect("writes"));
        let [x, y, z, w] = parsed.root.nodes[0].rotation.expect("rotation").0.map(f64::from);
        let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        let cases = [
            ([1.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
            ([0.0, 1.0, 0.0], [0.0, 0.0, -1.0]),
            ([0.0, 0.0, 1.0], [0.0, 1.0, 0.0]),
        ];
        for (p_z_up, p_y_up) in cases {
            let rotated = q * nalgebra::Vector3::from(p_z_up);
            assert!(
                (rotated - nalgebra::Vector3::from(p_y_up)).norm() < 1e-6,
                "{p_z_up:?} -> {rotated:?}"
            );
        }
    }

    #[test]
    fn accessor_counts_and_bounds_match_the_data() {
        let parsed = parse(&everything().to_glb().expect("writes"));
        let count =
            |name: &str| parsed.attribute(name, Semantic::Positions).expect("POSITION").count.0;
        let index_count = |name: &str| parsed.indices(name).len();
        assert_eq!((count("cuboid:3"), index_count("cuboid:3")), (24, 36));
        assert_eq!((count("boundary:-x"), index_count("boundary:-x")), (4, 6));
        assert_eq!((count("object:prism"), index_count("object:prism")), (3, 3));
        assert_eq!((count("sensor:top_camera"), index_count("sensor:top_camera")), (24, 24));
        assert_eq!(count("points"), 2);
        assert_eq!(count("sensor:top_camera:frustum"), 16);
        assert_eq!(count("edges"), 2);
        for (name, mode) in [
            ("points", Mode::Points),
            ("edges", Mode::Lines),
            ("sensor:top_camera:frustum", Mode::Lines),
        ] {
            let primitive = parsed.primitive(name);
            assert_eq!(primitive.mode, Checked::Valid(mode));
            assert!(primitive.indices.is_none());
            assert!(parsed.attribute(name, Semantic::Normals).is_none());
        }
        assert_eq!(parsed.positions("points"), [[0.5, 1.35, 0.1], [0.6, 1.4, 0.12]]);
        let bounds_of = |name: &str| {
            let accessor = parsed.attribute(name, Semantic::Positions).expect("POSITION");
            let as_f32 = |v: &Option<Value>| -> Vec<f32> {
                let v: Vec<f64> =
                    serde_json::from_value(v.clone().expect("min/max")).expect("numbers");
                v.into_iter().map(|c| c as f32).collect()
            };
            (as_f32(&accessor.min), as_f32(&accessor.max))
        };
        assert_eq!(bounds_of("cuboid:3"), (vec![0.1, 0.2, -1.2], vec![1.1, 0.9, -0.45]));
        assert_eq!(bounds_of("sensor:top_camera"), (vec![-0.025; 3], vec![0.025; 3]));
        // Every POSITION accessor: min/max are exactly the extremes of the written values.
        for (i, node) in parsed.root.nodes.iter().enumerate().filter(|(_, n)| n.mesh.is_some()) {
            let name = node.name.as_deref().expect("named");
            let (min, max) = bounds(&parsed.positions(name));
            assert_eq!(bounds_of(name), (min.to_vec(), max.to_vec()), "node {i} {name}");
            let view = parsed
                .attribute(name, Semantic::Positions)
                .and_then(|a| a.buffer_view)
                .expect("view");
            assert_eq!(parsed.root.buffer_views[view.value()].byte_stride, Some(Stride(12)));
        }
    }

    #[test]
    fn box_faces_point_outward_or_inward_as_asked() {
        let (min_m, max_m) = ([-1.0, 0.5, 2.0], [3.0, 1.5, 2.5]);
        let centre = [1.0, 1.0, 2.25];
        for (facing, sign) in [(Facing::Outward, 1.0), (Facing::Inward, -1.0)] {
            let parsed = single(cuboid(min_m, max_m, facing));
            let triangles = parsed.triangles("it");
            assert_eq!(triangles.len(), 12);
            let mut area = 0.0;
            for t in &triangles {
                let n = geometric_normal(t);
                area += dot(n, n).sqrt() / 2.0;
                assert!(sign * dot(n, sub(centroid(t), centre)) > 0.0, "{facing:?}: {t:?}");
            }
            let surface = 2.0 * (4.0 * 1.0 + 4.0 * 0.5 + 1.0 * 0.5);
            assert!((area - surface).abs() < 1e-5, "faces cover the surface once: {area}");
            assert!(!parsed.material("it").double_sided);
            assert_written_normals_follow_winding(&parsed);
        }
    }

    /// Each vertex normal is the unit normal of the triangles using that vertex.
    fn assert_written_normals_follow_winding(parsed: &Parsed) {
        let normals = parsed.vec3s(parsed.attribute("it", Semantic::Normals).expect("NORMAL"));
        for (t, corners) in parsed.triangles("it").iter().zip(parsed.indices("it").chunks(3)) {
            let n = unit(geometric_normal(t)).expect("not degenerate");
            for &i in corners {
                let written = normals[i as usize].map(f64::from);
                assert!((dot(written, written) - 1.0).abs() < 1e-6);
                assert!(dot(written, n) > 0.9999, "normal {written:?} vs winding {n:?}");
            }
        }
    }

    #[test]
    fn marker_is_a_closed_octahedron_facing_outward() {
        let centre = [1.0, -2.0, 0.5];
        let parsed = single(Shape::Marker { centre_m: centre, size_m: 0.2 });
        let triangles = parsed.triangles("it");
        assert_eq!(triangles.len(), 8);
        for t in &triangles {
            assert!(dot(geometric_normal(t), sub(centroid(t), centre)) > 0.0, "{t:?}");
        }
        let signs: HashSet<[bool; 3]> =
            triangles.iter().map(|t| [0, 1, 2].map(|a| centroid(t)[a] > centre[a])).collect();
        assert_eq!(signs.len(), 8, "one face per octant");
        assert_written_normals_follow_winding(&parsed);
    }

    #[test]
    fn quad_and_triangles_front_side_follows_the_right_hand_rule() {
        let ccw_from_above = [[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [2.0, 1.0, 1.0], [0.0, 1.0, 1.0]];
        let mut cw_from_above = ccw_from_above;
        cw_from_above.reverse();
        for (corners_m, up) in [(ccw_from_above, 1.0), (cw_from_above, -1.0)] {
            let parsed = single(Shape::Quad { corners_m, double_sided: false });
            let triangles = parsed.triangles("it");
            assert_eq!(triangles.len(), 2);
            for t in &triangles {
                assert!(up * geometric_normal(t)[2] > 0.0);
            }
            assert_written_normals_follow_winding(&parsed);
        }
        let tri = [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]; // right-hand normal −x
        let parsed = single(Shape::Triangles { triangles_m: vec![tri], double_sided: true });
        assert!(geometric_normal(&parsed.triangles("it")[0])[0] < 0.0);
        assert!(parsed.material("it").double_sided);
        assert_written_normals_follow_winding(&parsed);
    }

    #[test]
    fn one_material_per_colour_and_sidedness() {
        let mut scene = SceneBuilder::new();
        let quad = |z: f64, double_sided| Shape::Quad {
            corners_m: [[0.0, 0.0, z], [1.0, 0.0, z], [1.0, 1.0, z], [0.0, 1.0, z]],
            double_sided,
        };
        scene.add(NodeId::ROOT, "a", quad(0.0, false), RED, Value::Null).expect("a");
        scene.add(NodeId::ROOT, "b", quad(1.0, false), RED, Value::Null).expect("b");
        scene.add(NodeId::ROOT, "c", quad(2.0, true), RED, Value::Null).expect("c");
        scene.add(NodeId::ROOT, "d", quad(3.0, true), GLASS, Value::Null).expect("d");
        let parsed = parse(&scene.to_glb().expect("writes"));
        assert_eq!(parsed.root.materials.len(), 3);
        assert_eq!(parsed.primitive("a").material, parsed.primitive("b").material);
        assert_ne!(parsed.primitive("a").material, parsed.primitive("c").material);
        let red = parsed.material("a");
        assert_eq!(red.pbr_metallic_roughness.base_color_factor.0, [0.8, 0.1, 0.1, 1.0]);
        assert_eq!(red.alpha_mode, Checked::Valid(AlphaMode::Opaque));
        assert_eq!(red.pbr_metallic_roughness.metallic_factor.0, 0.0);
        assert!(parsed.material("c").double_sided);
        let glass = parsed.material("d");
        assert_eq!(glass.alpha_mode, Checked::Valid(AlphaMode::Blend));
        assert_eq!(glass.pbr_metallic_roughness.base_color_factor.0, [0.6, 0.8, 0.9, 0.3]);
        assert_eq!(glass.name.as_deref(), Some("rgba:99cce64d:double_sided"));
    }

    #[test]
    fn srgb_hex_converts_to_linear() {
        let c = Rgba::from_srgb_hex(0xff8000);
        assert_eq!((c.r, c.b, c.a), (1.0, 0.0, 1.0));
        assert!((c.g - 0.2158605).abs() < 1e-6, "{}", c.g);
    }

    #[test]
    fn many_vertices_switch_to_u32_indices() {
        let triangles_m: Vec<[[f64; 3]; 3]> = (0..21_846)
            .map(|i| {
                let x = f64::from(i);
                [[x, 0.0, 0.0], [x + 1.0, 0.0, 0.0], [x, 1.0, 0.0]]
            })
            .collect();
        let parsed = single(Shape::Triangles { triangles_m, double_sided: false });
        let index = parsed.primitive("it").indices.expect("indices");
        let accessor = &parsed.root.accessors[index.value()];
        assert!(matches!(
            accessor.component_type,
            Checked::Valid(GenericComponentType(ComponentType::U32))
        ));
        let indices = parsed.indices("it");
        assert_eq!(indices.len(), 65_538);
        assert!(indices.iter().enumerate().all(|(i, &v)| v as usize == i));
        assert_eq!(parsed.triangles("it")[21_845][1], [21_846.0, 0.0, 0.0]);
    }

    #[test]
    fn invalid_input_is_rejected_and_leaves_the_scene_unchanged() {
        let mut scene = SceneBuilder::new();
        let ok = || Shape::Marker { centre_m: [0.0; 3], size_m: 0.1 };
        let shape_errors = [
            cuboid([f64::NAN, 0.0, 0.0], [1.0; 3], Facing::Outward),
            Shape::Points { points_m: vec![[0.0, f64::INFINITY, 0.0]] },
            Shape::Lines { segments_m: vec![[[0.0; 3], [1e39, 0.0, 0.0]]] },
            Shape::Marker { centre_m: [0.0, 0.0, f64::NEG_INFINITY], size_m: 0.1 },
            Shape::Quad {
                corners_m: [[0.0; 3], [1.0, 0.0, 0.0], [1.0, f64::NAN, 0.0], [0.0; 3]],
                double_sided: false,
            },
        ];
        for shape in shape_errors {
            let err = scene.add(NodeId::ROOT, "x", shape.clone(), RED, Value::Null);
            assert!(matches!(err, Err(GlbError::NonFinite { .. })), "{shape:?}: {err:?}");
        }
        let degenerate = [
            cuboid([0.0; 3], [1.0, 1.0, 0.0], Facing::Inward),
            cuboid([0.0; 3], [1.0, -1.0, 1.0], Facing::Outward),
            Shape::Quad {
                corners_m: [[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]],
                double_sided: false,
            },
            Shape::Quad {
                corners_m: [[0.0; 3], [1.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
                double_sided: false,
            },
            Shape::Triangles {
                triangles_m: vec![[[0.0; 3], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]],
                double_sided: false,
            },
            Shape::Marker { centre_m: [0.0; 3], size_m: 0.0 },
            Shape::Marker { centre_m: [0.0; 3], size_m: f64::NAN },
        ];
        for shape in degenerate {
            let err = scene.add(NodeId::ROOT, "x", shape.clone(), RED, Value::Null);
            assert!(matches!(err, Err(GlbError::InvalidShape { .. })), "{shape:?}: {err:?}");
        }
        for colour in [
            Rgba::opaque(1.5, 0.0, 0.0),
            Rgba::new(0.0, 0.0, 0.0, f32::NAN),
            Rgba::opaque(-0.1, 0.0, 0.0),
        ] {
            let err = scene.add(NodeId::ROOT, "x", ok(), colour, Value::Null);
            assert!(matches!(err, Err(GlbError::InvalidColour { .. })), "{colour:?}: {err:?}");
        }
        for extras in [json!([1, 2]), json!("text"), json!(3)] {
            let err = scene.add(NodeId::ROOT, "x", ok(), RED, extras);
            assert!(matches!(err, Err(GlbError::ExtrasNotObject { .. })), "{err:?}");
        }
        assert!(matches!(
            scene.add(NodeId::ROOT, "", ok(), RED, Value::Null),
            Err(GlbError::EmptyName)
        ));
        let err = scene.add_group(NodeId::ROOT, ROOT_NODE_NAME, Value::Null);
        assert!(matches!(err, Err(GlbError::DuplicateName(_))), "{err:?}");
        let mut other = SceneBuilder::new();
        other.add_group(NodeId::ROOT, "g1", Value::Null).expect("g1");
        let foreign = other.add_group(NodeId::ROOT, "g2", Value::Null).expect("g2");
        let err = scene.add(foreign, "x", ok(), RED, Value::Null);
        assert!(matches!(err, Err(GlbError::UnknownParent { .. })), "{err:?}");

        // Nothing was added: the scene is still only its root, and "x" is still free.
        let parsed = parse(&scene.to_glb().expect("writes"));
        assert_eq!(parsed.root.nodes.len(), 1);
        assert!(parsed.root.materials.is_empty());
        scene.add(NodeId::ROOT, "x", ok(), RED, Value::Null).expect("x is free");
        let err = scene.add(NodeId::ROOT, "x", ok(), RED, Value::Null);
        assert!(matches!(err, Err(GlbError::DuplicateName(_))), "{err:?}");
    }

    /// Runs the Khronos glTF-Validator through `tests/js/validate-gltf.mjs`. Skips (saying so)
    /// when node or `tests/js/node_modules` is missing, unless `AVRECON_REQUIRE_GLTF_VALIDATOR`
    /// is set, in which case the test fails instead.
    #[test]
    fn khronos_validator_reports_no_errors_or_warnings() {
        let js = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/js");
        let node_ok = std::process::Command::new("node")
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success());
        let installed = js.join("node_modules/gltf-validator/package.json").is_file();
        if !(node_ok && installed) {
            let why =
                format!("needs node and `npm ci` in {} (node found: {node_ok})", js.display());
            assert!(std::env::var_os("AVRECON_REQUIRE_GLTF_VALIDATOR").is_none(), "{why}");
            eprintln!("skipping the Khronos glTF-Validator test: {why}");
            return;
        }
        let dir = tempfile::tempdir().expect("temp dir");
        let everything_glb = dir.path().join("everything.glb");
        std::fs::write(&everything_glb, everything().to_glb().expect("writes")).expect("write");
        let mut big = SceneBuilder::new();
        let triangles_m = (0..30_000).map(|i| {
            let x = f64::from(i) * 0.01;
            [[x, 0.0, 0.0], [x + 0.01, 0.0, 0.0], [x, 0.0, 0.01]]
        });
        let triangles =
            Shape::Triangles { triangles_m: triangles_m.collect(), double_sided: false };
        big.add(NodeId::ROOT, "big", triangles, RED, Value::Null).expect("big");
        let big_glb = dir.path().join("u32-indices.glb");
        std::fs::write(&big_glb, big.to_glb().expect("writes")).expect("write");
        let empty_glb = dir.path().join("empty.glb");
        std::fs::write(&empty_glb, SceneBuilder::new().to_glb().expect("writes")).expect("write");

        let output = std::process::Command::new("node")
            .arg(js.join("validate-gltf.mjs"))
            .args([&everything_glb, &big_glb, &empty_glb])
            .output()
            .expect("node runs");
        let stdout = String::from_utf8_lossy(&output.stdout);
        eprintln!("{stdout}{}", String::from_utf8_lossy(&output.stderr));
        assert!(output.status.success(), "validator found errors");
        let reports: Vec<Value> = stdout
            .lines()
            .map(|l| serde_json::from_str(l).expect("one JSON report per line"))
            .collect();
        assert_eq!(reports.len(), 3);
        for report in reports {
            assert_eq!(report["numErrors"], 0, "{report}");
            assert_eq!(report["numWarnings"], 0, "{report}");
        }
    }
}
