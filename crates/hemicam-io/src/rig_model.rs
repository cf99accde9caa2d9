//! 3-D models of a rig: the prism body and the camera frusta as glTF, the body alone as
//! STL.

use hemicam_core::rig::{Rig, SurfaceKind};
use nalgebra::{Point2, Point3, Vector3};

use crate::glb::{glb_from_meshes, Material, Mesh, Primitive};
use crate::stl::stl_from_polygons;

/// A rig point (mm, Z up) in glTF's frame (m, Y up).
pub fn gltf_from_rig(p: &Point3<f64>) -> [f32; 3] {
    [
        (p.x * 1e-3) as f32,
        (p.z * 1e-3) as f32,
        (-p.y * 1e-3) as f32,
    ]
}

fn gltf_dir(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.z as f32, -v.y as f32]
}

fn material(name: &str, rgba: [f32; 4], metallic: f32, roughness: f32) -> Material {
    Material {
        name: name.into(),
        base_color: rgba,
        metallic,
        roughness,
        texture_png: None,
        double_sided: false,
        unlit: false,
    }
}

/// Colours of the seven (or N + 1) cameras, shared with plots and the viewer overlay.
pub fn camera_color(index: usize) -> [f32; 3] {
    const COLORS: [[f32; 3]; 8] = [
        [0.95, 0.95, 0.95],
        [0.90, 0.25, 0.20],
        [0.95, 0.60, 0.10],
        [0.85, 0.85, 0.15],
        [0.25, 0.75, 0.30],
        [0.20, 0.55, 0.95],
        [0.60, 0.35, 0.90],
        [0.90, 0.40, 0.70],
    ];
    COLORS[index % COLORS.len()]
}

/// The `.glb` of a rig: the prism (mirrors, transitions, rims, interior), each physical
/// camera's frustum (solid lines) and each virtual camera's frustum at O (the view the
/// reflection gives it).
pub fn rig_glb(rig: &Rig) -> Vec<u8> {
    let mut meshes = Vec::new();
    type Selector = fn(&SurfaceKind) -> bool;
    let groups: [(&str, Material, Selector); 3] = [
        (
            "mirror faces",
            material("mirror", [0.92, 0.93, 0.95, 1.0], 1.0, 0.05),
            |k| matches!(k, SurfaceKind::Mirror { .. }),
        ),
        (
            "flat transitions",
            material("transition", [0.9, 0.75, 0.2, 1.0], 0.0, 0.6),
            |k| matches!(k, SurfaceKind::Transition { .. }),
        ),
        (
            "body",
            material("matte body", [0.05, 0.05, 0.06, 1.0], 0.0, 0.8),
            |k| {
                matches!(
                    k,
                    SurfaceKind::Rim { .. } | SurfaceKind::Interior | SurfaceKind::Base
                )
            },
        ),
    ];
    let surfaces = rig.prism.surfaces();
    for (name, mat, select) in groups {
        let mut positions = Vec::new();
        let mut normals = Vec::new();
        let mut indices = Vec::new();
        for s in surfaces.iter().filter(|s| select(&s.kind)) {
            let base = positions.len() as u32;
            for v in &s.vertices {
                positions.push(gltf_from_rig(v));
                normals.push(gltf_dir(&s.normal));
            }
            for i in 1..s.vertices.len() as u32 - 1 {
                indices.extend_from_slice(&[base, base + i, base + i + 1]);
            }
        }
        if !indices.is_empty() {
            meshes.push(Mesh {
                name: name.into(),
                positions,
                normals: Some(normals),
                uvs: None,
                indices,
                primitive: Primitive::Triangles,
                material: mat,
            });
        }
    }
    let depth = 1.6 * rig.prism.apothem_mm;
    for (i, cam) in rig.cameras.iter().enumerate() {
        let [r, g, b] = camera_color(i);
        for (label, pose, alpha) in [
            ("", cam.rig_from_cam, 1.0),
            (" virtual", rig.virtual_pose(i), 0.5),
        ] {
            if i == 0 && !label.is_empty() {
                continue; // the centre camera is its own virtual camera
            }
            let k = &cam.intrinsics;
            let (w, h) = (k.width as f64 - 0.5, k.height as f64 - 0.5);
            let corners = [(-0.5, -0.5), (w, -0.5), (w, h), (-0.5, h)];
            let mut positions = vec![gltf_from_rig(&pose.origin())];
            for (u, v) in corners {
                let ray = k
                    .ray_from_pixel(Point2::new(u, v))
                    .unwrap_or_else(Vector3::z);
                let p = Point3::from(ray * (depth / ray.z));
                positions.push(gltf_from_rig(&pose.transform_point(&p)));
            }
            // An "up" tick above the image's top edge shows the image orientation.
            let top_mid = k
                .ray_from_pixel(Point2::new(0.5 * w, -0.5))
                .unwrap_or_else(Vector3::z);
            let tick = Point3::from(top_mid * (depth / top_mid.z) - Vector3::y() * 0.15 * depth);
            positions.push(gltf_from_rig(&pose.transform_point(&tick)));
            let indices = vec![0, 1, 0, 2, 0, 3, 0, 4, 1, 2, 2, 3, 3, 4, 4, 1, 1, 5, 5, 2];
            meshes.push(Mesh {
                name: format!("{}{label} frustum", cam.name),
                positions,
                normals: None,
                uvs: None,
                indices,
                primitive: Primitive::Lines,
                material: Material {
                    unlit: true,
                    ..material(&format!("{}{label}", cam.name), [r, g, b, alpha], 0.0, 1.0)
                },
            });
        }
    }
    glb_from_meshes(&meshes)
}

/// Binary STL of the prism body alone (mm), a closed solid someone could have made.
pub fn prism_stl(rig: &Rig) -> Vec<u8> {
    let surfaces = rig.prism.surfaces();
    stl_from_polygons(
        &format!("{} prism, mm", rig.name),
        surfaces.iter().map(|s| (s.vertices.as_slice(), s.normal)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use hemicam_core::RigSpec;

    #[test]
    fn glb_is_valid_gltf() {
        let rig = RigSpec::prototype().build().unwrap();
        let bytes = rig_glb(&rig);
        let gltf = gltf::Gltf::from_slice(&bytes).expect("a glTF reader accepts the file");
        let names: Vec<String> = gltf
            .meshes()
            .filter_map(|m| m.name().map(String::from))
            .collect();
        assert!(names.contains(&"mirror faces".to_string()));
        assert_eq!(
            names.iter().filter(|n| n.ends_with("frustum")).count(),
            7 + 6
        );
        // The mirror mesh spans the prism: 69.54 mm across flats, up to the top edges.
        let mirror = gltf
            .meshes()
            .find(|m| m.name() == Some("mirror faces"))
            .unwrap();
        let bb = mirror.primitives().next().unwrap().bounding_box();
        assert!((bb.max[1] - rig.prism.mirror_top_mm as f32 * 1e-3).abs() < 1e-6);
        // Flats face ±X (faces 0 and 3), corners lie at ±Y, i.e. ∓glTF z.
        assert!((bb.max[0] - 34.77e-3).abs() < 1e-6, "{:?}", bb);
        assert!(
            (bb.max[2] - 34.77e-3 / 30f32.to_radians().cos()).abs() < 1e-6,
            "{:?}",
            bb
        );
    }

    #[test]
    fn stl_has_the_whole_body() {
        let rig = RigSpec::prototype().build().unwrap();
        let bytes = prism_stl(&rig);
        let n = u32::from_le_bytes(bytes[80..84].try_into().unwrap()) as usize;
        assert_eq!(bytes.len(), 84 + 50 * n);
        // Six faces × (mirror, rim, transition, taper, inner wall, base), two triangles each.
        assert_eq!(n, 6 * 6 * 2);
    }
}
