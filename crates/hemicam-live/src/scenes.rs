//! The scenes a name resolves to: the built-ins, an environment map, a scene file.

use std::path::Path;

use anyhow::{bail, Context, Result};
use hemicam_sim::scene::{self, Illumination, Scene};
use hemicam_sim::World;

/// The radiance of `builtin:uniform` (the default flat-field level of `calibrate
/// photometric`).
pub const UNIFORM_RADIANCE: f64 = 0.5;

/// The built-in scenes, as `--scene` names them.
pub const BUILTINS: [&str; 6] = [
    "builtin:lobby",
    "builtin:mirror-light",
    "builtin:alpha-mirror",
    "builtin:alpha-direct",
    "builtin:uniform",
    "builtin:checkerboard",
];

/// What a scene name resolves to.
pub enum SceneSpec {
    /// Something to ray-trace: a scene, or a calibration illumination.
    World(World),
    /// The checkerboard set-up of intrinsic calibration (rendered per board pose).
    Checkerboard,
}

/// Resolves a scene name: a built-in (`builtin:lobby` …), an environment map (EXR,
/// HDR, PNG or JPEG, equirectangular) or a scene file (`.toml`, its textures relative
/// to it).
pub fn load(spec: &str) -> Result<SceneSpec> {
    let level = 1.0;
    let world = |w| Ok(SceneSpec::World(w));
    match spec {
        "builtin:lobby" => world(World::Scene(scene::lobby())),
        "builtin:mirror-light" => {
            world(World::Calibration(Illumination::MirrorLight { level: 0.9 }))
        }
        "builtin:alpha-mirror" => world(World::Calibration(Illumination::AlphaMirror { level })),
        "builtin:alpha-direct" => world(World::Calibration(Illumination::AlphaDirect { level })),
        "builtin:uniform" => world(World::Scene(Scene::uniform(UNIFORM_RADIANCE as f32))),
        "builtin:checkerboard" => Ok(SceneSpec::Checkerboard),
        s if s.starts_with("builtin:") => {
            bail!(
                "--scene {s}: unknown built-in scene ({})",
                BUILTINS.join(", ")
            )
        }
        path => {
            let p = Path::new(path);
            if !p.exists() {
                bail!("{path}: scene file not found");
            }
            let ext = hemicam_io::extension_lowercase(p);
            if ext == "toml" {
                let text = std::fs::read_to_string(p).with_context(|| path.to_string())?;
                let base = p.parent().unwrap_or(Path::new(".")).to_path_buf();
                let scene = scene::scene_from_toml(&text, |rel| {
                    hemicam_io::images::read_linear(&base.join(rel)).map_err(|e| e.to_string())
                })
                .with_context(|| path.to_string())?;
                world(World::Scene(scene))
            } else {
                let image = hemicam_io::images::read_linear(p)?;
                world(World::Scene(Scene::from_environment(image)))
            }
        }
    }
}
