//! `builtin:lobby`: the procedural room the demo and the live simulator show.

use super::*;

pub(super) fn rgb(r: f32, g: f32, b: f32) -> Rgb {
    [r, g, b]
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
