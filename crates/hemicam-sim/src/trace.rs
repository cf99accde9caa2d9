//! Rays through the mirror prism.
//!
//! The body's outside is convex: a ray is clipped against the N face planes and the top
//! and bottom planes (N + 2 half-spaces), and the plane it enters through tells what it
//! hit: a face (mirror between the mirror's bottom and top edges, matte rim below), the
//! flat transitions at the top, the base, or the openings into the hollow inside. The
//! inside is not convex (vertical walls, then planes through O near the top), so rays
//! inside test each sector's wall and taper plane. A reflected ray leaves a convex body
//! outward and cannot meet it again; it starts a hair off the surface all the same.

use hemicam_core::rig::Prism;
use nalgebra::{Point3, Vector3};

/// What a ray met first.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Hit {
    /// Mirror of face k at parameter t.
    Mirror {
        /// Face.
        face: u32,
        /// Ray parameter.
        t: f64,
    },
    /// A matte part of the body (rim, transition, interior wall, base).
    Matte {
        /// Ray parameter.
        t: f64,
    },
    /// Nothing: the ray leaves the prism's neighbourhood. `through_opening` is set when
    /// it left the hollow inside through the top opening.
    Escape {
        /// Whether it passed out of the top opening.
        through_opening: bool,
    },
}

/// The prism, prepared for fast ray queries.
#[derive(Clone, Debug)]
pub struct PrismTracer {
    /// Outward face normals and offsets.
    normals: Vec<Vector3<f64>>,
    offsets: Vec<f64>,
    /// Horizontal unit vectors toward the faces.
    dirs: Vec<Vector3<f64>>,
    top: f64,
    bottom: f64,
    mirror_bottom: f64,
    inner_top: f64,
    wall: f64,
    taper_start: f64,
    /// Apothem of the taper per unit height: a(z) = taper_slope · z.
    taper_slope: f64,
    /// Apothem of the outside at z: a0 − z·cot ψ.
    outer_a0: f64,
    outer_cot: f64,
    /// Specular reflectance.
    pub reflectance: f32,
}

const EPS: f64 = 1e-7;

impl PrismTracer {
    /// Prepares a prism.
    pub fn new(p: &Prism) -> Self {
        let n = p.faces;
        let psi = p.slope();
        PrismTracer {
            normals: (0..n).map(|k| p.face_plane(k).normal).collect(),
            offsets: (0..n).map(|k| p.face_plane(k).offset).collect(),
            dirs: (0..n).map(|k| p.face_direction(k)).collect(),
            top: p.mirror_top_mm,
            bottom: p.body_bottom_mm,
            mirror_bottom: p.mirror_bottom_mm,
            inner_top: p.inner_top_apothem(),
            wall: p.inner_wall_apothem(),
            taper_start: p.taper_start_mm(),
            taper_slope: p.taper_slope(),
            outer_a0: p.apothem_mm,
            outer_cot: psi.cos() / psi.sin(),
            reflectance: p.reflectance as f32,
        }
    }

    /// The face plane's normal.
    #[inline]
    pub fn face_normal(&self, face: u32) -> Vector3<f64> {
        self.normals[face as usize]
    }

    /// Largest horizontal apothem of a point: max over faces of dir_k · p.
    #[inline]
    fn hex_apothem(&self, x: f64, y: f64) -> f64 {
        self.dirs
            .iter()
            .map(|d| d.x * x + d.y * y)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The first thing a ray meets.
    ///
    /// Clipping against the N + 2 half-spaces keeps the entry and exit parameters as
    /// fractions `num / den` with `den > 0` and compares them by cross-multiplication,
    /// so a ray costs one division instead of N + 2.
    pub fn intersect(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Hit {
        // t_in = in_num / in_den (largest entering t), t_out = out_num / out_den.
        let (mut in_num, mut in_den) = (-1.0f64, 0.0f64); // −∞
        let (mut out_num, mut out_den) = (1.0f64, 0.0f64); // +∞
        let mut entry: i64 = -1; // face index, or −2 top, −3 bottom
        let escape = Hit::Escape {
            through_opening: false,
        };
        let mut clip = |s: f64, den: f64, id: i64| -> bool {
            // Half-space s + t·den ≤ 0.
            if den < 0.0 {
                // Entering at t = s / (−den).
                let (num, dd) = (s, -den);
                if num * in_den > in_num * dd {
                    in_num = num;
                    in_den = dd;
                    entry = id;
                }
            } else if den > 0.0 {
                let (num, dd) = (-s, den);
                if num * out_den < out_num * dd {
                    out_num = num;
                    out_den = dd;
                }
            } else if s > 0.0 {
                return false;
            }
            true
        };
        for (k, (n, off)) in self.normals.iter().zip(&self.offsets).enumerate() {
            if !clip(n.dot(&o.coords) - off, n.dot(d), k as i64) {
                return escape;
            }
        }
        if !clip(o.z - self.top, d.z, -2) || !clip(self.bottom - o.z, -d.z, -3) {
            return escape;
        }
        // Empty (t_in > t_out) or behind the origin (t_out ≤ ε).
        if in_num * out_den > out_num * in_den || out_num <= EPS * out_den {
            return escape;
        }
        let t_in = if in_den > 0.0 {
            in_num / in_den
        } else {
            f64::NEG_INFINITY
        };
        if t_in <= EPS {
            // The ray starts inside the hull: in the hollow inside (the centre camera).
            return self.inside(o, d, 0.0);
        }
        let p = o + d * t_in;
        match entry {
            k if k >= 0 => {
                if p.z >= self.mirror_bottom {
                    Hit::Mirror {
                        face: k as u32,
                        t: t_in,
                    }
                } else {
                    Hit::Matte { t: t_in }
                }
            }
            -2 => {
                if self.hex_apothem(p.x, p.y) >= self.inner_top {
                    Hit::Matte { t: t_in }
                } else {
                    self.inside(o, d, t_in)
                }
            }
            _ => {
                if self.hex_apothem(p.x, p.y) >= self.wall {
                    Hit::Matte { t: t_in }
                } else {
                    self.inside(o, d, t_in)
                }
            }
        }
    }

    /// A ray inside the hollow: where does it leave it?
    fn inside(&self, o: &Point3<f64>, d: &Vector3<f64>, t0: f64) -> Hit {
        let mut best = f64::INFINITY;
        let mut wall_hit = false;
        for dir in &self.dirs {
            let s = dir.x * o.x + dir.y * o.y;
            let ds = dir.x * d.x + dir.y * d.y;
            // Vertical wall: s + t·ds = wall, valid below the taper.
            if ds > 0.0 {
                let t = (self.wall - s) / ds;
                if t > t0 + EPS && t < best {
                    let z = o.z + d.z * t;
                    if z <= self.taper_start && z >= self.bottom {
                        best = t;
                        wall_hit = true;
                    }
                }
            }
            // Taper: s + t·ds = slope·(z0 + t·dz), valid above the taper start.
            let den = ds - self.taper_slope * d.z;
            if den > 0.0 {
                let t = (self.taper_slope * o.z - s) / den;
                if t > t0 + EPS && t < best {
                    let z = o.z + d.z * t;
                    if z >= self.taper_start && z <= self.top {
                        best = t;
                        wall_hit = true;
                    }
                }
            }
        }
        // Leaving through the top or bottom opening first?
        if d.z > 0.0 {
            let t = (self.top - o.z) / d.z;
            if t > t0 && t < best {
                return Hit::Escape {
                    through_opening: true,
                };
            }
        } else if d.z < 0.0 {
            let t = (self.bottom - o.z) / d.z;
            if t > t0 && t < best {
                return Hit::Escape {
                    through_opening: false,
                };
            }
        }
        if wall_hit {
            Hit::Matte { t: best }
        } else {
            Hit::Escape {
                through_opening: false,
            }
        }
    }

    /// Outer apothem at height z.
    pub fn outer_apothem(&self, z: f64) -> f64 {
        self.outer_a0 - z * self.outer_cot
    }
}

/// Reflects direction `d` in a plane of unit normal `n`.
#[inline]
pub fn reflect(d: &Vector3<f64>, n: &Vector3<f64>) -> Vector3<f64> {
    d - n * (2.0 * n.dot(d))
}

/// How a camera ray's path ended, for radiance and for α.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Path {
    /// Final ray origin (after any reflection).
    pub origin: Point3<f64>,
    /// Final ray direction.
    pub dir: Vector3<f64>,
    /// The face it reflected off, if any.
    pub mirror: Option<u32>,
    /// It ended on a matte part of the body.
    pub matte: bool,
    /// It left the hollow inside through the top opening.
    pub through_opening: bool,
}

impl PrismTracer {
    /// Follows a camera ray through the prism: at most one reflection (the outside is
    /// convex, so a reflected ray cannot meet it again), then the scene or a matte
    /// surface.
    pub fn follow(&self, o: Point3<f64>, d: Vector3<f64>) -> Path {
        match self.intersect(&o, &d) {
            Hit::Mirror { face, t } => {
                let n = self.normals[face as usize];
                let p = o + d * t + n * 1e-6;
                let r = reflect(&d, &n);
                // The outside is convex: a ray reflected off it leaves for good.
                Path {
                    origin: p,
                    dir: r,
                    mirror: Some(face),
                    matte: false,
                    through_opening: false,
                }
            }
            Hit::Matte { .. } => Path {
                origin: o,
                dir: d,
                mirror: None,
                matte: true,
                through_opening: false,
            },
            Hit::Escape { through_opening } => Path {
                origin: o,
                dir: d,
                mirror: None,
                matte: false,
                through_opening,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hemicam_core::RigSpec;

    #[test]
    fn rays_from_o_find_their_cells() {
        let rig = RigSpec::prototype().build().unwrap();
        let tr = PrismTracer::new(&rig.prism);
        let o = Point3::origin();
        // Straight up: out of the opening. At elevation 42.5° toward face 0: its mirror
        // from the inside is not a hit (the ray is inside the hollow): it meets the wall.
        assert_eq!(
            tr.intersect(&o, &Vector3::z()),
            Hit::Escape {
                through_opening: true
            }
        );
        let e: f64 = 70f64.to_radians();
        let d = Vector3::new(e.cos(), 0.0, e.sin());
        assert_eq!(
            tr.intersect(&o, &d),
            Hit::Escape {
                through_opening: true
            }
        );
        let e: f64 = 60f64.to_radians();
        let d = Vector3::new(e.cos(), 0.0, e.sin());
        assert!(matches!(tr.intersect(&o, &d), Hit::Matte { .. }));
    }

    #[test]
    fn side_camera_axis_hits_its_mirror_and_reflects_to_the_virtual_axis() {
        let rig = RigSpec::prototype().build().unwrap();
        let tr = PrismTracer::new(&rig.prism);
        for i in 1..=6 {
            let pose = rig.cameras[i].rig_from_cam;
            let path = tr.follow(pose.origin(), pose.axis(2));
            assert_eq!(path.mirror, Some(i as u32 - 1));
            assert!(!path.matte);
            let virt = rig.ideal_virtual_pose(i).axis(2);
            assert!((path.dir - virt).norm() < 1e-12);
            // The reflected ray lies on the virtual ray from O.
            let along = path.origin.coords.cross(&virt).norm();
            assert!(along < 1e-5, "{along}");
        }
    }

    #[test]
    fn the_opening_edge_that_bounds_the_view_is_the_one_the_tracer_sees() {
        // An eye off O toward face k looks at the taper above that face from behind: the
        // body hides the top edge and the taper's lower edge bounds the view; an eye
        // off O the other way sees the top edge (the calibration's edge model against
        // the tracer).
        let rig = RigSpec::prototype().build().unwrap();
        let (prism, tr) = (&rig.prism, PrismTracer::new(&rig.prism));
        for face in 0..prism.faces {
            let toward = prism.face_direction(face);
            for (eye, hidden) in [
                (Point3::from(toward * 1.5), prism.opening_edge(face)),
                (Point3::from(-toward * 1.5), prism.taper_start_edge(face)),
            ] {
                let seen = prism.bounding_opening_edge(face, &eye);
                assert_ne!(seen, hidden, "face {face}, eye {eye}");
                // Just inside the middle of the bounding edge (toward the axis, by 0.03 mm
                // of the 0.12 mm between the two edges' lines here) the view runs out
                // through the opening; just outside it, it ends on the body.
                let ray = |(a, b): (Point3<f64>, Point3<f64>), scale: f64| {
                    let m = nalgebra::center(&a, &b);
                    let target = Point3::new(m.x * scale, m.y * scale, m.z);
                    tr.follow(eye, target - eye)
                };
                assert!(ray(seen, 0.999).through_opening, "face {face}, eye {eye}");
                assert!(ray(seen, 1.001).matte, "face {face}, eye {eye}");
                // The other edge does not bound it: just inside it, the body is seen.
                assert!(ray(hidden, 0.999).matte, "face {face}, eye {eye}");
            }
        }
    }

    #[test]
    fn below_the_mirror_is_the_matte_rim_and_above_it_the_scene() {
        let rig = RigSpec::prototype().build().unwrap();
        let tr = PrismTracer::new(&rig.prism);
        let c = rig.cameras[1].rig_from_cam.origin();
        let at = |z: f64| {
            let target = Point3::new(rig.prism.apothem_mm, 0.0, z);
            tr.follow(c, target - c)
        };
        assert!(at(5.0).matte && at(5.0).mirror.is_none());
        assert_eq!(at(40.0).mirror, Some(0));
        let over = at(rig.prism.mirror_top_mm + 0.01);
        assert!(over.mirror.is_none() && !over.matte);
    }
}
