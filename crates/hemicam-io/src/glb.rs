//! A small glTF 2.0 binary (`.glb`) writer: meshes of triangles or lines with PBR
//! materials and optional embedded PNG textures. Enough for the rig model and the
//! textured virtual pyramid; any glTF viewer reads the result.

use serde_json::{json, Value};

/// How a mesh's indices are read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Primitive {
    /// Index triples are triangles (glTF mode 4).
    Triangles,
    /// Index pairs are line segments (glTF mode 1).
    Lines,
}

/// A material: base colour, metal/roughness, and an optional PNG texture.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    /// Name shown in viewers.
    pub name: String,
    /// Linear RGBA base colour factor.
    pub base_color: [f32; 4],
    /// Metallic factor 0…1.
    pub metallic: f32,
    /// Roughness factor 0…1.
    pub roughness: f32,
    /// PNG bytes of a base colour texture, sampled with the mesh's UVs.
    pub texture_png: Option<Vec<u8>>,
    /// Render both sides.
    pub double_sided: bool,
    /// Unlit (KHR_materials_unlit): show the texture as it is, as a panorama should be.
    pub unlit: bool,
}

/// One mesh, in glTF's frame (Y up, metres).
#[derive(Clone, Debug, PartialEq)]
pub struct Mesh {
    /// Name shown in viewers.
    pub name: String,
    /// Vertex positions.
    pub positions: Vec<[f32; 3]>,
    /// Vertex normals (triangles only).
    pub normals: Option<Vec<[f32; 3]>>,
    /// Texture coordinates.
    pub uvs: Option<Vec<[f32; 2]>>,
    /// Indices into the vertices.
    pub indices: Vec<u32>,
    /// Triangles or lines.
    pub primitive: Primitive,
    /// Its material.
    pub material: Material,
}

struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    fn push_view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        let mut v = json!({"buffer": 0, "byteOffset": offset, "byteLength": bytes.len()});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.views.push(v);
        self.views.len() - 1
    }

    fn push_floats<const N: usize>(&mut self, data: &[[f32; N]], with_bounds: bool) -> usize {
        let bytes: Vec<u8> = data
            .iter()
            .flatten()
            .flat_map(|f| f.to_le_bytes())
            .collect();
        let view = self.push_view(&bytes, Some(34962));
        let kind = match N {
            2 => "VEC2",
            3 => "VEC3",
            _ => "VEC4",
        };
        let mut acc =
            json!({"bufferView": view, "componentType": 5126, "count": data.len(), "type": kind});
        if with_bounds && !data.is_empty() {
            let mut lo = [f32::INFINITY; N];
            let mut hi = [f32::NEG_INFINITY; N];
            for v in data {
                for i in 0..N {
                    lo[i] = lo[i].min(v[i]);
                    hi[i] = hi[i].max(v[i]);
                }
            }
            acc["min"] = json!(lo.to_vec());
            acc["max"] = json!(hi.to_vec());
        }
        self.accessors.push(acc);
        self.accessors.len() - 1
    }

    fn push_indices(&mut self, data: &[u32]) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|i| i.to_le_bytes()).collect();
        let view = self.push_view(&bytes, Some(34963));
        self.accessors.push(json!({"bufferView": view, "componentType": 5125, "count": data.len(), "type": "SCALAR"}));
        self.accessors.len() - 1
    }
}

/// The `.glb` bytes of a scene made of `meshes`, one node each.
pub fn glb_from_meshes(meshes: &[Mesh]) -> Vec<u8> {
    let mut b = Builder {
        bin: Vec::new(),
        views: Vec::new(),
        accessors: Vec::new(),
    };
    let mut gl_meshes = Vec::new();
    let mut materials = Vec::new();
    let mut images = Vec::new();
    let mut textures = Vec::new();
    let mut uses_unlit = false;
    for m in meshes {
        let pos = b.push_floats(&m.positions, true);
        let mut attributes = json!({"POSITION": pos});
        if let Some(n) = &m.normals {
            attributes["NORMAL"] = json!(b.push_floats(n, false));
        }
        if let Some(uv) = &m.uvs {
            attributes["TEXCOORD_0"] = json!(b.push_floats(uv, false));
        }
        let indices = b.push_indices(&m.indices);
        let mut pbr = json!({
            "baseColorFactor": m.material.base_color.to_vec(),
            "metallicFactor": m.material.metallic,
            "roughnessFactor": m.material.roughness,
        });
        if let Some(png) = &m.material.texture_png {
            let view = b.push_view(png, None);
            images.push(json!({"bufferView": view, "mimeType": "image/png"}));
            textures.push(json!({"source": images.len() - 1, "sampler": 0}));
            pbr["baseColorTexture"] = json!({"index": textures.len() - 1});
        }
        let mut mat = json!({
            "name": m.material.name,
            "pbrMetallicRoughness": pbr,
            "doubleSided": m.material.double_sided,
        });
        if m.material.unlit {
            mat["extensions"] = json!({"KHR_materials_unlit": {}});
            uses_unlit = true;
        }
        materials.push(mat);
        let mode = match m.primitive {
            Primitive::Triangles => 4,
            Primitive::Lines => 1,
        };
        gl_meshes.push(json!({
            "name": m.name,
            "primitives": [{"attributes": attributes, "indices": indices, "material": materials.len() - 1, "mode": mode}],
        }));
    }
    let nodes: Vec<Value> = meshes
        .iter()
        .enumerate()
        .map(|(i, m)| json!({"name": m.name, "mesh": i}))
        .collect();
    while !b.bin.len().is_multiple_of(4) {
        b.bin.push(0);
    }
    let mut doc = json!({
        "asset": {"version": "2.0", "generator": concat!("hemicam ", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"nodes": (0..nodes.len()).collect::<Vec<_>>()}],
        "nodes": nodes,
        "meshes": gl_meshes,
        "materials": materials,
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{"byteLength": b.bin.len()}],
    });
    if !images.is_empty() {
        doc["images"] = json!(images);
        doc["textures"] = json!(textures);
        doc["samplers"] =
            json!([{"magFilter": 9729, "minFilter": 9729, "wrapS": 33071, "wrapT": 33071}]);
    }
    if uses_unlit {
        doc["extensionsUsed"] = json!(["KHR_materials_unlit"]);
    }
    let mut json_bytes = serde_json::to_vec(&doc).unwrap_or_default();
    while !json_bytes.len().is_multiple_of(4) {
        json_bytes.push(b' ');
    }
    let total = 12 + 8 + json_bytes.len() + 8 + b.bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json_bytes);
    out.extend_from_slice(&(b.bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&b.bin);
    out
}
