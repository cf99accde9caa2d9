//! Binary STL of a closed polygon mesh (millimetres), for having the prism made.

use nalgebra::{Point3, Vector3};

/// Binary STL bytes of convex planar polygons, fan-triangulated, with their normals.
pub fn stl_from_polygons<'a>(
    name: &str,
    polygons: impl IntoIterator<Item = (&'a [Point3<f64>], Vector3<f64>)>,
) -> Vec<u8> {
    let mut tris: Vec<([f32; 3], [[f32; 3]; 3])> = Vec::new();
    for (verts, normal) in polygons {
        for i in 1..verts.len().saturating_sub(1) {
            let f = |p: &Point3<f64>| [p.x as f32, p.y as f32, p.z as f32];
            tris.push((
                [normal.x as f32, normal.y as f32, normal.z as f32],
                [f(&verts[0]), f(&verts[i]), f(&verts[i + 1])],
            ));
        }
    }
    let mut out = Vec::with_capacity(84 + 50 * tris.len());
    let mut header = [b' '; 80];
    for (h, c) in header.iter_mut().zip(format!("hemicam {name}").bytes()) {
        *h = c;
    }
    out.extend_from_slice(&header);
    out.extend_from_slice(&(tris.len() as u32).to_le_bytes());
    for (n, vs) in tris {
        for c in n.iter().chain(vs.iter().flatten()) {
            out.extend_from_slice(&c.to_le_bytes());
        }
        out.extend_from_slice(&0u16.to_le_bytes());
    }
    out
}
