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

/// The paper's visualisation (§4): the truncated virtual pyramid, textured with the
/// pyramid atlas (`stitch --projection pyramid`), as a `.glb`. Face i lies on the image
/// plane of camera i's ideal virtual camera at its focal length (one pixel = 1 mm),
/// clipped to the cell: the opening's hexagon for the centre camera, the mirror face's
/// trapezoid for a side camera. Seen from O, inside, every face shows its cell exactly
/// where it is.
pub fn pyramid_glb(
    rig: &Rig,
    atlas_png: Vec<u8>,
    atlas_size: (u32, u32),
    tile: (u32, u32),
) -> Vec<u8> {
    let mut positions = Vec::new();
    let mut uvs = Vec::new();
    let mut indices = Vec::new();
    for i in 0..rig.cameras.len() {
        let k = rig.cameras[i].intrinsics;
        let virt = rig.ideal_virtual_pose(i);
        let cam_from_rig = virt.inverse();
        let corners: Vec<Point3<f64>> = match rig.cameras[i].role {
            hemicam_core::CameraRole::Centre => (0..rig.faces())
                .map(|f| rig.prism.opening_edge(f).0)
                .collect(),
            hemicam_core::CameraRole::Side { face } => rig.prism.face_polygon(face).to_vec(),
        };
        let (tx, ty) = (
            (i % 4) as f64 * tile.0 as f64,
            (i / 4) as f64 * tile.1 as f64,
        );
        // The cell's polygon in the tile's pixels, clipped to the tile (the sensor cuts
        // the centre hexagon's tips).
        let px: Vec<(f64, f64)> = corners
            .iter()
            .map(|p| {
                let c = cam_from_rig.transform_point(p);
                (k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy)
            })
            .collect();
        let (w, h) = (tile.0 as f64 - 0.5, tile.1 as f64 - 0.5);
        let clipped = clip_polygon(&px, -0.5, -0.5, w, h);
        let base = positions.len() as u32;
        for &(u, v) in &clipped {
            // On the face plane at distance f (pixels as millimetres).
            let on_plane = Point3::new((u - k.cx) / k.fx * k.fx, (v - k.cy) / k.fy * k.fx, k.fx);
            positions.push(gltf_from_rig(&virt.transform_point(&on_plane)));
            uvs.push([
                ((tx + u + 0.5) / atlas_size.0 as f64) as f32,
                ((ty + v + 0.5) / atlas_size.1 as f64) as f32,
            ]);
        }
        let corners = clipped;
        for j in 1..corners.len() as u32 - 1 {
            indices.extend_from_slice(&[base, base + j, base + j + 1]);
        }
    }
    let mesh = Mesh {
        name: "virtual pyramid".into(),
        positions,
        normals: None,
        uvs: Some(uvs),
        indices,
        primitive: Primitive::Triangles,
        material: Material {
            texture_png: Some(atlas_png),
            double_sided: true,
            unlit: true,
            ..material("pyramid atlas", [1.0, 1.0, 1.0, 1.0], 0.0, 1.0)
        },
    };
    glb_from_meshes(&[mesh])
}

/// Sutherland–Hodgman clip of a convex polygon to the rectangle [x0, x1] × [y0, y1].
fn clip_polygon(poly: &[(f64, f64)], x0: f64, y0: f64, x1: f64, y1: f64) -> Vec<(f64, f64)> {
    let mut out = poly.to_vec();
    let edges: [(usize, f64, bool); 4] =
        [(0, x0, true), (0, x1, false), (1, y0, true), (1, y1, false)];
    for (axis, bound, keep_above) in edges {
        let inside = |p: &(f64, f64)| {
            let c = if axis == 0 { p.0 } else { p.1 };
            if keep_above {
                c >= bound
            } else {
                c <= bound
            }
        };
        let input = std::mem::take(&mut out);
        for i in 0..input.len() {
            let (a, b) = (input[i], input[(i + 1) % input.len()]);
            let (ia, ib) = (inside(&a), inside(&b));
            if ia {
                out.push(a);
            }
            if ia != ib {
                let (ca, cb) = if axis == 0 { (a.0, b.0) } else { (a.1, b.1) };
                let t = (bound - ca) / (cb - ca);
                out.push((a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1)));
            }
        }
    }
    out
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

    #[test]
    fn pyramid_model_has_seven_textured_faces() {
        let rig = RigSpec::prototype().build().unwrap();
        let png = crate::plot::png_from_rgb(&[128u8; 8 * 4 * 3], 8, 4).unwrap();
        let bytes = pyramid_glb(&rig, png, (2560, 960), (640, 480));
        let gltf = gltf::Gltf::from_slice(&bytes).expect("a glTF reader accepts the file");
        let mesh = gltf.meshes().next().unwrap();
        assert_eq!(mesh.name(), Some("virtual pyramid"));
        assert_eq!(gltf.textures().count(), 1);
        // Centre hexagon clipped top and bottom (8 vertices) + six trapezoids (4 each).
        let n = mesh
            .primitives()
            .next()
            .unwrap()
            .get(&gltf::Semantic::Positions)
            .unwrap()
            .count();
        assert_eq!(n, 8 + 6 * 4);
    }

    #[test]
    fn clipping_keeps_what_is_inside() {
        let sq = [(-1.0, -1.0), (2.0, -1.0), (2.0, 2.0), (-1.0, 2.0)];
        let c = clip_polygon(&sq, 0.0, 0.0, 1.0, 1.0);
        assert_eq!(c.len(), 4);
        assert!(c
            .iter()
            .all(|&(x, y)| (0.0..=1.0).contains(&x) && (0.0..=1.0).contains(&y)));
    }
}
