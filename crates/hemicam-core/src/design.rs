//! Optical design of an N-face HEM camera (paper §2, optics §2).
//!
//! The design fixes three angles: the tilt θ of a side camera's optical axis above the
//! base plane (in the virtual, unfolded view), the side camera's vertical FOV φ and the
//! centre camera's vertical FOV φ_c. The paper's optimum makes the centre and side
//! resolutions equal (φ_c = φ), so that contiguity (eq. 1) gives φ = 90° − θ, and then
//! chooses θ so that the trapezoid a face makes on the side sensor is exactly as wide as
//! the sensor (D_H = d_H), which maximises the sensor utilisation R (eqs. 3–6).
//!
//! All angles are in radians; the `_deg` helpers exist only for the user interface.

use std::f64::consts::{FRAC_PI_2, PI};

/// The sensor aspect ratio a = d_V / d_H of a 4:3 sensor mounted landscape.
pub const LANDSCAPE_4_3: f64 = 0.75;

/// Central angle Φ = 2π / N of one face.
pub fn central_angle(faces: u32) -> f64 {
    2.0 * PI / faces as f64
}

/// The keystone trapezoid that one mirror face makes on the side sensor (eqs. 3–4).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trapezoid {
    /// b = D_V / D_H: its height over its bottom (longer) edge, eq. (3).
    pub b: f64,
    /// t = tan(90° − ϖ) = tan(Φ/2)·sin θ, where ϖ is the base angle, eq. (4).
    pub t: f64,
}

impl Trapezoid {
    /// The trapezoid of an N-face design at tilt `tilt` with side vertical FOV `side_vfov`.
    pub fn new(faces: u32, tilt: f64, side_vfov: f64) -> Self {
        let half_phi = 0.5 * central_angle(faces);
        let b = (0.5 * side_vfov).sin() / (half_phi.tan() * (0.5 * side_vfov - tilt).cos());
        let t = half_phi.tan() * tilt.sin();
        Trapezoid { b, t }
    }

    /// Base angle ϖ of the trapezoid (radians).
    pub fn base_angle(&self) -> f64 {
        FRAC_PI_2 - self.t.atan()
    }

    /// D_H / d_H = a / b: the bottom edge's length as a fraction of the sensor width,
    /// when the trapezoid spans the sensor's height.
    pub fn width_fraction(&self, aspect: f64) -> f64 {
        aspect / self.b
    }

    /// Sensor utilisation R (eq. 5): the fraction of the sensor's pixels inside the
    /// trapezoid. Where the trapezoid is wider than the sensor, only the rows in which
    /// its whole width fits count.
    pub fn utilization(&self, aspect: f64) -> f64 {
        let a = aspect;
        let a_over_b = a / self.b;
        if a_over_b <= 1.0 || self.t <= 0.0 {
            a_over_b - a * self.t
        } else {
            a_over_b - a * self.t - 0.25 * a * (1.0 / (self.b * self.b) - 1.0 / (a * a)) / self.t
        }
    }
}

/// Sensor utilisation R(θ) of the optimal family, where φ = φ_c = 90° − θ (eq. 6).
pub fn utilization_at_tilt(faces: u32, aspect: f64, tilt: f64) -> f64 {
    Trapezoid::new(faces, tilt, FRAC_PI_2 - tilt).utilization(aspect)
}

/// The paper's f(θ) = D_H − d_H for the optimal family (φ = 90° − θ), in units of twice
/// the focal length, as plotted in Fig. 6b. Its zeros are the candidate optimal tilts;
/// θ = 90° is always a (trivial) zero.
pub fn width_mismatch(faces: u32, aspect: f64, tilt: f64) -> f64 {
    let half_phi = 0.5 * central_angle(faces);
    let half_fov = 0.5 * (FRAC_PI_2 - tilt);
    half_phi.tan() * (tilt - half_fov).cos() / half_fov.cos() - half_fov.tan() / aspect
}

/// The mirror slope ψ interval of eq. (2): the face's normal must leave the side camera's
/// FOV from below (no self-occlusion) and the face must not turn parallel to its upper
/// boundary ray (no FOV gap above). Open interval `(min, max)`, radians.
pub fn slope_interval(tilt: f64, side_vfov: f64) -> (f64, f64) {
    (
        FRAC_PI_2 - (tilt - 0.5 * side_vfov),
        FRAC_PI_2 + 0.5 * side_vfov,
    )
}

/// Which polyhedron shapes a slope interval allows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Shape {
    /// ψ < 90°: the faces lean inwards.
    Pyramid,
    /// ψ = 90°: vertical faces, the easiest to make.
    Prism,
    /// ψ > 90°: the faces lean outwards.
    Cone,
}

/// The shapes whose slope lies inside the open interval `(min, max)`.
pub fn shapes_allowed(slope_min: f64, slope_max: f64) -> Vec<Shape> {
    let mut shapes = Vec::new();
    if slope_min >= slope_max {
        return shapes;
    }
    if slope_min < FRAC_PI_2 {
        shapes.push(Shape::Pyramid);
    }
    if slope_min < FRAC_PI_2 && FRAC_PI_2 < slope_max {
        shapes.push(Shape::Prism);
    }
    if slope_max > FRAC_PI_2 {
        shapes.push(Shape::Cone);
    }
    shapes
}

/// Why a design has no valid solution.
#[derive(Clone, Debug, PartialEq)]
pub enum Infeasible {
    /// D_H = d_H has no solution but the trivial θ = 90° (N ≥ 8 at a = 0.75).
    NoNonTrivialTilt,
    /// Eq. (2) is empty at the optimal tilt: the side camera would see its own face's
    /// back (self-occlusion) for every slope that leaves no gap above (N = 3).
    EmptySlopeInterval {
        /// The root of D_H = d_H that was found (radians).
        tilt: f64,
        /// Lower bound of eq. (2) (radians).
        slope_min: f64,
        /// Upper bound of eq. (2) (radians).
        slope_max: f64,
    },
}

impl std::fmt::Display for Infeasible {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Infeasible::NoNonTrivialTilt => write!(
                f,
                "D_H = d_H has no solution except the trivial tilt of 90° (eq. 5–6)"
            ),
            Infeasible::EmptySlopeInterval {
                tilt,
                slope_min,
                slope_max,
            } => write!(
                f,
                "at the optimal tilt {:.3}° the lower slope bound {:.2}° exceeds the upper bound {:.2}° (eq. 2): the side cameras would occlude themselves",
                tilt.to_degrees(),
                slope_min.to_degrees(),
                slope_max.to_degrees()
            ),
        }
    }
}

/// The optimal design for N faces and sensor aspect a (paper §2).
#[derive(Clone, Debug, PartialEq)]
pub struct OptimalDesign {
    /// Number of mirror faces N.
    pub faces: u32,
    /// Sensor aspect a = d_V / d_H.
    pub aspect: f64,
    /// Optimal tilt θ (radians).
    pub tilt: f64,
    /// Side (and centre) vertical FOV φ = 90° − θ (radians).
    pub side_vfov: f64,
    /// Overall vertical FOV Ω = 3φ (radians).
    pub total_vfov: f64,
    /// Sensor utilisation at the optimum.
    pub utilization: f64,
    /// Eq. (2) lower slope bound (radians).
    pub slope_min: f64,
    /// Eq. (2) upper slope bound (radians).
    pub slope_max: f64,
    /// The shapes the slope interval allows.
    pub shapes: Vec<Shape>,
}

/// Finds the optimal tilt of an N-face design: the non-trivial root of D_H = d_H.
///
/// The search runs over θ ∈ (−90°, 90°): the root at θ' = 180° − θ that Fig. 6b also
/// shows is the same camera on the opposite side of the centre camera.
pub fn optimal_tilt(faces: u32, aspect: f64) -> Option<f64> {
    // Stop short of the trivial zero at 90° and of the singularity at −90° (φ = 180°).
    let lo = (-89.0f64).to_radians();
    let hi = (89.5f64).to_radians();
    let steps = 4000;
    let f = |t: f64| width_mismatch(faces, aspect, t);
    let mut prev_t = lo;
    let mut prev_f = f(lo);
    for i in 1..=steps {
        let t = lo + (hi - lo) * i as f64 / steps as f64;
        let ft = f(t);
        if prev_f == 0.0 {
            return Some(prev_t);
        }
        if prev_f.signum() != ft.signum() {
            return Some(bisect(f, prev_t, t));
        }
        prev_t = t;
        prev_f = ft;
    }
    None
}

fn bisect(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> f64 {
    let f_lo = f(lo);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        let fm = f(mid);
        if fm == 0.0 || (hi - lo) < 1e-15 {
            return mid;
        }
        if fm.signum() == f_lo.signum() {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The optimal design of paper §2 for N faces, or why there is none.
pub fn optimal(faces: u32, aspect: f64) -> Result<OptimalDesign, Infeasible> {
    let tilt = optimal_tilt(faces, aspect).ok_or(Infeasible::NoNonTrivialTilt)?;
    let side_vfov = FRAC_PI_2 - tilt;
    let (slope_min, slope_max) = slope_interval(tilt, side_vfov);
    if slope_min >= slope_max {
        return Err(Infeasible::EmptySlopeInterval {
            tilt,
            slope_min,
            slope_max,
        });
    }
    Ok(OptimalDesign {
        faces,
        aspect,
        tilt,
        side_vfov,
        total_vfov: 3.0 * side_vfov,
        utilization: utilization_at_tilt(faces, aspect, tilt),
        slope_min,
        slope_max,
        shapes: shapes_allowed(slope_min, slope_max),
    })
}

/// A general (possibly sub-optimal) design, as the prototype's: tilt, side and centre
/// FOV chosen freely, e.g. to fit available lenses (paper §2, end).
#[derive(Clone, Debug, PartialEq)]
pub struct GeneralDesign {
    /// Number of faces N.
    pub faces: u32,
    /// Sensor aspect a.
    pub aspect: f64,
    /// Tilt θ (radians).
    pub tilt: f64,
    /// Side vertical FOV φ (radians).
    pub side_vfov: f64,
    /// Centre vertical FOV φ_c (radians).
    pub centre_vfov: f64,
    /// The keystone trapezoid on the side sensor.
    pub trapezoid: Trapezoid,
    /// Sensor utilisation R of a side camera.
    pub utilization: f64,
    /// Overall vertical FOV Ω = 180° − 2(θ − φ/2) (radians).
    pub total_vfov: f64,
    /// (90° − φ_c/2) − (θ + φ/2): positive where a gap opens between the side and centre
    /// cells, negative where they overlap, zero when eq. (1) holds (radians).
    pub contiguity_gap: f64,
    /// Side over centre angular resolution (pixels per degree at the image centres),
    /// when both use the same sensor and each sensor's height spans its vertical FOV:
    /// tan(φ_c/2) / tan(φ/2).
    pub resolution_ratio: f64,
    /// Eq. (2) slope interval (radians).
    pub slope_min: f64,
    /// Eq. (2) slope interval (radians).
    pub slope_max: f64,
    /// The shapes the slope interval allows.
    pub shapes: Vec<Shape>,
}

/// Evaluates a general design.
pub fn general(
    faces: u32,
    aspect: f64,
    tilt: f64,
    side_vfov: f64,
    centre_vfov: f64,
) -> GeneralDesign {
    let trapezoid = Trapezoid::new(faces, tilt, side_vfov);
    let (slope_min, slope_max) = slope_interval(tilt, side_vfov);
    GeneralDesign {
        faces,
        aspect,
        tilt,
        side_vfov,
        centre_vfov,
        trapezoid,
        utilization: trapezoid.utilization(aspect),
        total_vfov: PI - 2.0 * (tilt - 0.5 * side_vfov),
        contiguity_gap: (FRAC_PI_2 - 0.5 * centre_vfov) - (tilt + 0.5 * side_vfov),
        resolution_ratio: (0.5 * centre_vfov).tan() / (0.5 * side_vfov).tan(),
        slope_min,
        slope_max,
        shapes: shapes_allowed(slope_min, slope_max),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn deg(x: f64) -> f64 {
        x.to_radians()
    }

    #[test]
    fn optimal_tilts_match_spec_section_9() {
        for (n, want) in [(4, 9.594), (5, 24.682), (6, 40.897), (7, 62.171)] {
            let tilt = optimal_tilt(n, LANDSCAPE_4_3).unwrap().to_degrees();
            assert!(
                (tilt - want).abs() < 0.05,
                "N = {n}: tilt {tilt}°, want {want}°"
            );
        }
    }

    #[test]
    fn utilization_at_optimum() {
        let d = optimal(6, LANDSCAPE_4_3).unwrap();
        assert!(
            (d.utilization - 0.7165).abs() < 1e-4,
            "R = {}",
            d.utilization
        );
        for (n, want) in [(4, 0.8750), (5, 0.7725), (7, 0.6806)] {
            let r = optimal(n, LANDSCAPE_4_3).unwrap().utilization;
            assert!((r - want).abs() < 1e-4, "N = {n}: R = {r}, want {want}");
        }
    }

    #[test]
    fn utilization_peaks_at_the_optimal_tilt() {
        let best = optimal_tilt(6, LANDSCAPE_4_3).unwrap();
        let r_best = utilization_at_tilt(6, LANDSCAPE_4_3, best);
        for t in (1..89).map(|d| deg(d as f64)) {
            assert!(utilization_at_tilt(6, LANDSCAPE_4_3, t) <= r_best + 1e-12);
        }
    }

    #[test]
    fn closed_form_of_eq_6_agrees_with_eq_5() {
        let half_phi = 0.5 * central_angle(6);
        for t in (1..40).map(|d| deg(d as f64)) {
            let closed = 0.75 * half_phi.tan() * t.cos() / (0.5 * (FRAC_PI_2 - t)).tan();
            let r = utilization_at_tilt(6, 0.75, t);
            assert!((closed - r).abs() < 1e-12, "θ = {t}: {closed} vs {r}");
        }
    }

    #[test]
    fn overall_fov_and_slopes() {
        let d5 = optimal(5, LANDSCAPE_4_3).unwrap();
        let d6 = optimal(6, LANDSCAPE_4_3).unwrap();
        assert!((d5.total_vfov.to_degrees() - 196.0).abs() < 0.1);
        assert!((d6.total_vfov.to_degrees() - 147.3).abs() < 0.05);
        assert!((d6.slope_min.to_degrees() - 73.65).abs() < 0.01);
        assert!((d6.slope_max.to_degrees() - 114.55).abs() < 0.01);
        assert_eq!(d6.shapes, vec![Shape::Pyramid, Shape::Prism, Shape::Cone]);
        for n in [4, 5] {
            let d = optimal(n, LANDSCAPE_4_3).unwrap();
            assert!(d.slope_min > FRAC_PI_2, "N = {n} must be a cone");
            assert_eq!(d.shapes, vec![Shape::Cone]);
        }
        assert_eq!(
            optimal(7, LANDSCAPE_4_3).unwrap().shapes,
            vec![Shape::Pyramid, Shape::Prism, Shape::Cone]
        );
    }

    #[test]
    fn infeasible_designs_say_why() {
        match optimal(3, LANDSCAPE_4_3) {
            Err(Infeasible::EmptySlopeInterval {
                slope_min,
                slope_max,
                ..
            }) => assert!(slope_min > slope_max),
            other => panic!("N = 3: {other:?}"),
        }
        for n in [8, 9] {
            assert_eq!(optimal(n, LANDSCAPE_4_3), Err(Infeasible::NoNonTrivialTilt));
        }
    }

    #[test]
    fn eight_faces_with_a_rotated_sensor() {
        let d = optimal(8, 4.0 / 3.0).unwrap();
        assert!(
            (d.tilt.to_degrees() - 23.9).abs() < 0.1,
            "{}",
            d.tilt.to_degrees()
        );
    }

    #[test]
    fn fig_6b_zero_crossings_for_five_faces() {
        // The paper reads θ = 25°, 90° and 155° off Fig. 6b for N = 5.
        for t in [24.682, 90.0, 180.0 - 24.682] {
            assert!(width_mismatch(5, 0.75, deg(t)).abs() < 1e-3, "θ = {t}");
        }
    }

    #[test]
    fn prototype_general_design() {
        let g = general(6, 0.75, deg(42.5), deg(45.0), deg(50.0));
        assert!((g.total_vfov.to_degrees() - 140.0).abs() < 1e-9);
        assert!(g.contiguity_gap.abs() < 1e-12);
        assert!(g.trapezoid.width_fraction(0.75) > 1.0);
        assert!(g.utilization < optimal(6, 0.75).unwrap().utilization);
        assert!(
            (g.resolution_ratio - (25f64.to_radians().tan() / 22.5f64.to_radians().tan())).abs()
                < 1e-12
        );
    }
}
