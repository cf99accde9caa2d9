//! The rig: the mirror polyhedron and the N + 1 cameras around it (optics §3).
//!
//! This is the one data structure that flows through hemicam: the design builds an ideal
//! rig, the simulator renders a (perturbed) rig, calibration estimates the actual rig and
//! stitching consumes it. Its file format is in [`crate::rig_file`].
//!
//! Geometry: O is the origin, +Z the prism axis pointing into the scene, face k's outward
//! normal at azimuth k·Φ and elevation 90° − ψ (ψ the slope between a face and the base
//! plane; 90° for a prism). Heights are measured along Z from O's base plane.

use nalgebra::{Point2, Point3, Vector3};

use crate::camera::Intrinsics;
use crate::design;
use crate::geometry::{Plane, Pose};
use crate::photometric::Photometric;
use crate::RigError;

/// The design angles a rig was built for, in degrees as written in the rig file.
#[derive(Clone, Debug, PartialEq)]
pub struct RigDesign {
    /// Number of mirror faces N.
    pub faces: u32,
    /// Tilt θ of the virtual side cameras' optical axes above the base plane (degrees).
    pub tilt_deg: f64,
    /// Vertical FOV φ of a side cell (degrees).
    pub side_vfov_deg: f64,
    /// Vertical FOV φ_c of the centre cell (degrees).
    pub centre_vfov_deg: f64,
}

impl RigDesign {
    /// Tilt θ in radians.
    pub fn tilt(&self) -> f64 {
        self.tilt_deg.to_radians()
    }
    /// Side vertical FOV φ in radians.
    pub fn side_vfov(&self) -> f64 {
        self.side_vfov_deg.to_radians()
    }
    /// Centre vertical FOV φ_c in radians.
    pub fn centre_vfov(&self) -> f64 {
        self.centre_vfov_deg.to_radians()
    }
    /// The design evaluated by [`design::general`] for a sensor aspect.
    pub fn evaluate(&self, aspect: f64) -> design::GeneralDesign {
        design::general(
            self.faces,
            aspect,
            self.tilt(),
            self.side_vfov(),
            self.centre_vfov(),
        )
    }
    /// Lowest elevation the side cells reach on their centre lines, θ − φ/2 (degrees).
    pub fn min_elevation_deg(&self) -> f64 {
        self.tilt_deg - 0.5 * self.side_vfov_deg
    }
    /// Overall vertical FOV 180° − 2(θ − φ/2) (degrees).
    pub fn total_vfov_deg(&self) -> f64 {
        180.0 - 2.0 * self.min_elevation_deg()
    }
}

/// The mirror polyhedron (all lengths in mm, angles in degrees as in the rig file).
#[derive(Clone, Debug, PartialEq)]
pub struct Prism {
    /// Number of faces N.
    pub faces: u32,
    /// Slope ψ between a face and the base plane (degrees; 90 for a prism).
    pub slope_deg: f64,
    /// Horizontal distance from the axis to each face at O's height (mm).
    pub apothem_mm: f64,
    /// Height of the mirror's bottom edge above O (mm).
    pub mirror_bottom_mm: f64,
    /// Height of the mirror's top edges above O (mm).
    pub mirror_top_mm: f64,
    /// Height of the body's bottom (mm); between it and the mirror's bottom edge the outer
    /// surface is a matte rim.
    pub body_bottom_mm: f64,
    /// Width of the flat transition that replaces the knife edge at the top (mm).
    pub transition_mm: f64,
    /// Wall thickness of the hollow body below its tapered top (mm).
    pub wall_mm: f64,
    /// Specular reflectance of the mirror coating, 0…1.
    pub reflectance: f64,
}

/// What a polygon of the prism's surface is made of.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SurfaceKind {
    /// The mirror part of face k.
    Mirror {
        /// Face index.
        face: u32,
    },
    /// The flat transition at face k's top edge.
    Transition {
        /// Face index.
        face: u32,
    },
    /// Matte outer surface below face k's mirror.
    Rim {
        /// Face index.
        face: u32,
    },
    /// The inside of the hollow body, tapered at its top.
    Interior,
    /// The body's bottom.
    Base,
}

/// A planar convex polygon of the prism's surface, counter-clockwise seen from outside.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfacePolygon {
    /// Vertices (mm).
    pub vertices: Vec<Point3<f64>>,
    /// Outward unit normal.
    pub normal: Vector3<f64>,
    /// Material.
    pub kind: SurfaceKind,
}

impl Prism {
    /// Central angle Φ of a face (radians).
    pub fn central_angle(&self) -> f64 {
        design::central_angle(self.faces)
    }

    /// Slope ψ (radians).
    pub fn slope(&self) -> f64 {
        self.slope_deg.to_radians()
    }

    /// Azimuth of face k's normal (radians).
    pub fn face_azimuth(&self, face: u32) -> f64 {
        face as f64 * self.central_angle()
    }

    /// Horizontal unit vector toward face k.
    pub fn face_direction(&self, face: u32) -> Vector3<f64> {
        let az = self.face_azimuth(face);
        Vector3::new(az.cos(), az.sin(), 0.0)
    }

    /// The plane of face k, its normal pointing out of the prism.
    pub fn face_plane(&self, face: u32) -> Plane {
        let psi = self.slope();
        let normal = self.face_direction(face) * psi.sin() + Vector3::z() * psi.cos();
        Plane {
            normal,
            offset: self.apothem_mm * psi.sin(),
        }
    }

    /// Horizontal distance from the axis to the faces at height z (mm).
    pub fn apothem_at(&self, z: f64) -> f64 {
        let psi = self.slope();
        self.apothem_mm - z * psi.cos() / psi.sin()
    }

    /// The point of a regular N-gon of apothem `apothem` at height z, at the corner
    /// between faces k and k+1 (`corner = k`) or k−1 and k (`corner = k − 1`).
    fn corner(&self, corner: i64, apothem: f64, z: f64) -> Point3<f64> {
        let half = 0.5 * self.central_angle();
        let az = (corner as f64 + 0.5) * self.central_angle();
        let rho = apothem / half.cos();
        Point3::new(rho * az.cos(), rho * az.sin(), z)
    }

    /// The mirror part of face k: bottom-right, bottom-left… counter-clockwise seen from
    /// outside: (bottom, corner k−1), (bottom, corner k), (top, corner k), (top, corner k−1).
    pub fn face_polygon(&self, face: u32) -> [Point3<f64>; 4] {
        self.outer_quad(face, self.mirror_bottom_mm, self.mirror_top_mm)
    }

    fn outer_quad(&self, face: u32, z0: f64, z1: f64) -> [Point3<f64>; 4] {
        let k = face as i64;
        let (a0, a1) = (self.apothem_at(z0), self.apothem_at(z1));
        [
            self.corner(k - 1, a0, z0),
            self.corner(k, a0, z0),
            self.corner(k, a1, z1),
            self.corner(k - 1, a1, z1),
        ]
    }

    /// The edge of the top opening above face k, which bounds the centre camera's view:
    /// the inner edge of the flat transition (the mirror's top edge when there is none).
    pub fn opening_edge(&self, face: u32) -> (Point3<f64>, Point3<f64>) {
        let k = face as i64;
        let (a, z) = (self.inner_top_apothem(), self.mirror_top_mm);
        (self.corner(k, a, z), self.corner(k - 1, a, z))
    }

    /// The edge above face k where the hollow's vertical inner wall meets the taper
    /// (the taper's lower edge, in the same plane through O as [`Prism::opening_edge`]).
    pub fn taper_start_edge(&self, face: u32) -> (Point3<f64>, Point3<f64>) {
        let k = face as i64;
        let (a, z) = (self.inner_wall_apothem(), self.taper_start_mm());
        (self.corner(k, a, z), self.corner(k - 1, a, z))
    }

    /// The edge of the opening above face k that bounds the view from `eye` (rig
    /// frame): the top opening's edge from inside the taper's plane, the taper's lower
    /// edge from outside it. The taper above face k lies in a plane through O and both
    /// edges; an eye beyond that plane (toward face k) looks at the taper from behind,
    /// so the body above the taper's lower edge hides the top edge, which it does not
    /// from inside. An eye at O sees both on one line.
    pub fn bounding_opening_edge(
        &self,
        face: u32,
        eye: &Point3<f64>,
    ) -> (Point3<f64>, Point3<f64>) {
        if self.face_direction(face).dot(&eye.coords) > self.taper_slope() * eye.z {
            self.taper_start_edge(face)
        } else {
            self.opening_edge(face)
        }
    }

    /// The taper's apothem per mm of height: its planes through O meet the inner top
    /// edges at the mirror's top.
    pub fn taper_slope(&self) -> f64 {
        self.inner_top_apothem() / self.mirror_top_mm
    }

    /// Apothem of the inner opening at the top, inside the flat transitions (mm).
    pub fn inner_top_apothem(&self) -> f64 {
        self.apothem_at(self.mirror_top_mm) - self.transition_mm
    }

    /// Apothem of the vertical inner wall below the taper (mm).
    pub fn inner_wall_apothem(&self) -> f64 {
        self.apothem_at(self.body_bottom_mm)
            .min(self.apothem_at(self.mirror_top_mm))
            - self.wall_mm
    }

    /// Height where the tapered interior (planes through O and the inner top edges, so
    /// the wall never cuts into the centre camera's cone) meets the vertical inner wall.
    pub fn taper_start_mm(&self) -> f64 {
        self.inner_wall_apothem() * self.mirror_top_mm / self.inner_top_apothem()
    }

    /// Every polygon of the closed body: mirrors, rims, transitions, interior and base.
    pub fn surfaces(&self) -> Vec<SurfacePolygon> {
        let mut out = Vec::new();
        let n = self.faces;
        let top = self.mirror_top_mm;
        let taper = self.taper_start_mm();
        let bottom = self.body_bottom_mm;
        let push = |out: &mut Vec<SurfacePolygon>, v: Vec<Point3<f64>>, kind| {
            let normal = polygon_normal(&v);
            out.push(SurfacePolygon {
                vertices: v,
                normal,
                kind,
            });
        };
        for face in 0..n {
            let k = face as i64;
            push(
                &mut out,
                self.face_polygon(face).to_vec(),
                SurfaceKind::Mirror { face },
            );
            if self.mirror_bottom_mm > bottom {
                push(
                    &mut out,
                    self.outer_quad(face, bottom, self.mirror_bottom_mm)
                        .to_vec(),
                    SurfaceKind::Rim { face },
                );
            }
            let (outer, inner) = (self.apothem_at(top), self.inner_top_apothem());
            if self.transition_mm > 0.0 {
                push(
                    &mut out,
                    vec![
                        self.corner(k - 1, outer, top),
                        self.corner(k, outer, top),
                        self.corner(k, inner, top),
                        self.corner(k - 1, inner, top),
                    ],
                    SurfaceKind::Transition { face },
                );
            }
            let wall = self.inner_wall_apothem();
            // Interior surfaces face the axis; counter-clockwise seen from inside.
            push(
                &mut out,
                vec![
                    self.corner(k, wall, taper),
                    self.corner(k - 1, wall, taper),
                    self.corner(k - 1, inner, top),
                    self.corner(k, inner, top),
                ],
                SurfaceKind::Interior,
            );
            if taper > bottom {
                push(
                    &mut out,
                    vec![
                        self.corner(k, wall, bottom),
                        self.corner(k - 1, wall, bottom),
                        self.corner(k - 1, wall, taper),
                        self.corner(k, wall, taper),
                    ],
                    SurfaceKind::Interior,
                );
            }
            let outer_bottom = self.apothem_at(bottom);
            push(
                &mut out,
                vec![
                    self.corner(k, outer_bottom, bottom),
                    self.corner(k - 1, outer_bottom, bottom),
                    self.corner(k - 1, wall, bottom),
                    self.corner(k, wall, bottom),
                ],
                SurfaceKind::Base,
            );
        }
        out
    }

    /// The face whose azimuth sector (k·Φ ± Φ/2) contains a direction.
    pub fn sector_of(&self, dir: &Vector3<f64>) -> u32 {
        let phi = self.central_angle();
        let az = dir.y.atan2(dir.x).rem_euclid(std::f64::consts::TAU);
        ((az / phi).round() as u32) % self.faces
    }
}

/// Newell's normal of a planar polygon, normalised.
fn polygon_normal(v: &[Point3<f64>]) -> Vector3<f64> {
    let mut n = Vector3::zeros();
    for i in 0..v.len() {
        let (a, b) = (v[i], v[(i + 1) % v.len()]);
        n += Vector3::new(
            (a.y - b.y) * (a.z + b.z),
            (a.z - b.z) * (a.x + b.x),
            (a.x - b.x) * (a.y + b.y),
        );
    }
    n.normalize()
}

/// Which part of the panorama a camera provides.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraRole {
    /// The centre camera on the axis, looking along +Z through the top opening.
    Centre,
    /// The side camera of one mirror face.
    Side {
        /// Face index 0…N−1.
        face: u32,
    },
}

/// The physical lens of a camera, for the simulator's thin lens and the design reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lens {
    /// Pixel pitch of the sensor (mm).
    pub pixel_pitch_mm: f64,
    /// Aperture (entrance pupil) diameter (mm); 0 is a pinhole.
    pub aperture_mm: f64,
    /// Focus distance (mm).
    pub focus_mm: f64,
}

/// One camera of the rig.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// `cam0` for the centre camera, `cam1`…`camN` for the side cameras of faces 0…N−1.
    pub name: String,
    /// Centre or side.
    pub role: CameraRole,
    /// Sensor and pinhole model.
    pub intrinsics: Intrinsics,
    /// Lens.
    pub lens: Lens,
    /// The camera's pose in the rig frame.
    pub rig_from_cam: Pose,
    /// The standard deviations (px) of fx, fy, cx and cy from their calibration, where
    /// it reported them: placement widens its bounds by them
    /// (`hemicam_calib::placement::add_intrinsics_uncertainty`).
    pub intrinsics_sd_px: Option<[f64; 4]>,
    /// Per-pixel mixing-ratio map (§5), relative to the rig file, once calibrated.
    pub alpha_map: Option<String>,
    /// Per-pixel share β of the aperture that sees past the mirror to the scene
    /// (the direct-lit calibration frame), relative to the rig file, once calibrated:
    /// what `--mixing unmix` needs beside α.
    pub direct_map: Option<String>,
    /// What the sensor records of the light that reaches it: response, exposure, white
    /// balance, vignetting ([`crate::photometric`]); the ideal camera until calibrated.
    pub photometric: Photometric,
}

impl Camera {
    /// Focal length in mm.
    pub fn focal_mm(&self) -> f64 {
        self.intrinsics.fx * self.lens.pixel_pitch_mm
    }

    /// f-number, infinite for a pinhole.
    pub fn f_number(&self) -> f64 {
        self.focal_mm() / self.lens.aperture_mm
    }
}

/// The whole rig.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    /// A free-form name ("prototype").
    pub name: String,
    /// The design angles.
    pub design: RigDesign,
    /// The mirror polyhedron.
    pub prism: Prism,
    /// `cameras[0]` is the centre camera, `cameras[k + 1]` the side camera of face k.
    pub cameras: Vec<Camera>,
}

impl CameraRole {
    /// Index of the camera with this role (the centre camera is camera 0, side camera
    /// k + 1 sees face k).
    pub fn camera_index(self) -> usize {
        match self {
            CameraRole::Centre => 0,
            CameraRole::Side { face } => face as usize + 1,
        }
    }
}

impl Rig {
    /// Number of faces N.
    pub fn faces(&self) -> u32 {
        self.prism.faces
    }

    /// The camera that sees a cell.
    pub fn camera_of(&self, cell: CameraRole) -> &Camera {
        &self.cameras[cell.camera_index()]
    }

    /// The ideal pose of the virtual camera at O for a camera index: the centre camera
    /// itself, or for side camera k+1 the camera at O looking at azimuth k·Φ, elevation θ,
    /// with image up toward +Z.
    pub fn ideal_virtual_pose(&self, index: usize) -> Pose {
        if index == 0 {
            return ideal_centre_pose();
        }
        let u = self.prism.face_direction(index as u32 - 1);
        let t = self.design.tilt();
        let z = u * t.cos() + Vector3::z() * t.sin();
        let y = u * t.sin() - Vector3::z() * t.cos();
        Pose::from_axes(y.cross(&z), y, z, Vector3::zeros())
    }

    /// Where a camera should be: the centre camera at O; a side camera at the reflection
    /// of O in its face, oriented as the reflection of its virtual camera (optics §3).
    pub fn ideal_pose(&self, index: usize) -> Pose {
        let virt = self.ideal_virtual_pose(index);
        match self.cameras.get(index).map(|c| c.role) {
            Some(CameraRole::Side { face }) => self.prism.face_plane(face).reflect_camera(&virt),
            _ if index > 0 => self
                .prism
                .face_plane(index as u32 - 1)
                .reflect_camera(&virt),
            _ => virt,
        }
    }

    /// The virtual camera a camera actually is: a side camera's pose reflected in its
    /// face (at O exactly when the camera is placed right), the centre camera itself.
    pub fn virtual_pose(&self, index: usize) -> Pose {
        let cam = &self.cameras[index];
        match cam.role {
            CameraRole::Centre => cam.rig_from_cam,
            CameraRole::Side { face } => self
                .prism
                .face_plane(face)
                .reflect_camera(&cam.rig_from_cam),
        }
    }

    /// The share of the scene's light that reaches camera `index` through its optics: the
    /// mirror's reflectance ρ for a side camera (floored at 0.05, so that making up for
    /// it cannot blow a near-black coating's codes up without bound), 1 for the centre
    /// camera, which sees the scene directly. Stitching divides by it.
    pub fn mirror_share(&self, index: usize) -> f64 {
        match self.cameras[index].role {
            CameraRole::Centre => 1.0,
            CameraRole::Side { .. } => self.prism.reflectance.max(0.05),
        }
    }

    /// The intrinsics of the image a virtual camera ([`Rig::virtual_pose`]) sees: for a
    /// side camera its frame mirrored left–right (pixel x ↦ width − 1 − x), whose
    /// principal point is mirrored too and whose tangential coefficient p2 changes sign
    /// (the mirror of x is −x in the Brown–Conrady model); the centre camera's own. With
    /// these, a pixel of the mirrored frame is an ordinary pinhole camera at the virtual
    /// pose: what OpenCV, COLMAP and Hugin expect.
    pub fn virtual_intrinsics(&self, index: usize) -> Intrinsics {
        let cam = &self.cameras[index];
        let mut k = cam.intrinsics;
        if let CameraRole::Side { .. } = cam.role {
            k.cx = k.width as f64 - 1.0 - k.cx;
            k.dist.p2 = -k.dist.p2;
        }
        k
    }

    /// The cell a direction from O belongs to by the rig's geometry, named by the role of
    /// the camera that provides it; `None` outside the field of view (below the mirrors'
    /// bottom edges).
    pub fn cell_of(&self, dir: &Vector3<f64>) -> Option<CameraRole> {
        let face = self.prism.sector_of(dir);
        let plane = self.prism.face_plane(face);
        let o = Point3::origin();
        match plane.intersect(&o, dir) {
            Some(t) if t > 0.0 => {
                let z = t * dir.z;
                if z > self.prism.mirror_top_mm {
                    Some(CameraRole::Centre)
                } else if z >= self.prism.mirror_bottom_mm {
                    Some(CameraRole::Side { face })
                } else {
                    None
                }
            }
            // Pointing away from the face plane: up through the opening, if upward.
            _ => (dir.z > 0.0).then_some(CameraRole::Centre),
        }
    }

    /// The direction from O that pixel (x, y) of camera `index` shows through its
    /// virtual camera (for a side camera: reflected in its face), if the pixel has one.
    pub fn pixel_dir(&self, index: usize, x: f64, y: f64) -> Option<Vector3<f64>> {
        let n = self.cameras[index]
            .intrinsics
            .normalized_from_pixel(Point2::new(x, y))?;
        let sx = match self.cameras[index].role {
            CameraRole::Side { .. } => -n.x,
            CameraRole::Centre => n.x,
        };
        Some(self.virtual_pose(index).rotation * Vector3::new(sx, n.y, 1.0))
    }

    /// Whether camera `index`, where it actually stands, receives the scene direction
    /// `dir` through its own optics: a side camera's ray toward the mirror image of `dir`
    /// must meet its face's mirror; the centre camera's ray must leave through the top
    /// opening inside the flat transitions (a little narrower than its cell: the 0.2°
    /// between is seen by no camera). For a camera at its ideal pose this is its cell;
    /// for a misplaced one it is where its real cell ends. The one definition of what a
    /// camera sees: the remap table and photometric calibration both ask it.
    pub fn sees(&self, index: usize, dir: &Vector3<f64>) -> bool {
        let cam = &self.cameras[index];
        let o = cam.rig_from_cam.origin();
        let p = &self.prism;
        match cam.role {
            CameraRole::Side { face } => {
                let plane = p.face_plane(face);
                let ray = plane.reflect_vector(dir);
                match plane.intersect(&o, &ray) {
                    Some(t) if t > 0.0 => {
                        let hit = o + ray * t;
                        hit.z >= p.mirror_bottom_mm
                            && hit.z <= p.mirror_top_mm
                            && p.sector_of(&hit.coords) == face
                    }
                    _ => false,
                }
            }
            CameraRole::Centre => {
                if dir.z <= 0.0 {
                    return false;
                }
                let t = (p.mirror_top_mm - o.z) / dir.z;
                let hit = o + dir * t;
                let apothem = (0..p.faces)
                    .map(|k| p.face_direction(k).dot(&Vector3::new(hit.x, hit.y, 0.0)))
                    .fold(f64::NEG_INFINITY, f64::max);
                apothem <= p.inner_top_apothem()
            }
        }
    }

    /// For each camera, the mirror edges it sees (those that cross its image).
    pub fn visible_edges(&self, index: usize) -> Vec<MirrorEdge> {
        let cam = &self.cameras[index];
        let cam_from_rig = cam.rig_from_cam.inverse();
        let candidates: Vec<MirrorEdge> = match cam.role {
            CameraRole::Centre => (0..self.faces())
                .map(|face| MirrorEdge {
                    face,
                    side: EdgeSide::Top,
                })
                .collect(),
            CameraRole::Side { face } => [
                EdgeSide::Top,
                EdgeSide::Left,
                EdgeSide::Right,
                EdgeSide::Bottom,
            ]
            .into_iter()
            .map(|side| MirrorEdge { face, side })
            .collect(),
        };
        candidates
            .into_iter()
            .filter(|e| {
                let (a, b) = self.edge_segment(*e);
                (0..=200).any(|i| {
                    let p = a + (b - a) * (i as f64 / 200.0);
                    let pc = cam_from_rig.transform_point(&p);
                    cam.intrinsics
                        .project(&pc.coords)
                        .is_some_and(|px| cam.intrinsics.contains(px))
                })
            })
            .collect()
    }

    /// The 3-D segment of the edge camera `index` sees as `edge`: for the centre camera
    /// the edge of the opening that bounds its view from where it stands
    /// ([`Prism::bounding_opening_edge`]), for a side camera the mirror's own edge.
    pub fn seen_edge_segment(&self, index: usize, edge: MirrorEdge) -> (Point3<f64>, Point3<f64>) {
        match self.cameras.get(index) {
            Some(cam) => self.seen_edge_segment_from(index, edge, &cam.rig_from_cam),
            None => self.edge_segment(edge),
        }
    }

    /// [`Rig::seen_edge_segment`] for camera `index` standing at `rig_from_cam`.
    pub fn seen_edge_segment_from(
        &self,
        index: usize,
        edge: MirrorEdge,
        rig_from_cam: &Pose,
    ) -> (Point3<f64>, Point3<f64>) {
        match (self.cameras.get(index).map(|c| c.role), edge.side) {
            (Some(CameraRole::Centre), EdgeSide::Top) => self
                .prism
                .bounding_opening_edge(edge.face, &Point3::from(rig_from_cam.translation)),
            _ => self.edge_segment(edge),
        }
    }

    /// The 3-D segment of a mirror edge (mm).
    pub fn edge_segment(&self, edge: MirrorEdge) -> (Point3<f64>, Point3<f64>) {
        let q = self.prism.face_polygon(edge.face);
        match edge.side {
            EdgeSide::Bottom => (q[0], q[1]),
            EdgeSide::Right => (q[1], q[2]),
            EdgeSide::Top => (q[2], q[3]),
            EdgeSide::Left => (q[3], q[0]),
        }
    }

    /// Projects a rig-frame point into camera `index`'s image.
    pub fn project(&self, index: usize, p_rig: &Point3<f64>) -> Option<Point2<f64>> {
        let cam = &self.cameras[index];
        let pc = cam.rig_from_cam.inverse().transform_point(p_rig);
        cam.intrinsics.project(&pc.coords)
    }

    /// The pyramid (virtual camera) focal lengths: side f_s and centre f_c, in pixels.
    pub fn native_focal_lengths(&self) -> (f64, f64) {
        let fc = self.cameras[0].intrinsics.fx;
        let fs = self.cameras[1..]
            .iter()
            .map(|c| c.intrinsics.fx)
            .sum::<f64>()
            / self.faces() as f64;
        (fs, fc)
    }

    /// Checks every invariant the rest of hemicam relies on. Field names follow the rig
    /// file (`cameras[2].fx`).
    pub fn validate(&self) -> Result<(), RigError> {
        crate::rig_file::validate(self)
    }
}

/// The centre camera's ideal orientation: at O, looking along +Z, image x along +X and
/// image y along +Y (so that face 0 lies at the right edge of its image).
pub fn ideal_centre_pose() -> Pose {
    Pose::from_axes(Vector3::x(), Vector3::y(), Vector3::z(), Vector3::zeros())
}

/// Which edge of a mirror face.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum EdgeSide {
    /// The top edge, shared with the centre camera's cell.
    Top,
    /// The bottom edge.
    Bottom,
    /// The side edge at azimuth k·Φ − Φ/2.
    Left,
    /// The side edge at azimuth k·Φ + Φ/2.
    Right,
}

/// One edge of one mirror face.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct MirrorEdge {
    /// Face index.
    pub face: u32,
    /// Which edge.
    pub side: EdgeSide,
}

impl std::fmt::Display for MirrorEdge {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = match self.side {
            EdgeSide::Top => "top",
            EdgeSide::Bottom => "bottom",
            EdgeSide::Left => "left",
            EdgeSide::Right => "right",
        };
        write!(f, "face {} {}", self.face, s)
    }
}

/// Physical choices that, with the design angles, determine a rig.
#[derive(Clone, Debug, PartialEq)]
pub struct RigSpec {
    /// Name written into the rig file.
    pub name: String,
    /// Design angles.
    pub design: RigDesign,
    /// Slope ψ (degrees).
    pub slope_deg: f64,
    /// Apothem at O's height (mm); the prism's width across flats is twice this.
    pub apothem_mm: f64,
    /// Sensor width (pixels).
    pub width: u32,
    /// Sensor height (pixels).
    pub height: u32,
    /// Pixel pitch (mm).
    pub pixel_pitch_mm: f64,
    /// Side lens focal length (mm); `None`: make the sensor's height span φ exactly.
    pub side_focal_mm: Option<f64>,
    /// Centre lens focal length (mm); `None`: make the sensor's height span φ_c exactly.
    pub centre_focal_mm: Option<f64>,
    /// f-number of every lens.
    pub f_number: f64,
    /// Focus distance (mm).
    pub focus_mm: f64,
    /// Flat transition width at the top edges (mm).
    pub transition_mm: f64,
    /// Wall thickness (mm).
    pub wall_mm: f64,
    /// Elevation of the mirrors' bottom edges on the face centre lines (degrees);
    /// `None`: the bottom of the side cells, θ − φ/2.
    pub mirror_bottom_elevation_deg: Option<f64>,
    /// Mirror reflectance.
    pub reflectance: f64,
}

/// A new design as the user states it (`hemicam rig --faces …`, `Rig.ideal` in Python):
/// what is not given follows from paper §2.
#[derive(Clone, Debug, PartialEq)]
pub struct DesignAngles {
    /// N, the number of faces.
    pub faces: u32,
    /// θ (degrees); `None` takes the optimum for the sensor's aspect ratio.
    pub tilt_deg: Option<f64>,
    /// φ (degrees); by default from eq. (1) with the centre's, or 90° − θ.
    pub side_vfov_deg: Option<f64>,
    /// φ_c (degrees); by default from eq. (1).
    pub centre_vfov_deg: Option<f64>,
    /// ψ (degrees); by default 90 (a prism) where eq. (2) allows it, else the middle of
    /// its interval.
    pub slope_deg: Option<f64>,
    /// Sensor size in pixels.
    pub sensor: (u32, u32),
}

impl RigSpec {
    /// The paper's prototype (§6.1): a hexagonal prism 69.54 mm across flats, side
    /// cameras with 4 mm lenses at a tilt of 42.5° covering 45°, a centre camera with a
    /// 3.5 mm lens covering 50°, 640 × 480 sensors. The paper names no sensor: we take a
    /// 1/3" sensor with 7.4 µm pixels (the Dragonfly's Sony ICX424), which gives the
    /// lenses 47.9° and 53.8° vertically, more than the cells use (optics §3). Lenses at
    /// f/2 focused at 2 m; 0.5 mm flat transitions.
    pub fn prototype() -> Self {
        RigSpec {
            name: "prototype".into(),
            design: RigDesign {
                faces: 6,
                tilt_deg: 42.5,
                side_vfov_deg: 45.0,
                centre_vfov_deg: 50.0,
            },
            slope_deg: 90.0,
            apothem_mm: 0.5 * 69.54,
            width: 640,
            height: 480,
            pixel_pitch_mm: 0.0074,
            side_focal_mm: Some(4.0),
            centre_focal_mm: Some(3.5),
            f_number: 2.0,
            focus_mm: 2000.0,
            transition_mm: 0.5,
            wall_mm: 3.0,
            mirror_bottom_elevation_deg: None,
            reflectance: 0.95,
        }
    }

    /// The spec of a new design from its angles, checked against eq. (1) and (2); errors
    /// say which condition fails.
    pub fn for_angles(a: &DesignAngles) -> Result<Self, String> {
        let (w, h) = a.sensor;
        let faces = a.faces;
        let tilt = match a.tilt_deg {
            Some(t) => t,
            None => design::optimal(faces, h as f64 / w as f64)
                .map_err(|why| {
                    format!("no optimal {faces}-face design for a {w}x{h} sensor: {why}")
                })?
                .tilt
                .to_degrees(),
        };
        let (side, centre) = match (a.side_vfov_deg, a.centre_vfov_deg) {
            (Some(s), Some(c)) => (s, c),
            (Some(s), None) => (s, 180.0 - 2.0 * tilt - s),
            (None, Some(c)) => (180.0 - 2.0 * tilt - c, c),
            (None, None) => (90.0 - tilt, 90.0 - tilt),
        };
        if !(side > 0.0 && side < 180.0 && centre > 0.0 && centre < 180.0) {
            return Err(format!("tilt {tilt}° leaves a side FOV of {side:.2}° and a centre FOV of {centre:.2}°: both must lie in 0…180°"));
        }
        let (lo, hi) = design::slope_interval(tilt.to_radians(), side.to_radians());
        let (lo, hi) = (lo.to_degrees(), hi.to_degrees());
        if lo >= hi {
            return Err(format!("tilt {tilt}° with a side FOV of {side:.2}° has no feasible mirror slope: eq. (2) needs {lo:.2}° < ψ < {hi:.2}°"));
        }
        let slope = a.slope_deg.unwrap_or(if lo < 90.0 && 90.0 < hi {
            90.0
        } else {
            0.5 * (lo + hi)
        });
        if !(slope > lo && slope < hi) {
            return Err(format!(
                "slope {slope}°: eq. (2) allows only {lo:.2}° < ψ < {hi:.2}° for this design"
            ));
        }
        let mut spec = RigSpec::for_design(RigDesign {
            faces,
            tilt_deg: tilt,
            side_vfov_deg: side,
            centre_vfov_deg: centre,
        });
        spec.slope_deg = slope;
        spec.width = w;
        spec.height = h;
        Ok(spec)
    }

    /// A spec for a design's angles with the prototype's physical choices otherwise, and
    /// lenses that make each sensor's height span its cell.
    pub fn for_design(design: RigDesign) -> Self {
        RigSpec {
            name: format!("{}-face", design.faces),
            design,
            side_focal_mm: None,
            centre_focal_mm: None,
            ..RigSpec::prototype()
        }
    }

    /// Builds the ideal rig: every side camera at the reflection of O in its face.
    pub fn build(&self) -> Result<Rig, RigError> {
        let d = &self.design;
        let psi = self.slope_deg.to_radians();
        let height_at = |elev: f64| {
            // A ray from O at elevation `elev` on a face's centre line meets the face plane
            // at t = r·sinψ / sin(e + ψ).
            let t = self.apothem_mm * psi.sin() / (elev + psi).sin();
            t * elev.sin()
        };
        let top = height_at((90.0 - 0.5 * d.centre_vfov_deg).to_radians());
        let bottom_elev = self
            .mirror_bottom_elevation_deg
            .unwrap_or(d.min_elevation_deg());
        let bottom = height_at(bottom_elev.to_radians());
        let prism = Prism {
            faces: d.faces,
            slope_deg: self.slope_deg,
            apothem_mm: self.apothem_mm,
            mirror_bottom_mm: bottom,
            mirror_top_mm: top,
            body_bottom_mm: bottom.min(0.0),
            transition_mm: self.transition_mm,
            wall_mm: self.wall_mm,
            reflectance: self.reflectance,
        };
        let half_h = 0.5 * self.height as f64;
        let focal_px = |focal_mm: Option<f64>, vfov_deg: f64| match focal_mm {
            Some(mm) => mm / self.pixel_pitch_mm,
            None => half_h / (0.5 * vfov_deg).to_radians().tan(),
        };
        let fs = focal_px(self.side_focal_mm, d.side_vfov_deg);
        let fc = focal_px(self.centre_focal_mm, d.centre_vfov_deg);
        let mut rig = Rig {
            name: self.name.clone(),
            design: d.clone(),
            prism,
            cameras: Vec::new(),
        };
        for index in 0..=d.faces as usize {
            let (role, f) = if index == 0 {
                (CameraRole::Centre, fc)
            } else {
                (
                    CameraRole::Side {
                        face: index as u32 - 1,
                    },
                    fs,
                )
            };
            rig.cameras.push(Camera {
                name: format!("cam{index}"),
                role,
                intrinsics: Intrinsics::centred(self.width, self.height, f),
                lens: Lens {
                    pixel_pitch_mm: self.pixel_pitch_mm,
                    aperture_mm: f * self.pixel_pitch_mm / self.f_number,
                    focus_mm: self.focus_mm,
                },
                rig_from_cam: Pose::identity(),
                alpha_map: None,
                intrinsics_sd_px: None,
                direct_map: None,
                photometric: Photometric::IDEAL,
            });
        }
        for index in 0..rig.cameras.len() {
            rig.cameras[index].rig_from_cam = rig.ideal_pose(index);
        }
        rig.validate()?;
        Ok(rig)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prototype_geometry() {
        let rig = RigSpec::prototype().build().unwrap();
        assert_eq!(rig.cameras.len(), 7);
        assert!((rig.design.total_vfov_deg() - 140.0).abs() < 1e-9);
        // optics §3: top edges at r·tan 65° = 74.56 mm, bottom at r·tan 20° = 12.66 mm.
        assert!((rig.prism.mirror_top_mm - 74.56).abs() < 0.01);
        assert!((rig.prism.mirror_bottom_mm - 12.66).abs() < 0.01);
        // A prism's side camera sits at radius 2r at O's height.
        let c = rig.cameras[1].rig_from_cam.origin();
        assert!((c.coords.norm() - 69.54).abs() < 1e-9 && c.z.abs() < 1e-12);
    }

    #[test]
    fn a_mirrored_side_frame_is_a_pinhole_at_the_virtual_pose() {
        // A misplaced side camera with tangential distortion: a scene point seen in the
        // mirror (the camera images its reflection) must land, in the mirrored frame, where
        // the virtual camera with the virtual intrinsics projects the point itself.
        let mut rig = RigSpec::prototype().build().unwrap();
        let cam = &mut rig.cameras[2];
        cam.intrinsics.cx += 7.3;
        cam.intrinsics.dist =
            crate::camera::Distortion::from_array([-0.21, 0.08, 0.003, -0.002, 0.01]);
        cam.rig_from_cam.translation += Vector3::new(0.8, -0.5, 0.3);
        let w = cam.intrinsics.width as f64;
        let plane = rig.prism.face_plane(1);
        let virt = rig.virtual_pose(2).inverse();
        let k = rig.virtual_intrinsics(2);
        let mut seen = 0;
        for (az, el) in [(55.0f64, 30.0f64), (60.0, 42.0), (68.0, 55.0), (52.0, 25.0)] {
            let (az, el) = (az.to_radians(), el.to_radians());
            let q = Point3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * 5000.0;
            let physical = rig.project(2, &plane.reflect_point(&q)).unwrap();
            let virtual_px = k.project(&virt.transform_point(&q).coords).unwrap();
            assert!(
                (virtual_px.x - (w - 1.0 - physical.x)).abs() < 1e-6,
                "{virtual_px} vs {physical}"
            );
            assert!(
                (virtual_px.y - physical.y).abs() < 1e-6,
                "{virtual_px} vs {physical}"
            );
            seen += 1;
        }
        assert_eq!(seen, 4);
        // The centre camera is its own virtual camera.
        assert_eq!(rig.virtual_intrinsics(0), rig.cameras[0].intrinsics);
    }

    #[test]
    fn prototype_trapezoid_corners_match_spec() {
        // optics §3: at tilt 42.5° the side trapezoid's corners fall at about
        // (176.7, 15.6), (462.3, 15.6), (2.1, 463.4), (636.9, 463.4) px.
        let rig = RigSpec::prototype().build().unwrap();
        let q = rig.prism.face_polygon(0);
        let px: Vec<Point2<f64>> = q.iter().map(|p| rig.project(1, p).unwrap()).collect();
        let mut xs: Vec<(f64, f64)> = px.iter().map(|p| (p.x, p.y)).collect();
        xs.sort_by(|a, b| (a.1, a.0).partial_cmp(&(b.1, b.0)).unwrap());
        let want = [(176.7, 15.6), (462.3, 15.6), (2.1, 463.4), (636.9, 463.4)];
        for (got, want) in xs.iter().zip(want) {
            assert!(
                (got.0 - want.0).abs() < 0.2 && (got.1 - want.1).abs() < 0.2,
                "{got:?} vs {want:?}"
            );
        }
    }

    #[test]
    fn centre_view_hexagon_apothem() {
        // optics §3: the hexagonal top opening has an apothem of ≈ 220.6 px in cam0.
        let rig = RigSpec::prototype().build().unwrap();
        let (a, b) = rig.edge_segment(MirrorEdge {
            face: 0,
            side: EdgeSide::Top,
        });
        let mid = Point3::from((a.coords + b.coords) * 0.5);
        let px = rig.project(0, &mid).unwrap();
        let k = &rig.cameras[0].intrinsics;
        let apothem = ((px.x - k.cx).powi(2) + (px.y - k.cy).powi(2)).sqrt();
        assert!((apothem - 220.6).abs() < 0.2, "{apothem}");
        assert_eq!(rig.visible_edges(0).len(), 6);
        let side: Vec<EdgeSide> = rig.visible_edges(1).iter().map(|e| e.side).collect();
        assert!(
            side.contains(&EdgeSide::Top)
                && side.contains(&EdgeSide::Left)
                && side.contains(&EdgeSide::Right)
        );
    }

    #[test]
    fn body_is_closed() {
        // Every edge of the body's polygons is shared by exactly two polygons, traversed
        // in opposite directions: the STL export is watertight and consistently oriented.
        let rig = RigSpec::prototype().build().unwrap();
        let surfaces = rig.prism.surfaces();
        let key = |p: &Point3<f64>| {
            (
                (p.x * 1e6).round() as i64,
                (p.y * 1e6).round() as i64,
                (p.z * 1e6).round() as i64,
            )
        };
        let mut edges = std::collections::HashMap::new();
        for s in &surfaces {
            for i in 0..s.vertices.len() {
                let (a, b) = (
                    key(&s.vertices[i]),
                    key(&s.vertices[(i + 1) % s.vertices.len()]),
                );
                *edges.entry((a, b)).or_insert(0) += 1;
            }
        }
        for ((a, b), count) in &edges {
            assert_eq!(*count, 1, "edge {a:?}-{b:?} appears {count} times");
            assert_eq!(
                edges.get(&(*b, *a)),
                Some(&1),
                "edge {a:?}-{b:?} has no twin"
            );
        }
        // Outward normals: away from the axis on the outside, toward it inside.
        for s in &surfaces {
            let c = s
                .vertices
                .iter()
                .fold(Vector3::zeros(), |acc, v| acc + v.coords)
                / s.vertices.len() as f64;
            let radial = Vector3::new(c.x, c.y, 0.0);
            match s.kind {
                SurfaceKind::Mirror { .. } | SurfaceKind::Rim { .. } => {
                    assert!(s.normal.dot(&radial) > 0.0)
                }
                SurfaceKind::Transition { .. } => assert!(s.normal.z > 0.99),
                SurfaceKind::Base => assert!(s.normal.z < -0.99),
                SurfaceKind::Interior => assert!(s.normal.dot(&radial) < 0.0),
            }
        }
    }

    #[test]
    fn interior_taper_clears_the_centre_cone() {
        let rig = RigSpec::prototype().build().unwrap();
        let p = &rig.prism;
        // The taper plane passes through O and the inner top edge.
        let wall = p.inner_wall_apothem();
        let z = p.taper_start_mm();
        assert!((wall / z - p.inner_top_apothem() / p.mirror_top_mm).abs() < 1e-12);
        assert!(z > p.body_bottom_mm && z < p.mirror_top_mm);
    }
}
