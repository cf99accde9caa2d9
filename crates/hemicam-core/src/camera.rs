//! Pinhole camera with Brown–Conrady distortion, in OpenCV's conventions.
//!
//! The camera frame is OpenCV's: x right, y down, z forward. A pixel's centre has integer
//! coordinates and the image origin is the top-left pixel's centre, so the centre of a
//! 640 × 480 sensor is (319.5, 239.5). The distortion model and its coefficient order
//! (k1, k2, p1, p2, k3) are `cv::calibrateCamera`'s default five-term model, so
//! intrinsics move between hemicam and OpenCV unchanged.

use nalgebra::{Point2, Vector2, Vector3};

/// Brown–Conrady lens distortion coefficients, OpenCV's order.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Distortion {
    /// Radial r² coefficient.
    pub k1: f64,
    /// Radial r⁴ coefficient.
    pub k2: f64,
    /// Tangential coefficient.
    pub p1: f64,
    /// Tangential coefficient.
    pub p2: f64,
    /// Radial r⁶ coefficient.
    pub k3: f64,
}

impl Distortion {
    /// No distortion.
    pub const NONE: Distortion = Distortion {
        k1: 0.0,
        k2: 0.0,
        p1: 0.0,
        p2: 0.0,
        k3: 0.0,
    };

    /// The coefficients as `[k1, k2, p1, p2, k3]`.
    pub fn to_array(self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// From `[k1, k2, p1, p2, k3]`.
    pub fn from_array(a: [f64; 5]) -> Self {
        Distortion {
            k1: a[0],
            k2: a[1],
            p1: a[2],
            p2: a[3],
            k3: a[4],
        }
    }

    /// True when every coefficient is zero.
    pub fn is_none(&self) -> bool {
        self.to_array().iter().all(|&c| c == 0.0)
    }

    /// Distorts a point on the normalised image plane (z = 1).
    pub fn distort(&self, p: Vector2<f64>) -> Vector2<f64> {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        Vector2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// Inverts [`Distortion::distort`] by Newton's method, started at the distorted
    /// point. Returns `None` where it does not converge (far outside the valid region of
    /// a strongly distorting model).
    pub fn undistort(&self, d: Vector2<f64>) -> Option<Vector2<f64>> {
        if self.is_none() {
            return Some(d);
        }
        let mut p = d;
        for _ in 0..30 {
            let (x, y) = (p.x, p.y);
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            let d_radial = self.k1 + r2 * (2.0 * self.k2 + 3.0 * self.k3 * r2); // d radial / d r2
            let f = self.distort(p) - d;
            // Jacobian of distort.
            let j00 = radial + 2.0 * x * x * d_radial + 2.0 * self.p1 * y + 6.0 * self.p2 * x;
            let j01 = 2.0 * x * y * d_radial + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
            let j10 = 2.0 * x * y * d_radial + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
            let j11 = radial + 2.0 * y * y * d_radial + 6.0 * self.p1 * y + 2.0 * self.p2 * x;
            let det = j00 * j11 - j01 * j10;
            if det.abs() < 1e-12 || !det.is_finite() {
                return None;
            }
            let step = Vector2::new(
                (j11 * f.x - j01 * f.y) / det,
                (-j10 * f.x + j00 * f.y) / det,
            );
            p -= step;
            if step.norm_squared() < 1e-28 {
                break;
            }
        }
        let residual = (self.distort(p) - d).norm();
        (residual < 1e-9 && p.iter().all(|c| c.is_finite())).then_some(p)
    }
}

/// Intrinsic parameters of one camera: sensor size, pinhole matrix and distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length in pixels along x.
    pub fx: f64,
    /// Focal length in pixels along y.
    pub fy: f64,
    /// Principal point, x (pixels).
    pub cx: f64,
    /// Principal point, y (pixels).
    pub cy: f64,
    /// Lens distortion.
    pub dist: Distortion,
}

impl Intrinsics {
    /// An ideal camera with square pixels and the principal point at the image centre.
    pub fn centred(width: u32, height: u32, f: f64) -> Self {
        Intrinsics {
            width,
            height,
            fx: f,
            fy: f,
            cx: 0.5 * (width as f64 - 1.0),
            cy: 0.5 * (height as f64 - 1.0),
            dist: Distortion::NONE,
        }
    }

    /// Pixel of a normalised, undistorted image-plane point.
    pub fn pixel_from_normalized(&self, p: Vector2<f64>) -> Point2<f64> {
        let d = self.dist.distort(p);
        Point2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy)
    }

    /// Normalised, undistorted image-plane point of a pixel.
    pub fn normalized_from_pixel(&self, px: Point2<f64>) -> Option<Vector2<f64>> {
        let d = Vector2::new((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy);
        self.dist.undistort(d)
    }

    /// r² = x² + y² of pixel position (x, y) in undistorted normalised coordinates (the
    /// radius of vignetting models); where the distortion model has no inverse, of the
    /// distorted position.
    pub fn r2_at(&self, x: f64, y: f64) -> f64 {
        self.normalized_from_pixel(Point2::new(x, y))
            .unwrap_or_else(|| Vector2::new((x - self.cx) / self.fx, (y - self.cy) / self.fy))
            .norm_squared()
    }

    /// The largest r² ([`Intrinsics::r2_at`]) of the image's four corners.
    pub fn corner_r2(&self) -> f64 {
        let (w, h) = (self.width as f64 - 0.5, self.height as f64 - 0.5);
        [(-0.5, -0.5), (w, -0.5), (-0.5, h), (w, h)]
            .iter()
            .map(|&(x, y)| self.r2_at(x, y))
            .fold(0.0, f64::max)
    }

    /// Projects a point in the camera frame; `None` behind the camera.
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<Point2<f64>> {
        (p_cam.z > 0.0)
            .then(|| self.pixel_from_normalized(Vector2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z)))
    }

    /// The unit direction in the camera frame that a pixel sees.
    pub fn ray_from_pixel(&self, px: Point2<f64>) -> Option<Vector3<f64>> {
        self.normalized_from_pixel(px)
            .map(|n| Vector3::new(n.x, n.y, 1.0).normalize())
    }

    /// True when a pixel position lies on the sensor (pixel centres 0..w−1, 0..h−1, and
    /// half a pixel beyond).
    pub fn contains(&self, px: Point2<f64>) -> bool {
        px.x >= -0.5
            && px.y >= -0.5
            && px.x <= self.width as f64 - 0.5
            && px.y <= self.height as f64 - 0.5
    }

    /// Vertical field of view through the principal point, ignoring distortion (radians).
    pub fn vfov(&self) -> f64 {
        ((self.cy + 0.5) / self.fy).atan() + ((self.height as f64 - 0.5 - self.cy) / self.fy).atan()
    }

    /// Horizontal field of view through the principal point, ignoring distortion (radians).
    pub fn hfov(&self) -> f64 {
        ((self.cx + 0.5) / self.fx).atan() + ((self.width as f64 - 0.5 - self.cx) / self.fx).atan()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn opencv_like() -> Distortion {
        // The real board camera's coefficients from OpenCV (shared data README).
        Distortion {
            k1: -0.26512,
            k2: -0.04662,
            p1: 0.00183,
            p2: -0.00031,
            k3: 0.25218,
        }
    }

    proptest! {
        #[test]
        fn undistort_inverts_distort(x in -0.6f64..0.6, y in -0.45f64..0.45) {
            let d = opencv_like();
            let p = Vector2::new(x, y);
            let back = d.undistort(d.distort(p)).unwrap();
            prop_assert!((back - p).norm() < 1e-9);
        }

        #[test]
        fn project_unproject_round_trip(u in 0.0f64..639.0, v in 0.0f64..479.0) {
            let k = Intrinsics { dist: opencv_like(), ..Intrinsics::centred(640, 480, 536.0) };
            let ray = k.ray_from_pixel(Point2::new(u, v)).unwrap();
            let px = k.project(&(ray * 1234.5)).unwrap();
            prop_assert!((px - Point2::new(u, v)).norm() < 1e-6);
        }
    }

    #[test]
    fn prototype_lens_fov() {
        // optics §3: a 4 mm lens on a 640 × 480 sensor with 7.4 µm pixels covers 47.9° × 61.3°.
        let k = Intrinsics::centred(640, 480, 4.0 / 0.0074);
        assert!((k.vfov().to_degrees() - 47.9).abs() < 0.05);
        assert!((k.hfov().to_degrees() - 61.3).abs() < 0.05);
        let c = Intrinsics::centred(640, 480, 3.5 / 0.0074);
        assert!((c.vfov().to_degrees() - 53.8).abs() < 0.05);
    }
}
