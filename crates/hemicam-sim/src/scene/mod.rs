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

/// A rectangle from its centre, with `right` and `down` directions and a size.
fn rect(center: Point3<f64>, right: Vector3<f64>, down: Vector3<f64>, w: f64, h: f64) -> Shape {
    Shape::Rect {
        origin: center - right * (0.5 * w) - down * (0.5 * h),
        u: right,
        v: down,
        size: [w, h],
    }
}

mod file;
mod intersect;
mod lobby;

pub use file::scene_from_toml;
pub use intersect::PreparedScene;
pub use lobby::{lobby, LOBBY_ORBIT};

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
        // Non-finite and negative radiances are refused with the field named.
        for (extra, field) in [
            ("background = [nan, 0, 0]\n", "background"),
            ("background = [0, inf, 0]\n", "background"),
            ("background = [0, 0, -1]\n", "background"),
            (
                "[environment]\npath = \"x.hdr\"\nintensity = nan\n",
                "environment.intensity",
            ),
            (
                "[environment]\npath = \"x.hdr\"\nintensity = -1\n",
                "environment.intensity",
            ),
        ] {
            let e = scene_from_toml(&format!("{extra}{ok}"), |_| Err("no images".into()))
                .unwrap_err()
                .to_string();
            assert!(e.contains(field) && e.contains("finite"), "{extra}: {e}");
        }
    }
}
