//! What the rig looks at: textured planes, boxes and spheres (some orbiting the camera),
//! an optional equirectangular environment map, and the controlled-illumination scenes
//! used for calibration.
//!
//! Surfaces are emitters of their texture's radiance (no light transport between them):
//! the simulator's job is the geometry and optics of the rig, and a scene whose radiance
//! is known exactly at every point is what makes the ground truth exact.

use std::sync::Arc;

use hemicam_core::image::{equirect, Image, Rgb};
use nalgebra::{Point3, Vector3};
use serde::Deserialize;

use crate::font;
use crate::SimError;

/// A 2-D pattern in surface coordinates (mm).
#[derive(Clone, Debug)]
pub enum Pattern {
    /// One colour.
    Solid(Rgb),
    /// Squares of side `size`.
    Checker {
        /// Square side (mm).
        size: f64,
        /// Colour of the square at the origin.
        a: Rgb,
        /// The other colour.
        b: Rgb,
    },
    /// Stripes of width `period / 2`, across u (`vertical`) or across v.
    Stripes {
        /// Stripe period (mm).
        period: f64,
        /// First colour.
        a: Rgb,
        /// Second colour.
        b: Rgb,
        /// Stripes run along v (they alternate along u).
        vertical: bool,
    },
    /// An image stretched over `width × height` mm from the origin, repeating.
    Image {
        /// Linear RGB image.
        image: Arc<Image<Rgb>>,
        /// Width covered by one copy (mm).
        width: f64,
        /// Height covered by one copy (mm).
        height: f64,
    },
}

impl Pattern {
    #[inline]
    fn eval(&self, u: f64, v: f64) -> Rgb {
        match self {
            Pattern::Solid(c) => *c,
            Pattern::Checker { size, a, b } => {
                let parity = ((u / size).floor() as i64 + (v / size).floor() as i64) & 1;
                if parity == 0 {
                    *a
                } else {
                    *b
                }
            }
            Pattern::Stripes {
                period,
                a,
                b,
                vertical,
            } => {
                let x = if *vertical { u } else { v } / period;
                if x - x.floor() < 0.5 {
                    *a
                } else {
                    *b
                }
            }
            Pattern::Image {
                image,
                width,
                height,
            } => {
                let x = (u / width).rem_euclid(1.0) * image.width as f64 - 0.5;
                let y = (v / height).rem_euclid(1.0) * image.height as f64 - 0.5;
                image.sample_bilinear(x, y, true)
            }
        }
    }
}

/// Something drawn over a texture's base pattern.
#[derive(Clone, Debug)]
pub enum Overlay {
    /// A rectangle `[u0, u1] × [v0, v1]` filled with a pattern (in the panel's own
    /// coordinates, starting at its corner).
    Panel {
        /// Left (mm).
        u0: f64,
        /// Top (mm).
        v0: f64,
        /// Right (mm).
        u1: f64,
        /// Bottom (mm).
        v1: f64,
        /// Its pattern.
        pattern: Pattern,
    },
    /// A line of 5 × 7 lettering from (u0, v0), each character `cell` mm wide.
    Text {
        /// The characters.
        text: String,
        /// Left (mm).
        u0: f64,
        /// Top (mm).
        v0: f64,
        /// Character cell width (mm).
        cell: f64,
        /// Ink colour.
        color: Rgb,
    },
}

/// A base pattern and overlays, later ones on top.
#[derive(Clone, Debug)]
pub struct Texture {
    /// Everywhere else.
    pub base: Pattern,
    /// Panels and lettering.
    pub overlays: Vec<Overlay>,
}

impl Texture {
    /// A texture of one pattern.
    pub fn plain(base: Pattern) -> Self {
        Texture {
            base,
            overlays: Vec::new(),
        }
    }

    /// Radiance at surface coordinates (u, v) in mm.
    #[inline]
    pub fn eval(&self, u: f64, v: f64) -> Rgb {
        for o in self.overlays.iter().rev() {
            match o {
                Overlay::Panel {
                    u0,
                    v0,
                    u1,
                    v1,
                    pattern,
                } => {
                    if u >= *u0 && u < *u1 && v >= *v0 && v < *v1 {
                        return pattern.eval(u - u0, v - v0);
                    }
                }
                Overlay::Text {
                    text,
                    u0,
                    v0,
                    cell,
                    color,
                } => {
                    let (du, dv) = (u - u0, v - v0);
                    if du >= 0.0
                        && dv >= 0.0
                        && dv < cell * (7.0 / 6.0)
                        && du < cell * text.len() as f64
                        && font::is_ink(text, du, dv, *cell)
                    {
                        return *color;
                    }
                }
            }
        }
        self.base.eval(u, v)
    }
}

/// A circular orbit about the rig's axis, for moving scenes.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Orbit {
    /// Radius of the circle (mm).
    pub radius_mm: f64,
    /// Height of the circle above O (mm).
    pub height_mm: f64,
    /// Time for one turn (s).
    pub period_s: f64,
    /// Azimuth at t = 0 (degrees).
    #[serde(default)]
    pub phase_deg: f64,
}

impl Orbit {
    /// Position on the orbit at time `t`.
    pub fn position(&self, t: f64) -> Point3<f64> {
        let a = self.phase_deg.to_radians() + std::f64::consts::TAU * t / self.period_s;
        Point3::new(
            self.radius_mm * a.cos(),
            self.radius_mm * a.sin(),
            self.height_mm,
        )
    }
}

/// Geometry of a scene object.
#[derive(Clone, Debug)]
pub enum Shape {
    /// A rectangle: `origin` is its top-left corner seen from the front, `u` points
    /// right and `v` down (unit vectors), `size` its extent along them (mm). The front
    /// faces `v × u`.
    Rect {
        /// Top-left corner.
        origin: Point3<f64>,
        /// Right.
        u: Vector3<f64>,
        /// Down.
        v: Vector3<f64>,
        /// Extent along u and v (mm).
        size: [f64; 2],
    },
    /// An axis-aligned box.
    Cuboid {
        /// Minimum corner.
        min: Point3<f64>,
        /// Maximum corner.
        max: Point3<f64>,
    },
    /// A sphere.
    Sphere {
        /// Centre.
        center: Point3<f64>,
        /// Radius (mm).
        radius: f64,
    },
}

/// One object: a shape with a texture, optionally orbiting.
#[derive(Clone, Debug)]
pub struct Object {
    /// Name, for error messages.
    pub name: String,
    /// Where it is (at t = 0 for orbiting objects, which are then re-centred).
    pub shape: Shape,
    /// What it looks like.
    pub texture: Texture,
    /// Its motion, if any: the shape's centre follows the orbit.
    pub orbit: Option<Orbit>,
}

/// An equirectangular environment map (row 0 the zenith +Z; see
/// [`hemicam_core::image::equirect`]).
#[derive(Clone, Debug)]
pub struct Environment {
    /// Linear RGB radiance.
    pub image: Arc<Image<Rgb>>,
    /// Multiplier.
    pub intensity: f32,
}

impl Environment {
    /// Radiance from a direction.
    #[inline]
    pub fn radiance(&self, dir: &Vector3<f64>) -> Rgb {
        let (u, v) = equirect::uv_from_dir(dir);
        let img = &self.image;
        let c = img.sample_bilinear(
            u * img.width as f64 - 0.5,
            v * img.height as f64 - 0.5,
            true,
        );
        [
            c[0] * self.intensity,
            c[1] * self.intensity,
            c[2] * self.intensity,
        ]
    }
}

/// A scene of objects in the rig frame (mm) and an optional environment at infinity.
#[derive(Clone, Debug, Default)]
pub struct Scene {
    /// Objects, searched for the nearest hit.
    pub objects: Vec<Object>,
    /// Radiance at infinity where no object is hit.
    pub environment: Option<Environment>,
    /// Radiance where neither an object nor an environment is.
    pub background: Rgb,
}

impl Scene {
    /// The same radiance from every direction: a flat field (a light box, an overcast
    /// sky), as photometric calibration takes it.
    pub fn uniform(radiance: f32) -> Scene {
        Scene {
            background: [radiance; 3],
            ..Scene::default()
        }
    }

    /// A scene that is only an environment map (linear RGB, row 0 the zenith).
    pub fn from_environment(image: Image<Rgb>) -> Scene {
        Scene {
            objects: Vec::new(),
            environment: Some(Environment {
                image: Arc::new(image),
                intensity: 1.0,
            }),
            background: [0.0; 3],
        }
    }

    /// True when some object moves.
    pub fn is_animated(&self) -> bool {
        self.objects.iter().any(|o| o.orbit.is_some())
    }

    /// The scene at time `t` (s): orbiting objects moved along their orbits.
    pub fn at_time(&self, t: f64) -> Scene {
        let mut s = self.clone();
        for o in &mut s.objects {
            if let Some(orbit) = o.orbit {
                let p = orbit.position(t);
                o.shape = match &o.shape {
                    Shape::Sphere { radius, .. } => Shape::Sphere {
                        center: p,
                        radius: *radius,
                    },
                    Shape::Cuboid { min, max } => {
                        let half = (max - min) * 0.5;
                        Shape::Cuboid {
                            min: p - half,
                            max: p + half,
                        }
                    }
                    Shape::Rect { u, v, size, .. } => Shape::Rect {
                        origin: p - u * (0.5 * size[0]) - v * (0.5 * size[1]),
                        u: *u,
                        v: *v,
                        size: *size,
                    },
                };
            }
        }
        s
    }

    /// Radiance seen along a ray. Prepares the scene on every call: for one-off
    /// queries; renderers call [`Scene::prepare`] once and query the result.
    pub fn radiance(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Rgb {
        self.prepare().radiance(o, d)
    }
}

/// A scene flattened for fast ray queries: shapes grouped by type with their planes
/// precomputed. Build it once per render with [`Scene::prepare`].
#[derive(Clone, Debug)]
pub struct PreparedScene<'a> {
    scene: &'a Scene,
    axis_rects: Vec<AxisRect>,
    rects: Vec<PreparedRect>,
    boxes: Vec<(Point3<f64>, Point3<f64>, usize)>,
    spheres: Vec<(Point3<f64>, f64, usize)>,
}

/// A rectangle whose normal and edges lie along the axes: tested with the ray's
/// reciprocal direction, no dot products and no division.
#[derive(Clone, Copy, Debug)]
struct AxisRect {
    axis: usize,
    plane: f64,
    /// Axis and sign of u, and of v.
    u_axis: usize,
    u_sign: f64,
    v_axis: usize,
    v_sign: f64,
    origin: Point3<f64>,
    size: [f64; 2],
    object: usize,
}

fn axis_of(v: &Vector3<f64>) -> Option<(usize, f64)> {
    (0..3).find_map(|k| {
        let others_zero = (0..3).filter(|&j| j != k).all(|j| v[j] == 0.0);
        (others_zero && v[k].abs() == 1.0).then_some((k, v[k]))
    })
}

#[derive(Clone, Copy, Debug)]
struct PreparedRect {
    origin: Point3<f64>,
    u: Vector3<f64>,
    v: Vector3<f64>,
    n: Vector3<f64>,
    offset: f64,
    size: [f64; 2],
    object: usize,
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

/// The controlled-illumination scenes of calibration (paper §3, §5).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Illumination {
    /// A uniform light panel seen only via the camera's own mirror face (for the centre
    /// camera: only through the top opening); everything else dark (paper Fig. 12a).
    MirrorLight {
        /// Radiance of the panel.
        level: f32,
    },
    /// Light that reaches the sensor only via the camera's own mirror face (the centre
    /// camera: through the opening): the α map's numerator.
    AlphaMirror {
        /// Radiance.
        level: f32,
    },
    /// Light that reaches the sensor only not via it: the (1 − α) image.
    AlphaDirect {
        /// Radiance.
        level: f32,
    },
}

/// Everything the simulator can render.
#[derive(Clone, Debug)]
pub enum World {
    /// An ordinary scene: objects and an environment.
    Scene(Scene),
    /// A calibration illumination.
    Calibration(Illumination),
}

fn rgb(r: f32, g: f32, b: f32) -> Rgb {
    [r, g, b]
}

/// A rectangle from its centre, with `right` and `down` directions and a size.
fn rect(center: Point3<f64>, right: Vector3<f64>, down: Vector3<f64>, w: f64, h: f64) -> Shape {
    Shape::Rect {
        origin: center - right * (0.5 * w) - down * (0.5 * h),
        u: right,
        v: down,
        size: [w, h],
    }
}

/// The moving sphere of `builtin:lobby` sequences.
pub const LOBBY_ORBIT: Orbit = Orbit {
    radius_mm: 1800.0,
    height_mm: 900.0,
    period_s: 4.0,
    phase_deg: 15.0,
};

/// `builtin:lobby`: a room around a camera that looks up at the ceiling from 1.2 m
/// above the floor. High-contrast stripes and checkers on the ceiling, lettering and
/// numbered panels on the walls (readable, asymmetric: mirroring shows at once),
/// pillars at 1.5 m and 2.5 m (one straddling a seam) and boxes at other depths, so
/// seams, parallax and mixing show; one sphere orbits the camera.
pub fn lobby() -> Scene {
    let white = rgb(0.85, 0.85, 0.82);
    let black = rgb(0.02, 0.02, 0.025);
    let (x0, x1, y0, y1, z0, z1) = (-4000.0, 4000.0, -3000.0, 3000.0, -1200.0, 2300.0);
    let mut objects = Vec::new();
    let ex = Vector3::x();
    let ey = Vector3::y();
    let ez = Vector3::z();
    // Ceiling, seen from below with the head toward +X: right is +Y, down is −X (the
    // centre camera's image x = X, y = Y shows it rotated, but not mirrored).
    let ceiling_tex = Texture {
        base: Pattern::Stripes {
            period: 300.0,
            a: white,
            b: black,
            vertical: true,
        },
        overlays: vec![
            Overlay::Panel {
                u0: 2400.0,
                v0: 3400.0,
                u1: 3600.0,
                v1: 4600.0,
                pattern: Pattern::Checker {
                    size: 150.0,
                    a: rgb(0.9, 0.9, 0.9),
                    b: rgb(0.05, 0.1, 0.45),
                },
            },
            Overlay::Panel {
                u0: 3250.0,
                v0: 4200.0,
                u1: 3450.0,
                v1: 4400.0,
                pattern: Pattern::Solid(rgb(0.8, 0.1, 0.05)),
            },
            Overlay::Text {
                text: "HEM".into(),
                u0: 2590.0,
                v0: 3500.0,
                cell: 300.0,
                color: rgb(0.95, 0.75, 0.05),
            },
        ],
    };
    objects.push(Object {
        name: "ceiling".into(),
        shape: Shape::Rect {
            origin: Point3::new(x1, y0, z1),
            u: ey,
            v: -ex,
            size: [y1 - y0, x1 - x0],
        },
        texture: ceiling_tex,
        orbit: None,
    });
    objects.push(Object {
        name: "floor".into(),
        shape: Shape::Rect {
            origin: Point3::new(x0, y1, z0),
            u: -ey,
            v: ex,
            size: [y1 - y0, x1 - x0],
        },
        texture: Texture::plain(Pattern::Checker {
            size: 500.0,
            a: rgb(0.5, 0.45, 0.4),
            b: rgb(0.15, 0.12, 0.1),
        }),
        orbit: None,
    });
    // Four walls, seen from inside; down = −Z. Each has its own base and a name.
    let walls = [
        (
            "NORTH",
            Point3::new(x1, 0.0, 0.5 * (z0 + z1)),
            -ey,
            y1 - y0,
            rgb(0.75, 0.2, 0.15),
            rgb(0.9, 0.85, 0.7),
        ),
        (
            "SOUTH",
            Point3::new(x0, 0.0, 0.5 * (z0 + z1)),
            ey,
            y1 - y0,
            rgb(0.1, 0.35, 0.7),
            rgb(0.85, 0.88, 0.9),
        ),
        (
            "WEST",
            Point3::new(0.0, y1, 0.5 * (z0 + z1)),
            ex,
            x1 - x0,
            rgb(0.15, 0.55, 0.2),
            rgb(0.9, 0.9, 0.8),
        ),
        (
            "EAST",
            Point3::new(0.0, y0, 0.5 * (z0 + z1)),
            -ex,
            x1 - x0,
            rgb(0.55, 0.3, 0.65),
            rgb(0.92, 0.9, 0.85),
        ),
    ];
    for (i, (name, center, right, width, ink, paper)) in walls.into_iter().enumerate() {
        let h = z1 - z0;
        // The camera sees the walls from about 1.1 m above it to the ceiling, i.e. the
        // top 1.2 m of each wall (v = 0 at the ceiling).
        let mut overlays = vec![Overlay::Panel {
            u0: 0.0,
            v0: 0.0,
            u1: width,
            v1: 1300.0,
            pattern: Pattern::Solid(paper),
        }];
        let cell = 260.0;
        let text_w = name.len() as f64 * cell;
        overlays.push(Overlay::Text {
            text: name.into(),
            u0: 0.5 * width - 0.5 * text_w - 900.0,
            v0: 250.0,
            cell,
            color: ink,
        });
        // Numbered panels, checkers and stripes along the wall.
        for j in 0..6 {
            let u0 = 250.0 + j as f64 * (width - 500.0) / 6.0;
            let label = format!("{}{}", i + 1, j + 1);
            overlays.push(Overlay::Panel {
                u0,
                v0: 700.0,
                u1: u0 + 420.0,
                v1: 1150.0,
                pattern: if j % 2 == 0 {
                    Pattern::Checker {
                        size: 70.0,
                        a: black,
                        b: white,
                    }
                } else {
                    Pattern::Stripes {
                        period: 60.0,
                        a: ink,
                        b: white,
                        vertical: j % 4 == 1,
                    }
                },
            });
            overlays.push(Overlay::Text {
                text: label,
                u0: u0 + 440.0,
                v0: 760.0,
                cell: 150.0,
                color: black,
            });
        }
        overlays.push(Overlay::Text {
            text: "HEMICAM".into(),
            u0: 0.5 * width + 700.0,
            v0: 330.0,
            cell: 150.0,
            color: black,
        });
        objects.push(Object {
            name: format!("{} wall", name.to_lowercase()),
            shape: rect(center, right, -ez, width, h),
            texture: Texture {
                base: Pattern::Stripes {
                    period: 400.0,
                    a: rgb(0.35, 0.33, 0.3),
                    b: rgb(0.25, 0.24, 0.22),
                    vertical: true,
                },
                overlays,
            },
            orbit: None,
        });
    }
    // Pillars: one at 1.5 m straddling the seam at 30° azimuth, one at 2.5 m at 150°.
    let pillar = |name: &str, az_deg: f64, dist: f64, half: f64, a: Rgb, b: Rgb| {
        let az = az_deg.to_radians();
        let c = Point3::new(dist * az.cos(), dist * az.sin(), 0.0);
        Object {
            name: name.into(),
            shape: Shape::Cuboid {
                min: Point3::new(c.x - half, c.y - half, z0),
                max: Point3::new(c.x + half, c.y + half, z1),
            },
            texture: Texture::plain(Pattern::Stripes {
                period: 120.0,
                a,
                b,
                vertical: false,
            }),
            orbit: None,
        }
    };
    objects.push(pillar(
        "near pillar",
        30.0,
        1500.0,
        150.0,
        rgb(0.9, 0.8, 0.1),
        rgb(0.1, 0.1, 0.1),
    ));
    objects.push(pillar(
        "far pillar",
        150.0,
        2500.0,
        200.0,
        rgb(0.1, 0.6, 0.8),
        rgb(0.9, 0.9, 0.9),
    ));
    objects.push(Object {
        name: "hanging box".into(),
        shape: Shape::Cuboid {
            min: Point3::new(600.0, -900.0, 1200.0),
            max: Point3::new(1000.0, -500.0, 1600.0),
        },
        texture: Texture::plain(Pattern::Checker {
            size: 100.0,
            a: rgb(0.9, 0.3, 0.1),
            b: rgb(0.95, 0.95, 0.9),
        }),
        orbit: None,
    });
    objects.push(Object {
        name: "shelf box".into(),
        shape: Shape::Cuboid {
            min: Point3::new(-1400.0, -2100.0, 600.0),
            max: Point3::new(-700.0, -1700.0, 1100.0),
        },
        texture: Texture::plain(Pattern::Checker {
            size: 90.0,
            a: rgb(0.2, 0.7, 0.3),
            b: rgb(0.05, 0.05, 0.05),
        }),
        orbit: None,
    });
    objects.push(Object {
        name: "orbiting sphere".into(),
        shape: Shape::Sphere {
            center: LOBBY_ORBIT.position(0.0),
            radius: 250.0,
        },
        texture: Texture::plain(Pattern::Checker {
            size: 120.0,
            a: rgb(0.95, 0.1, 0.5),
            b: rgb(0.95, 0.95, 0.2),
        }),
        orbit: Some(LOBBY_ORBIT),
    });
    Scene {
        objects,
        environment: None,
        background: rgb(0.0, 0.0, 0.0),
    }
}

// ---------------------------------------------------------------------------------
// Scene files.

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    #[serde(default)]
    environment: Option<EnvFile>,
    #[serde(default)]
    background: Option<[f32; 3]>,
    #[serde(default)]
    objects: Vec<ObjectFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct EnvFile {
    path: String,
    #[serde(default = "one")]
    intensity: f32,
}

fn one() -> f32 {
    1.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, tag = "type", rename_all = "lowercase")]
enum ObjectFile {
    Plane {
        #[serde(default)]
        name: Option<String>,
        center_mm: [f64; 3],
        normal: [f64; 3],
        #[serde(default)]
        up: Option<[f64; 3]>,
        size_mm: [f64; 2],
        texture: TextureFile,
        #[serde(default)]
        orbit: Option<Orbit>,
    },
    Box {
        #[serde(default)]
        name: Option<String>,
        min_mm: [f64; 3],
        max_mm: [f64; 3],
        texture: TextureFile,
        #[serde(default)]
        orbit: Option<Orbit>,
    },
    Sphere {
        #[serde(default)]
        name: Option<String>,
        center_mm: [f64; 3],
        radius_mm: f64,
        texture: TextureFile,
        #[serde(default)]
        orbit: Option<Orbit>,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, tag = "pattern", rename_all = "lowercase")]
enum TextureFile {
    Solid {
        color: [f32; 3],
    },
    Checker {
        size_mm: f64,
        colors: [[f32; 3]; 2],
    },
    Stripes {
        period_mm: f64,
        colors: [[f32; 3]; 2],
        #[serde(default)]
        vertical: bool,
    },
    Image {
        path: String,
        width_mm: f64,
        height_mm: f64,
    },
}

/// Parses a TOML scene file. `load_image(path)` loads the environment map and image
/// textures it names (relative paths are the caller's to resolve).
pub fn scene_from_toml(
    text: &str,
    mut load_image: impl FnMut(&str) -> Result<Image<Rgb>, String>,
) -> Result<Scene, SimError> {
    let file: SceneFile = toml::from_str(text).map_err(|e| {
        let line = e
            .span()
            .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1);
        SimError::Scene(format!(
            "{}{}",
            line.map(|l| format!("line {l}: ")).unwrap_or_default(),
            e.message().trim()
        ))
    })?;
    let bad = |what: String| SimError::Scene(what);
    let finite3 = |field: &str, v: [f64; 3]| -> Result<Vector3<f64>, SimError> {
        if v.iter().all(|x| x.is_finite()) {
            Ok(Vector3::new(v[0], v[1], v[2]))
        } else {
            Err(bad(format!("{field}: must be finite numbers")))
        }
    };
    let mut texture = |field: &str, t: TextureFile| -> Result<Texture, SimError> {
        let color = |c: [f32; 3]| -> Result<Rgb, SimError> {
            if c.iter().all(|x| x.is_finite() && *x >= 0.0) {
                Ok(c)
            } else {
                Err(bad(format!(
                    "{field}: colours must be finite and non-negative"
                )))
            }
        };
        let positive = |name: &str, v: f64| -> Result<f64, SimError> {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(bad(format!("{field}.{name}: must be positive, got {v}")))
            }
        };
        Ok(Texture::plain(match t {
            TextureFile::Solid { color: c } => Pattern::Solid(color(c)?),
            TextureFile::Checker { size_mm, colors } => Pattern::Checker {
                size: positive("size_mm", size_mm)?,
                a: color(colors[0])?,
                b: color(colors[1])?,
            },
            TextureFile::Stripes {
                period_mm,
                colors,
                vertical,
            } => Pattern::Stripes {
                period: positive("period_mm", period_mm)?,
                a: color(colors[0])?,
                b: color(colors[1])?,
                vertical,
            },
            TextureFile::Image {
                path,
                width_mm,
                height_mm,
            } => Pattern::Image {
                image: Arc::new(load_image(&path).map_err(|e| bad(format!("{field}.path: {e}")))?),
                width: positive("width_mm", width_mm)?,
                height: positive("height_mm", height_mm)?,
            },
        }))
    };
    let mut objects = Vec::new();
    for (i, o) in file.objects.into_iter().enumerate() {
        let field = format!("objects[{i}]");
        let obj = match o {
            ObjectFile::Plane {
                name,
                center_mm,
                normal,
                up,
                size_mm,
                texture: t,
                orbit,
            } => {
                let c = finite3(&format!("{field}.center_mm"), center_mm)?;
                let n = finite3(&format!("{field}.normal"), normal)?;
                if n.norm() < 1e-9 {
                    return Err(bad(format!("{field}.normal: must not be zero")));
                }
                let n = n.normalize();
                let up = match up {
                    Some(u) => finite3(&format!("{field}.up"), u)?,
                    None if n.z.abs() < 0.9 => Vector3::z(),
                    None => Vector3::x(),
                };
                let right = up.cross(&n);
                if right.norm() < 1e-9 {
                    return Err(bad(format!(
                        "{field}.up: must not be parallel to the normal"
                    )));
                }
                let right = right.normalize();
                let down = right.cross(&n).normalize();
                if !(size_mm.iter().all(|s| s.is_finite() && *s > 0.0)) {
                    return Err(bad(format!("{field}.size_mm: must be positive")));
                }
                Object {
                    name: name.unwrap_or_else(|| field.clone()),
                    shape: rect(Point3::from(c), right, down, size_mm[0], size_mm[1]),
                    texture: texture(&format!("{field}.texture"), t)?,
                    orbit,
                }
            }
            ObjectFile::Box {
                name,
                min_mm,
                max_mm,
                texture: t,
                orbit,
            } => {
                let a = finite3(&format!("{field}.min_mm"), min_mm)?;
                let b = finite3(&format!("{field}.max_mm"), max_mm)?;
                if (0..3).any(|k| b[k] <= a[k]) {
                    return Err(bad(format!(
                        "{field}.max_mm: must exceed min_mm on every axis"
                    )));
                }
                Object {
                    name: name.unwrap_or_else(|| field.clone()),
                    shape: Shape::Cuboid {
                        min: Point3::from(a),
                        max: Point3::from(b),
                    },
                    texture: texture(&format!("{field}.texture"), t)?,
                    orbit,
                }
            }
            ObjectFile::Sphere {
                name,
                center_mm,
                radius_mm,
                texture: t,
                orbit,
            } => {
                let c = finite3(&format!("{field}.center_mm"), center_mm)?;
                if !(radius_mm.is_finite() && radius_mm > 0.0) {
                    return Err(bad(format!("{field}.radius_mm: must be positive")));
                }
                Object {
                    name: name.unwrap_or_else(|| field.clone()),
                    shape: Shape::Sphere {
                        center: Point3::from(c),
                        radius: radius_mm,
                    },
                    texture: texture(&format!("{field}.texture"), t)?,
                    orbit,
                }
            }
        };
        if let Some(orbit) = &obj.orbit {
            if !(orbit.period_s.is_finite()
                && orbit.period_s > 0.0
                && orbit.radius_mm.is_finite()
                && orbit.height_mm.is_finite())
            {
                return Err(bad(format!(
                    "{field}.orbit: needs a positive period_s and finite radius_mm, height_mm"
                )));
            }
        }
        objects.push(obj);
    }
    let environment = match file.environment {
        Some(env) => Some(Environment {
            image: Arc::new(
                load_image(&env.path).map_err(|e| bad(format!("environment.path: {e}")))?,
            ),
            intensity: env.intensity,
        }),
        None => None,
    };
    Ok(Scene {
        objects,
        environment,
        background: file.background.unwrap_or([0.0; 3]),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rect_and_box_hits_have_their_texture() {
        let s = Scene {
            objects: vec![Object {
                name: "wall".into(),
                shape: rect(
                    Point3::new(0.0, 0.0, 1000.0),
                    Vector3::x(),
                    Vector3::y(),
                    400.0,
                    400.0,
                ),
                texture: Texture::plain(Pattern::Checker {
                    size: 100.0,
                    a: [1.0; 3],
                    b: [0.0; 3],
                }),
                orbit: None,
            }],
            environment: None,
            background: [0.5; 3],
        };
        let o = Point3::origin();
        // The rect's top-left corner is at (−200, −200): (−150, −150) is in the first square.
        let c = s.radiance(&o, &Vector3::new(-150.0, -150.0, 1000.0));
        assert_eq!(c, [1.0; 3]);
        let c = s.radiance(&o, &Vector3::new(-50.0, -150.0, 1000.0));
        assert_eq!(c, [0.0; 3]);
        assert_eq!(s.radiance(&o, &Vector3::new(0.0, 0.0, -1.0)), [0.5; 3]);
    }

    #[test]
    fn scene_files_parse_and_refuse_bad_fields() {
        let ok = r#"
            [[objects]]
            type = "sphere"
            center_mm = [0, 0, 2000]
            radius_mm = 300
            texture = { pattern = "solid", color = [1, 0, 0] }
            orbit = { radius_mm = 1000, height_mm = 500, period_s = 2 }
        "#;
        let s = scene_from_toml(ok, |_| Err("no images".into())).unwrap();
        assert!(s.is_animated());
        let e = scene_from_toml(&ok.replace("radius_mm = 300", "radius_mm = -3"), |_| {
            Err("".into())
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("objects[0].radius_mm"), "{e}");
        let e = scene_from_toml(&ok.replace("center_mm", "centre_mm"), |_| Err("".into()))
            .unwrap_err()
            .to_string();
        assert!(e.contains("centre_mm"), "{e}");
    }
}
