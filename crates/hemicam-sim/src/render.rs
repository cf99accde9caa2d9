//! Rendering what each sensor records, and the ground truth beside it.
//!
//! A pixel integrates over its area and over the lens aperture: sample s of pixel p gets
//! a stratified point on the aperture (a thin lens focused at the rig's focus distance)
//! and a jittered point on the pixel. Lens distortion is rendered physically: the pixel
//! at distorted position x receives the light of the undistorted direction
//! `undistort(x)`, so the image shows exactly the distortion the rig declares. Random
//! numbers are seeded by (seed, camera, pixel), never by thread.

use hemicam_core::camera::Intrinsics;
use hemicam_core::image::{equirect, Image, Rgb};
use hemicam_core::rig::{Camera, CameraRole, Rig};
use hemicam_core::Pose;
use nalgebra::{Point2, Point3, Vector2, Vector3};
use rayon::prelude::*;

use crate::rng::{concentric_disk_fast, Rng};
use crate::scene::{Illumination, Scene, World};
use crate::trace::PrismTracer;

/// Sensor noise in electrons: shot noise from the signal, plus read noise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Noise {
    /// Electrons at radiance 1.0 (the full-scale signal).
    pub full_well_e: f32,
    /// Read noise standard deviation (electrons).
    pub read_noise_e: f32,
}

impl Default for Noise {
    /// A small CCD like the prototype's: 10 000 e⁻ full scale, 12 e⁻ read noise.
    fn default() -> Self {
        Noise {
            full_well_e: 10_000.0,
            read_noise_e: 12.0,
        }
    }
}

/// How to render.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderSettings {
    /// Samples per pixel (≥ 1).
    pub samples: u32,
    /// Seed of every random number.
    pub seed: u64,
    /// Use the rig's apertures (thin lens); `false` renders pinholes.
    pub thin_lens: bool,
    /// Multiply radiance by this before the sensor.
    pub exposure: f32,
    /// Natural cos⁴ vignetting.
    pub vignetting: bool,
    /// Sensor noise, if any.
    pub noise: Option<Noise>,
    /// Put the rig's prism in the scene (`false`: a bare camera, for checkerboards).
    pub with_prism: bool,
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            samples: 64,
            seed: 0,
            thin_lens: true,
            exposure: 1.0,
            vignetting: false,
            noise: None,
            with_prism: true,
        }
    }
}

/// One camera's render.
#[derive(Clone, Debug)]
pub struct CameraImage {
    /// Linear radiance at the sensor (after exposure, vignetting and noise).
    pub image: Image<Rgb>,
    /// True mixing ratio α: the fraction of the pixel's samples that reflect off the
    /// camera's own face (for the centre camera: that leave through the top opening).
    pub alpha: Image<f32>,
}

/// A lookup from pixel position to undistorted normalised coordinates, on a grid one
/// pixel wider than the image on every side, bilinearly interpolated in between.
struct Undistort {
    w: usize,
    grid: Vec<Vector2<f64>>,
    k: Intrinsics,
    inv_fx: f64,
    inv_fy: f64,
    identity: bool,
}

impl Undistort {
    fn new(k: &Intrinsics) -> Self {
        let identity = k.dist.is_none();
        let (w, h) = (k.width as usize + 3, k.height as usize + 3);
        let mut grid = Vec::new();
        if !identity {
            grid.reserve(w * h);
            for j in 0..h {
                for i in 0..w {
                    let px = Point2::new(i as f64 - 1.0, j as f64 - 1.0);
                    let d = Vector2::new((px.x - k.cx) / k.fx, (px.y - k.cy) / k.fy);
                    // Far outside a strongly distorting model's valid region the inverse
                    // may not exist; keep the distorted point there.
                    grid.push(k.dist.undistort(d).unwrap_or(d));
                }
            }
        }
        Undistort {
            w,
            grid,
            k: *k,
            inv_fx: 1.0 / k.fx,
            inv_fy: 1.0 / k.fy,
            identity,
        }
    }

    #[inline]
    fn at(&self, x: f64, y: f64) -> Vector2<f64> {
        if self.identity {
            return Vector2::new((x - self.k.cx) * self.inv_fx, (y - self.k.cy) * self.inv_fy);
        }
        let gx = (x + 1.0).clamp(0.0, (self.w - 2) as f64);
        let gy = (y + 1.0).clamp(0.0, (self.grid.len() / self.w - 2) as f64);
        let (i, j) = (gx.floor() as usize, gy.floor() as usize);
        let (fx, fy) = (gx - i as f64, gy - j as f64);
        let g = |i: usize, j: usize| self.grid[j * self.w + i];
        let top = g(i, j) * (1.0 - fx) + g(i + 1, j) * fx;
        let bottom = g(i, j + 1) * (1.0 - fx) + g(i + 1, j + 1) * fx;
        top * (1.0 - fy) + bottom * fy
    }
}

/// Generates the camera rays of one camera.
struct RayGen<'a> {
    undistort: Undistort,
    pose: Pose,
    cam: &'a Camera,
    aperture_radius: f64,
    thin_lens: bool,
}

impl<'a> RayGen<'a> {
    fn new(cam: &'a Camera, thin_lens: bool) -> Self {
        RayGen {
            undistort: Undistort::new(&cam.intrinsics),
            pose: cam.rig_from_cam,
            cam,
            aperture_radius: 0.5 * cam.lens.aperture_mm,
            thin_lens: thin_lens && cam.lens.aperture_mm > 0.0,
        }
    }

    /// Ray (rig frame) for pixel position (x, y) and aperture point (lu, lv) ∈ [0,1)².
    #[inline]
    /// The direction is not normalised: nothing downstream needs it to be.
    fn ray(&self, x: f64, y: f64, lu: f64, lv: f64) -> (Point3<f64>, Vector3<f64>, Vector3<f64>) {
        let n = self.undistort.at(x, y);
        let chief = Vector3::new(n.x, n.y, 1.0);
        let (o_cam, d_cam) = if self.thin_lens {
            let (dx, dy) = concentric_disk_fast(lu, lv);
            let lens = Vector3::new(dx * self.aperture_radius, dy * self.aperture_radius, 0.0);
            // Every ray through the pixel meets the chief ray on the plane of focus.
            let focus = chief * self.cam.lens.focus_mm;
            (lens, focus - lens)
        } else {
            (Vector3::zeros(), chief)
        };
        let o = Point3::from(self.pose.rotation * o_cam + self.pose.translation);
        let d = self.pose.rotation * d_cam;
        (o, d, chief)
    }
}

/// Whether a path counts as "via the camera's own mirror" for α.
#[inline]
fn own_path(role: CameraRole, path: &crate::trace::Path) -> bool {
    match role {
        CameraRole::Centre => path.through_opening,
        CameraRole::Side { face } => path.mirror == Some(face) && !path.matte,
    }
}

/// Radiance of a finished path.
#[inline]
fn path_radiance(
    world: &Prepared,
    role: CameraRole,
    path: &crate::trace::Path,
    reflectance: f32,
) -> Rgb {
    match world {
        Prepared::Scene(scene) => scene_path_radiance(scene, path, reflectance),
        Prepared::Calibration(ill) => {
            if path.matte {
                return [0.0; 3];
            }
            let own = own_path(role, path);
            let (level, lit) = match *ill {
                Illumination::MirrorLight { level } | Illumination::AlphaMirror { level } => {
                    (level, own)
                }
                Illumination::AlphaDirect { level } => (level, !own),
            };
            if !lit {
                return [0.0; 3];
            }
            let l = if path.mirror.is_some() {
                level * reflectance
            } else {
                level
            };
            [l; 3]
        }
    }
}

/// Radiance of a finished path in an ordinary scene.
#[inline]
fn scene_path_radiance(
    scene: &crate::scene::PreparedScene<'_>,
    path: &crate::trace::Path,
    reflectance: f32,
) -> Rgb {
    const MATTE: f32 = 0.01; // the black-anodised body
    if path.matte {
        return [MATTE * 0.5; 3];
    }
    let c = scene.radiance(&path.origin, &path.dir);
    if path.mirror.is_some() {
        [c[0] * reflectance, c[1] * reflectance, c[2] * reflectance]
    } else {
        c
    }
}

/// A world ready for ray queries.
enum Prepared<'a> {
    Scene(crate::scene::PreparedScene<'a>),
    Calibration(Illumination),
}

impl World {
    fn prepare(&self) -> Prepared<'_> {
        match self {
            World::Scene(s) => Prepared::Scene(s.prepare()),
            World::Calibration(i) => Prepared::Calibration(*i),
        }
    }
}

/// Renders camera `index` of `rig` looking at `world`.
pub fn render_camera(
    rig: &Rig,
    index: usize,
    world: &World,
    settings: &RenderSettings,
) -> CameraImage {
    render_camera_with_progress(rig, index, world, settings, &|_| {})
}

/// Renders a camera, with progress reported through `progress(rows_done)`.
pub fn render_camera_with_progress(
    rig: &Rig,
    index: usize,
    world: &World,
    settings: &RenderSettings,
    progress: &(dyn Fn(u32) + Sync),
) -> CameraImage {
    let tracer = PrismTracer::new(&rig.prism);
    render_with(
        &rig.cameras[index],
        index,
        Some(&tracer).filter(|_| settings.with_prism),
        world,
        settings,
        Some(progress),
    )
}

/// Where a pixel's samples fall on the aperture (lu, lv in the unit square) and within
/// the pixel (jx, jy in −½…½): stratified in each pair of dimensions, with the pixel's
/// strata shuffled against the aperture's per pixel so that no aperture stratum is tied
/// to a pixel stratum (each sample is uniform over all four dimensions, so the pixel's
/// mean is unbiased). A square count fills a √n × √n grid in each pair; any other count
/// is Latin-hypercube stratified (each axis in n strata), because a partial grid would
/// leave a corner of the aperture unsampled and shift every defocused image toward it.
/// One sample takes the pixel's centre.
struct Strata {
    n: u32,
    /// √n where n is a square, else 0.
    side: u32,
    /// The aperture's row stratum of sample k (Latin hypercube only).
    lens_rows: Vec<u32>,
    /// The pixel's stratum of sample k: its grid cell, or its column stratum.
    pixel: Vec<u32>,
    /// The pixel's row stratum of sample k (Latin hypercube only).
    pixel_rows: Vec<u32>,
}

impl Strata {
    fn new(n: u32) -> Self {
        let root = (n as f64).sqrt().round() as u32;
        let side = if root * root == n { root } else { 0 };
        let all = || (0..n).collect::<Vec<u32>>();
        let lhs = side == 0;
        Strata {
            n,
            side,
            lens_rows: if lhs { all() } else { Vec::new() },
            pixel: if n > 1 { all() } else { Vec::new() },
            pixel_rows: if lhs { all() } else { Vec::new() },
        }
    }

    /// New pairings for the next pixel.
    fn shuffle(&mut self, rng: &mut Rng) {
        rng.shuffle(&mut self.pixel);
        rng.shuffle(&mut self.lens_rows);
        rng.shuffle(&mut self.pixel_rows);
    }

    /// Sample k's [lu, lv, jx, jy].
    #[inline]
    fn sample(&self, k: u32, rng: &mut Rng) -> [f64; 4] {
        let (lu, lv, jx, jy);
        if self.side > 0 {
            let inv = 1.0 / self.side as f64;
            lu = ((k % self.side) as f64 + rng.uniform()) * inv;
            lv = ((k / self.side) as f64 + rng.uniform()) * inv;
            if self.n == 1 {
                (jx, jy) = (0.0, 0.0);
            } else {
                let c = self.pixel[k as usize];
                jx = ((c % self.side) as f64 + rng.uniform()) * inv - 0.5;
                jy = ((c / self.side) as f64 + rng.uniform()) * inv - 0.5;
            }
        } else {
            let inv = 1.0 / self.n as f64;
            let k = k as usize;
            lu = (k as f64 + rng.uniform()) * inv;
            lv = (self.lens_rows[k] as f64 + rng.uniform()) * inv;
            jx = (self.pixel[k] as f64 + rng.uniform()) * inv - 0.5;
            jy = (self.pixel_rows[k] as f64 + rng.uniform()) * inv - 0.5;
        }
        [lu, lv, jx, jy]
    }
}

fn render_with(
    cam: &Camera,
    index: usize,
    tracer: Option<&PrismTracer>,
    world: &World,
    settings: &RenderSettings,
    progress: Option<&(dyn Fn(u32) + Sync)>,
) -> CameraImage {
    let (w, h) = (cam.intrinsics.width, cam.intrinsics.height);
    let gen = RayGen::new(cam, settings.thin_lens);
    let samples = settings.samples.max(1);
    let reflectance = tracer.map(|t| t.reflectance).unwrap_or(1.0);
    // The camera's photometric model, linear part (the response is the encoder's:
    // [`encode_camera`]): exposure × white balance, and the fall-off — cos⁴ averaged
    // over the pixel's chief rays, the polynomial at the pixel's centre.
    let photo = &cam.photometric;
    let cos4_on = settings.vignetting || photo.vignetting.cos4;
    let poly = hemicam_core::photometric::Vignetting {
        cos4: false,
        ..photo.vignetting
    };
    let channel_gain = [photo.gain(0), photo.gain(1), photo.gain(2)];
    let world = world.prepare();
    let mut pixels = vec![[0.0f32; 3]; (w * h) as usize];
    let mut alpha = vec![0.0f32; (w * h) as usize];
    pixels
        .par_chunks_mut(w as usize)
        .zip(alpha.par_chunks_mut(w as usize))
        .enumerate()
        .for_each(|(y, (row, arow))| {
            let mut strata = Strata::new(samples);
            for x in 0..w as usize {
                let pixel_index = (y * w as usize + x) as u64;
                let mut rng = Rng::new(settings.seed, index as u64, pixel_index);
                strata.shuffle(&mut rng);
                let mut sum = [0.0f64; 3];
                let mut own = 0u32;
                let mut cos4 = 0.0;
                for k in 0..samples {
                    let [lu, lv, jx, jy] = strata.sample(k, &mut rng);
                    let (o, d, chief) = gen.ray(x as f64 + jx, y as f64 + jy, lu, lv);
                    if cos4_on {
                        let c2 = 1.0 / chief.norm_squared();
                        cos4 += c2 * c2;
                    }
                    let path = match tracer {
                        Some(t) => t.follow(o, d),
                        None => crate::trace::Path {
                            origin: o,
                            dir: d,
                            mirror: None,
                            matte: false,
                            through_opening: true,
                        },
                    };
                    if own_path(cam.role, &path) {
                        own += 1;
                    }
                    let c = path_radiance(&world, cam.role, &path, reflectance);
                    sum[0] += c[0] as f64;
                    sum[1] += c[1] as f64;
                    sum[2] += c[2] as f64;
                }
                let inv = 1.0 / samples as f64;
                let mut gain = settings.exposure as f64;
                if cos4_on {
                    gain *= cos4 * inv;
                }
                if !poly.is_none() {
                    let n = gen.undistort.at(x as f64, y as f64);
                    gain *= poly.factor(n.norm_squared());
                }
                let mut c = [
                    (sum[0] * inv * gain * channel_gain[0]) as f32,
                    (sum[1] * inv * gain * channel_gain[1]) as f32,
                    (sum[2] * inv * gain * channel_gain[2]) as f32,
                ];
                if let Some(noise) = settings.noise {
                    let mut nrng =
                        Rng::new(settings.seed ^ 0x006e_6f69_7365, index as u64, pixel_index);
                    for v in &mut c {
                        let e = (*v * noise.full_well_e).max(0.0) as f64;
                        let sigma = (e + (noise.read_noise_e as f64).powi(2)).sqrt();
                        *v = ((e + sigma * nrng.normal()) / noise.full_well_e as f64) as f32;
                    }
                }
                row[x] = c;
                arow[x] = own as f32 * inv as f32;
            }
            if let Some(p) = progress {
                p(1);
            }
        });
    CameraImage {
        image: Image {
            width: w,
            height: h,
            data: pixels,
        },
        alpha: Image {
            width: w,
            height: h,
            data: alpha,
        },
    }
}

/// The 8-bit codes a camera writes for its linear sensor image: its response curve
/// (the linear gains of its photometric model are already in the render).
pub fn encode_camera(cam: &Camera, image: &Image<Rgb>) -> Image<[u8; 3]> {
    let r = &cam.photometric.response;
    image.map(|c| {
        [
            r.encode8(c[0] as f64),
            r.encode8(c[1] as f64),
            r.encode8(c[2] as f64),
        ]
    })
}

/// [`encode_camera`] as interleaved RGB8, the layout a stitcher takes.
pub fn encode_camera_rgb8(cam: &Camera, image: &Image<Rgb>) -> Vec<u8> {
    encode_camera(cam, image)
        .data
        .into_iter()
        .flatten()
        .collect()
}

/// What every camera of `rig` records of `world`: rendered and encoded with its
/// response, interleaved RGB8 per camera (the frames a stitcher takes).
pub fn record_frames(rig: &Rig, world: &World, settings: &RenderSettings) -> Vec<Vec<u8>> {
    (0..rig.cameras.len())
        .map(|k| {
            encode_camera_rgb8(
                &rig.cameras[k],
                &render_camera(rig, k, world, settings).image,
            )
        })
        .collect()
}

/// Exactly what [`render_camera`] records at one pinhole sample per pixel (no vignetting,
/// no noise), for single pixels: the live simulator re-renders only the pixels a moving
/// object can reach.
pub(crate) struct PinholePixels<'a> {
    gen: RayGen<'a>,
    tracer: PrismTracer,
    exposure: f64,
}

impl<'a> PinholePixels<'a> {
    pub(crate) fn new(cam: &'a Camera, rig: &Rig, exposure: f32) -> Self {
        PinholePixels {
            gen: RayGen::new(cam, false),
            tracer: PrismTracer::new(&rig.prism),
            exposure: exposure as f64,
        }
    }

    /// The path of pixel (x, y)'s centre ray.
    #[inline]
    pub(crate) fn path(&self, x: u32, y: u32) -> crate::trace::Path {
        let (o, d, _) = self.gen.ray(x as f64, y as f64, 0.5, 0.5);
        self.tracer.follow(o, d)
    }

    /// Distance to the nearest object of `scene` along a path (∞ when none, or on
    /// the matte body).
    #[inline]
    pub(crate) fn hit_distance(
        &self,
        scene: &crate::scene::PreparedScene<'_>,
        path: &crate::trace::Path,
    ) -> f64 {
        if path.matte {
            return f64::INFINITY;
        }
        scene
            .hit(&path.origin, &path.dir)
            .map_or(f64::INFINITY, |h| h.0)
    }

    /// Linear radiance after exposure of a path that meets an object of `scene` nearer
    /// than `limit`, as the renderer computes it; `None` otherwise.
    #[inline]
    pub(crate) fn radiance_if_nearer(
        &self,
        scene: &crate::scene::PreparedScene<'_>,
        path: &crate::trace::Path,
        limit: f64,
    ) -> Option<Rgb> {
        if path.matte {
            return None;
        }
        let (t, mut c) = scene.hit(&path.origin, &path.dir)?;
        if t >= limit {
            return None;
        }
        if path.mirror.is_some() {
            let r = self.tracer.reflectance;
            c = [c[0] * r, c[1] * r, c[2] * r];
        }
        Some([
            (c[0] as f64 * self.exposure) as f32,
            (c[1] as f64 * self.exposure) as f32,
            (c[2] as f64 * self.exposure) as f32,
        ])
    }
}

/// Renders a bare camera (no prism) at `world_from_cam` with the given intrinsics:
/// for checkerboard views and for the pinhole-at-O known-answer tests.
pub fn render_bare(
    intrinsics: &Intrinsics,
    world_from_cam: Pose,
    scene: &Scene,
    settings: &RenderSettings,
) -> Image<Rgb> {
    let cam = Camera {
        name: "bare".into(),
        role: CameraRole::Centre,
        intrinsics: *intrinsics,
        lens: hemicam_core::rig::Lens {
            pixel_pitch_mm: 0.005,
            aperture_mm: 0.0,
            focus_mm: 1000.0,
        },
        rig_from_cam: world_from_cam,
        alpha_map: None,
        intrinsics_sd_px: None,
        direct_map: None,
        photometric: hemicam_core::photometric::Photometric::IDEAL,
    };
    let s = RenderSettings {
        thin_lens: false,
        with_prism: false,
        ..settings.clone()
    };
    render_with(&cam, 0, None, &World::Scene(scene.clone()), &s, None).image
}

/// The ideal panorama from O: what a perfect single-viewpoint camera would record, as
/// an equirectangular image (row 0 the zenith). `samples` per axis per pixel.
pub fn truth_panorama(scene: &Scene, width: u32, samples_per_axis: u32) -> Image<Rgb> {
    truth_panorama_rows(scene, width, width / 2, samples_per_axis)
}

/// The first `rows` rows (from the zenith) of [`truth_panorama`]: the truth on the
/// grid of an equirect that stops above the nadir, such as a rig's field of view.
pub fn truth_panorama_rows(
    scene: &Scene,
    width: u32,
    rows: u32,
    samples_per_axis: u32,
) -> Image<Rgb> {
    let height = width / 2;
    let rows = rows.min(height);
    let n = samples_per_axis.max(1);
    let o = Point3::origin();
    let scene = scene.prepare();
    // The azimuths' sines and cosines, per column and sample: the same for every row.
    let columns: Vec<(f64, f64)> = (0..width as usize)
        .flat_map(|x| {
            (0..n).map(move |i| {
                equirect::azimuth_trig((x as f64 + (i as f64 + 0.5) / n as f64) / width as f64)
            })
        })
        .collect();
    let mut data = vec![[0.0f32; 3]; (width * rows) as usize];
    data.par_chunks_mut(width as usize)
        .enumerate()
        .for_each(|(y, row)| {
            let elevations: Vec<(f64, f64)> = (0..n)
                .map(|j| {
                    equirect::elevation_trig(
                        (y as f64 + (j as f64 + 0.5) / n as f64) / height as f64,
                    )
                })
                .collect();
            for (x, px) in row.iter_mut().enumerate() {
                let mut sum = [0.0f64; 3];
                for &el in &elevations {
                    for &az in &columns[x * n as usize..(x + 1) * n as usize] {
                        let d = equirect::dir_from_trig(az, el);
                        let c = scene.radiance(&o, &d);
                        for k in 0..3 {
                            sum[k] += c[k] as f64;
                        }
                    }
                }
                let inv = 1.0 / (n * n) as f64;
                *px = [
                    (sum[0] * inv) as f32,
                    (sum[1] * inv) as f32,
                    (sum[2] * inv) as f32,
                ];
            }
        });
    Image {
        width,
        height: rows,
        data,
    }
}

/// The rays a camera pixel's centre sends, through a pinhole, after the prism: used by
/// tests and by stitching checks to know exactly where a pixel looks.
pub fn pixel_path(rig: &Rig, index: usize, x: f64, y: f64) -> crate::trace::Path {
    let cam = &rig.cameras[index];
    let gen = RayGen::new(cam, false);
    let (o, d, _) = gen.ray(x, y, 0.5, 0.5);
    let mut path = PrismTracer::new(&rig.prism).follow(o, d.normalize());
    path.dir = path.dir.normalize();
    path
}
