//! Property tests of the rig geometry on random valid designs (optics §3).

use hemicam_core::rig::{CameraRole, RigDesign, RigSpec};
use hemicam_core::{design, rig_file};
use nalgebra::{Point3, Vector3};
use proptest::prelude::*;

/// A random valid design: N faces, a tilt, a side FOV, contiguity (eq. 1) giving the
/// centre FOV, and a slope inside eq. (2)'s interval.
fn any_spec() -> impl Strategy<Value = RigSpec> {
    (
        4u32..=8,
        5.0f64..60.0,
        20.0f64..60.0,
        0.05f64..0.95,
        20.0f64..60.0,
        0.0f64..1.0,
    )
        .prop_filter_map(
            "infeasible",
            |(faces, tilt, side, slope_frac, apothem, transition)| {
                let centre = 180.0 - 2.0 * (tilt + 0.5 * side);
                if !(10.0..170.0).contains(&centre) {
                    return None;
                }
                let (lo, hi) = design::slope_interval(tilt.to_radians(), side.to_radians());
                let (lo, hi) = (lo.to_degrees().max(60.0), hi.to_degrees().min(120.0));
                if lo >= hi {
                    return None;
                }
                let mut spec = RigSpec::for_design(RigDesign {
                    faces,
                    tilt_deg: tilt,
                    side_vfov_deg: side,
                    centre_vfov_deg: centre,
                });
                spec.slope_deg = lo + slope_frac * (hi - lo);
                spec.apothem_mm = apothem;
                spec.transition_mm = transition;
                spec.wall_mm = 1.0;
                spec.build()
                    .ok()
                    .filter(|rig| rig.prism.mirror_bottom_mm < rig.prism.mirror_top_mm)
                    .map(|_| spec)
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn side_camera_sits_at_the_reflection_of_o(spec in any_spec()) {
        let rig = spec.build().unwrap();
        for k in 0..rig.faces() {
            let plane = rig.prism.face_plane(k);
            let want = plane.reflect_point(&Point3::origin());
            let got = rig.cameras[k as usize + 1].rig_from_cam.origin();
            prop_assert!((got - want).norm() < 1e-9, "face {k}: {got} vs {want}");
        }
    }

    #[test]
    fn reflected_axis_is_the_virtual_axis(spec in any_spec()) {
        let rig = spec.build().unwrap();
        for i in 1..rig.cameras.len() {
            let plane = rig.prism.face_plane(i as u32 - 1);
            let axis = rig.cameras[i].rig_from_cam.axis(2);
            let virt = rig.ideal_virtual_pose(i);
            let t = rig.design.tilt();
            // The virtual axis looks at azimuth k·Φ and elevation θ.
            prop_assert!((virt.axis(2).z - t.sin()).abs() < 1e-12);
            prop_assert!((plane.reflect_vector(&axis) - virt.axis(2)).norm() < 1e-12);
            // And the physical frame stays right-handed.
            prop_assert!((rig.cameras[i].rig_from_cam.rotation.matrix().determinant() - 1.0).abs() < 1e-12);
            prop_assert!(rig.virtual_pose(i).origin().coords.norm() < 1e-9);
        }
    }

    #[test]
    fn reflecting_twice_is_the_identity(spec in any_spec(), x in -100.0f64..100.0, y in -100.0f64..100.0, z in -100.0f64..100.0) {
        let rig = spec.build().unwrap();
        let p = Point3::new(x, y, z);
        let v = Vector3::new(y, z, x);
        for k in 0..rig.faces() {
            let plane = rig.prism.face_plane(k);
            prop_assert!((plane.reflect_point(&plane.reflect_point(&p)) - p).norm() < 1e-9);
            prop_assert!((plane.reflect_vector(&plane.reflect_vector(&v)) - v).norm() < 1e-9);
            let pose = rig.cameras[k as usize + 1].rig_from_cam;
            let twice = plane.reflect_camera(&plane.reflect_camera(&pose));
            prop_assert!((twice.rotation.matrix() - pose.rotation.matrix()).abs().max() < 1e-12);
            prop_assert!((twice.translation - pose.translation).norm() < 1e-9);
        }
    }

    #[test]
    fn side_cells_tile_the_azimuth(spec in any_spec(), az_frac in 0.0f64..1.0) {
        let rig = spec.build().unwrap();
        let p = &rig.prism;
        // A ray from O between the bottom and top edges, at any azimuth, meets exactly one
        // face inside its polygon's side edges.
        let elev = (rig.design.tilt_deg).to_radians();
        let az = az_frac * std::f64::consts::TAU;
        let dir = Vector3::new(elev.cos() * az.cos(), elev.cos() * az.sin(), elev.sin());
        let mut hits = 0;
        for k in 0..p.faces {
            let plane = p.face_plane(k);
            let Some(t) = plane.intersect(&Point3::origin(), &dir) else { continue };
            if t <= 0.0 { continue; }
            let hit = Point3::from(dir * t);
            let quad = p.face_polygon(k);
            // Inside the side edges: on the inner side of the two vertical planes through
            // the axis and the face's corners.
            let inside = |a: &Point3<f64>, b: &Point3<f64>| {
                let n = Vector3::z().cross(&a.coords);
                let side_b = n.dot(&b.coords);
                n.dot(&hit.coords) * side_b >= -1e-9
            };
            let center = Point3::from((quad[0].coords + quad[1].coords) * 0.5);
            if inside(&quad[0], &center) && inside(&quad[1], &center) {
                hits += 1;
                prop_assert_eq!(k, p.sector_of(&dir));
            }
        }
        prop_assert_eq!(hits, 1);
        prop_assert_eq!(rig.cell_of(&dir), Some(CameraRole::Side {
            face: p.sector_of(&dir)
        }));
    }

    #[test]
    fn centre_fov_boundary_meets_the_top_edges(spec in any_spec()) {
        let rig = spec.build().unwrap();
        let half = 0.5 * rig.design.centre_vfov();
        for k in 0..rig.faces() {
            // The midpoint of face k's top edge is seen from O at 90° − φ_c/2 elevation.
            let q = rig.prism.face_polygon(k);
            let mid = (q[2].coords + q[3].coords) * 0.5;
            let elev = mid.z.atan2((mid.x * mid.x + mid.y * mid.y).sqrt());
            prop_assert!((elev - (std::f64::consts::FRAC_PI_2 - half)).abs() < 1e-9);
            // Directions just inside are the centre cell, just outside face k's cell.
            let d_in = mid.normalize() + Vector3::z() * 1e-6;
            let d_out = mid.normalize() - Vector3::z() * 1e-6;
            prop_assert_eq!(rig.cell_of(&d_in), Some(CameraRole::Centre));
            prop_assert_eq!(rig.cell_of(&d_out), Some(CameraRole::Side { face: k }));
        }
    }

    #[test]
    fn rig_files_round_trip(spec in any_spec()) {
        let rig = spec.build().unwrap();
        let text = rig_file::rig_to_toml(&rig);
        let back = rig_file::rig_from_toml(&text).unwrap();
        prop_assert_eq!(rig_file::rig_to_toml(&back), text);
    }
}
