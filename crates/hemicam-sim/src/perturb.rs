//! Misplaced cameras: each camera's pose disturbed by a seeded random rotation (about
//! its optical centre) and translation, uniformly up to given bounds, so calibration
//! can be tested against a known answer.

use hemicam_core::rig::Rig;
use nalgebra::{Rotation3, Unit};

use crate::rng::Rng;

/// Bounds of a perturbation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Perturbation {
    /// Largest rotation angle (degrees).
    pub rot_deg: f64,
    /// Largest displacement (mm).
    pub mm: f64,
    /// Seed.
    pub seed: u64,
}

/// The rig with every camera moved: a rotation of angle uniform in [0, rot] about a
/// uniformly random axis through its optical centre, then a displacement of length
/// uniform in [0, mm] in a uniformly random direction.
pub fn perturb(rig: &Rig, p: &Perturbation) -> Rig {
    let mut out = rig.clone();
    for (i, cam) in out.cameras.iter_mut().enumerate() {
        let mut rng = Rng::new(p.seed, 0x0070_6572_7475_7262, i as u64);
        let axis = Unit::new_normalize(rng.unit_vector());
        let angle = rng.range(0.0, p.rot_deg).to_radians();
        let delta = Rotation3::from_axis_angle(&axis, angle);
        let dir = rng.unit_vector();
        let len = rng.range(0.0, p.mm);
        let pose = &mut cam.rig_from_cam;
        pose.rotation = delta * pose.rotation;
        pose.translation += dir * len;
    }
    out.name = format!(
        "{} (perturbed: ≤ {}°, ≤ {} mm, seed {})",
        rig.name, p.rot_deg, p.mm, p.seed
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use hemicam_core::geometry::rotation_angle_between;
    use hemicam_core::RigSpec;

    #[test]
    fn perturbations_stay_within_bounds_and_depend_on_the_seed() {
        let rig = RigSpec::prototype().build().unwrap();
        let p = Perturbation {
            rot_deg: 1.0,
            mm: 2.0,
            seed: 7,
        };
        let a = perturb(&rig, &p);
        let b = perturb(&rig, &Perturbation { seed: 8, ..p });
        assert_ne!(a, b);
        assert_eq!(a, perturb(&rig, &p));
        for (c0, c1) in rig.cameras.iter().zip(&a.cameras) {
            let ang = rotation_angle_between(&c0.rig_from_cam.rotation, &c1.rig_from_cam.rotation)
                .to_degrees();
            let d = (c0.rig_from_cam.translation - c1.rig_from_cam.translation).norm();
            assert!(ang <= 1.0 + 1e-9 && d <= 2.0 + 1e-9);
            assert!(ang > 0.0 && d > 0.0);
        }
        a.validate().unwrap();
    }
}
