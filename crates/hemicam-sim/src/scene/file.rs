//! The TOML scene format (docs/scene-format.md).

use super::*;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct SceneFile {
    #[serde(default)]
    environment: Option<EnvFile>,
    #[serde(default)]
    background: Option<[f32; 3]>,
    #[serde(default)]
    objects: Vec<ObjectFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct EnvFile {
    path: String,
    #[serde(default = "one")]
    intensity: f32,
}

pub(super) fn one() -> f32 {
    1.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, tag = "type", rename_all = "lowercase")]
pub(super) enum ObjectFile {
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
pub(super) enum TextureFile {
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
    let non_negative = |field: &str, v: &[f32]| -> Result<(), SimError> {
        if v.iter().all(|x| x.is_finite() && *x >= 0.0) {
            Ok(())
        } else {
            Err(bad(format!(
                "{field}: must be finite and non-negative, got {v:?}"
            )))
        }
    };
    if let Some(b) = &file.background {
        non_negative("background", b)?;
    }
    if let Some(env) = &file.environment {
        non_negative("environment.intensity", &[env.intensity])?;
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
