//! Ray queries: the scene flattened by shape type with its planes precomputed.

use super::*;

/// A scene flattened for fast ray queries: shapes grouped by type with their planes
/// precomputed. Build it once per render with [`Scene::prepare`].
#[derive(Clone, Debug)]
pub struct PreparedScene<'a> {
    pub(super) scene: &'a Scene,
    pub(super) axis_rects: Vec<AxisRect>,
    pub(super) rects: Vec<PreparedRect>,
    pub(super) boxes: Vec<(Point3<f64>, Point3<f64>, usize)>,
    pub(super) spheres: Vec<(Point3<f64>, f64, usize)>,
}

/// A rectangle whose normal and edges lie along the axes: tested with the ray's
/// reciprocal direction, no dot products and no division.
#[derive(Clone, Copy, Debug)]
pub(super) struct AxisRect {
    pub(super) axis: usize,
    pub(super) plane: f64,
    /// Axis and sign of u, and of v.
    pub(super) u_axis: usize,
    pub(super) u_sign: f64,
    pub(super) v_axis: usize,
    pub(super) v_sign: f64,
    pub(super) origin: Point3<f64>,
    pub(super) size: [f64; 2],
    pub(super) object: usize,
}

pub(super) fn axis_of(v: &Vector3<f64>) -> Option<(usize, f64)> {
    (0..3).find_map(|k| {
        let others_zero = (0..3).filter(|&j| j != k).all(|j| v[j] == 0.0);
        (others_zero && v[k].abs() == 1.0).then_some((k, v[k]))
    })
}

#[derive(Clone, Copy, Debug)]
pub(super) struct PreparedRect {
    pub(super) origin: Point3<f64>,
    pub(super) u: Vector3<f64>,
    pub(super) v: Vector3<f64>,
    pub(super) n: Vector3<f64>,
    pub(super) offset: f64,
    pub(super) size: [f64; 2],
    pub(super) object: usize,
}

impl Scene {
    /// Flattens the scene for ray queries.
    pub fn prepare(&self) -> PreparedScene<'_> {
        let mut rects = Vec::new();
        let mut axis_rects = Vec::new();
        let mut boxes = Vec::new();
        let mut spheres = Vec::new();
        for (i, o) in self.objects.iter().enumerate() {
            match &o.shape {
                Shape::Rect { origin, u, v, size } => {
                    let n = v.cross(u);
                    if let (Some((axis, _)), Some((u_axis, u_sign)), Some((v_axis, v_sign))) =
                        (axis_of(&n), axis_of(u), axis_of(v))
                    {
                        axis_rects.push(AxisRect {
                            axis,
                            plane: origin[axis],
                            u_axis,
                            u_sign,
                            v_axis,
                            v_sign,
                            origin: *origin,
                            size: *size,
                            object: i,
                        });
                        continue;
                    }
                    rects.push(PreparedRect {
                        origin: *origin,
                        u: *u,
                        v: *v,
                        n,
                        offset: n.dot(&origin.coords),
                        size: *size,
                        object: i,
                    })
                }
                Shape::Cuboid { min, max } => boxes.push((*min, *max, i)),
                Shape::Sphere { center, radius } => spheres.push((*center, *radius, i)),
            }
        }
        PreparedScene {
            scene: self,
            axis_rects,
            rects,
            boxes,
            spheres,
        }
    }
}

impl PreparedScene<'_> {
    /// Radiance seen along a ray (as [`Scene::radiance`]).
    #[inline]
    pub fn radiance(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Rgb {
        match self.hit(o, d) {
            Some((_, c)) => c,
            None => match &self.scene.environment {
                Some(env) => env.radiance(d),
                None => self.scene.background,
            },
        }
    }

    /// The nearest object along a ray: its distance (in units of |d|) and radiance.
    #[inline]
    pub fn hit(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<(f64, Rgb)> {
        let mut best_t = f64::INFINITY;
        // (object, u, v) of the nearest hit so far.
        let mut best: Option<(usize, f64, f64)> = None;
        let inv_d = [1.0 / d.x, 1.0 / d.y, 1.0 / d.z];
        for r in &self.axis_rects {
            let t = (r.plane - o[r.axis]) * inv_d[r.axis];
            if !(t > 1e-9 && t < best_t) {
                continue;
            }
            let a = (o[r.u_axis] + d[r.u_axis] * t - r.origin[r.u_axis]) * r.u_sign;
            let b = (o[r.v_axis] + d[r.v_axis] * t - r.origin[r.v_axis]) * r.v_sign;
            if a >= 0.0 && a <= r.size[0] && b >= 0.0 && b <= r.size[1] {
                best_t = t;
                best = Some((r.object, a, b));
            }
        }
        for r in &self.rects {
            let denom = r.n.dot(d);
            if denom.abs() < 1e-12 {
                continue;
            }
            let t = (r.offset - r.n.dot(&o.coords)) / denom;
            if t <= 1e-9 || t >= best_t {
                continue;
            }
            let rel = o + d * t - r.origin;
            let (a, b) = (rel.dot(&r.u), rel.dot(&r.v));
            if a >= 0.0 && a <= r.size[0] && b >= 0.0 && b <= r.size[1] {
                best_t = t;
                best = Some((r.object, a, b));
            }
        }
        for &(min, max, i) in &self.boxes {
            let mut t0 = f64::NEG_INFINITY;
            let mut t1 = f64::INFINITY;
            let mut axis = 0usize;
            for k in 0..3 {
                let inv = inv_d[k];
                let (mut a, mut b) = ((min[k] - o[k]) * inv, (max[k] - o[k]) * inv);
                if a > b {
                    std::mem::swap(&mut a, &mut b);
                }
                if a > t0 {
                    t0 = a;
                    axis = k;
                }
                t1 = t1.min(b);
            }
            if t0 <= t1 && t0 > 1e-9 && t0 < best_t {
                best_t = t0;
                let rel = o + d * t0 - min;
                let (u, v) = match axis {
                    0 => (rel.y, -rel.z),
                    1 => (rel.x, -rel.z),
                    _ => (rel.x, rel.y),
                };
                best = Some((i, u, v));
            }
        }
        for &(center, radius, i) in &self.spheres {
            let oc = o - center;
            let b = oc.dot(d);
            let c = oc.norm_squared() - radius * radius;
            let dd = d.norm_squared();
            let disc = b * b - dd * c;
            if disc < 0.0 {
                continue;
            }
            let sq = disc.sqrt();
            let mut t = (-b - sq) / dd;
            if t <= 1e-9 {
                t = (-b + sq) / dd;
            }
            if t > 1e-9 && t < best_t {
                best_t = t;
                let q = (o + d * t - center) / radius;
                let az = q.y.atan2(q.x);
                let el = q.z.clamp(-1.0, 1.0).asin();
                best = Some((i, az * radius, -el * radius));
            }
        }
        best.map(|(i, u, v)| (best_t, self.scene.objects[i].texture.eval(u, v)))
    }
}
