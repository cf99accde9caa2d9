//! Rigid transforms and planes.
//!
//! Transforms are named `a_from_b`: `p_a = a_from_b * p_b`, and they compose left to
//! right, `world_from_cam = world_from_rig * rig_from_cam`.

use nalgebra::{Matrix3, Point3, Rotation3, Vector3};

/// A rigid transform `a_from_b`: `p_a = rotation · p_b + translation` (millimetres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation part. Its columns are b's axes expressed in a.
    pub rotation: Rotation3<f64>,
    /// Translation part: b's origin expressed in a (mm).
    pub translation: Vector3<f64>,
}

impl Pose {
    /// The identity transform.
    pub fn identity() -> Self {
        Pose {
            rotation: Rotation3::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// From b's axes expressed in a (the rotation's columns) and b's origin in a.
    pub fn from_axes(
        x: Vector3<f64>,
        y: Vector3<f64>,
        z: Vector3<f64>,
        origin: Vector3<f64>,
    ) -> Self {
        Pose {
            rotation: Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z])),
            translation: origin,
        }
    }

    /// Maps a point from b to a.
    pub fn transform_point(&self, p: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.rotation * p.coords + self.translation)
    }

    /// Maps a direction from b to a.
    pub fn transform_vector(&self, v: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * v
    }

    /// `b_from_a`.
    pub fn inverse(&self) -> Pose {
        let r = self.rotation.inverse();
        Pose {
            rotation: r,
            translation: -(r * self.translation),
        }
    }

    /// b's origin in a.
    pub fn origin(&self) -> Point3<f64> {
        Point3::from(self.translation)
    }

    /// b's i-th axis in a.
    pub fn axis(&self, i: usize) -> Vector3<f64> {
        self.rotation.matrix().column(i).into_owned()
    }
}

impl std::ops::Mul for Pose {
    type Output = Pose;
    /// `a_from_c = a_from_b * b_from_c`.
    fn mul(self, rhs: Pose) -> Pose {
        Pose {
            rotation: self.rotation * rhs.rotation,
            translation: self.rotation * rhs.translation + self.translation,
        }
    }
}

/// A plane `normal · x = offset` with a unit normal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    /// Unit normal (for a mirror face: pointing out of the prism).
    pub normal: Vector3<f64>,
    /// Signed distance of the plane from the origin along the normal (mm).
    pub offset: f64,
}

impl Plane {
    /// Signed distance of a point from the plane, positive on the normal's side.
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        self.normal.dot(&p.coords) - self.offset
    }

    /// Mirror image of a point.
    pub fn reflect_point(&self, p: &Point3<f64>) -> Point3<f64> {
        p - self.normal * (2.0 * self.signed_distance(p))
    }

    /// Mirror image of a direction.
    pub fn reflect_vector(&self, v: &Vector3<f64>) -> Vector3<f64> {
        v - self.normal * (2.0 * self.normal.dot(v))
    }

    /// Parameter t at which the ray `origin + t·dir` meets the plane, if it does.
    pub fn intersect(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<f64> {
        let denom = self.normal.dot(dir);
        (denom.abs() > 1e-15).then(|| -self.signed_distance(origin) / denom)
    }

    /// Reflects a camera pose in the plane. Reflection flips handedness, so the image x
    /// axis is flipped back: the reflected camera sees the left–right mirror image of
    /// what the original sees, and its frame stays right-handed (optics §3).
    pub fn reflect_camera(&self, a_from_cam: &Pose) -> Pose {
        let x = -self.reflect_vector(&a_from_cam.axis(0));
        let y = self.reflect_vector(&a_from_cam.axis(1));
        let z = self.reflect_vector(&a_from_cam.axis(2));
        let o = self.reflect_point(&a_from_cam.origin());
        Pose::from_axes(x, y, z, o.coords)
    }
}

/// Rotation angle between two rotations (radians).
pub fn rotation_angle_between(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
    (a.inverse() * b).angle()
}
