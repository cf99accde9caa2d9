//! Quality figures against a ground truth: WS-PSNR for equirectangular images (each
//! row weighted by the cosine of its latitude, so the stretched polar rows count for
//! what they cover) and plain PSNR for other pixel sets.

/// WS-PSNR (dB) between two 8-bit RGB equirectangular images of `width × height`
/// covering elevations from `top` to `bottom` (radians), over the pixels where
/// `mask` is true.
pub fn ws_psnr(
    a: &[u8],
    b: &[u8],
    width: u32,
    height: u32,
    top: f64,
    bottom: f64,
    mask: &dyn Fn(usize) -> bool,
) -> f64 {
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for y in 0..height as usize {
        let el = top - (y as f64 + 0.5) / height as f64 * (top - bottom);
        let w = el.cos().max(0.0);
        for x in 0..width as usize {
            let i = y * width as usize + x;
            if !mask(i) {
                continue;
            }
            for c in 0..3 {
                let d = a[3 * i + c] as f64 - b[3 * i + c] as f64;
                num += w * d * d;
                den += w;
            }
        }
    }
    psnr_from_mse(num / den.max(1e-300))
}

/// WS-PSNR (dB) of equirectangular panorama `a` against `b`, both the size of
/// `table`'s output for `projection`, over the pixels the table covers.
///
/// # Panics
/// If `projection` is not equirectangular.
pub fn equirect_ws_psnr(
    table: &crate::RemapTable,
    projection: &crate::Projection,
    a: &[u8],
    b: &[u8],
) -> f64 {
    let crate::Projection::Equirect {
        width,
        height,
        min_elevation,
    } = *projection
    else {
        panic!("WS-PSNR needs an equirectangular projection, not {projection:?}");
    };
    ws_psnr(
        a,
        b,
        width,
        height,
        std::f64::consts::FRAC_PI_2,
        min_elevation,
        &|i| table.covered(i),
    )
}

/// PSNR (dB) over the pixels where `mask` is true.
pub fn psnr(a: &[u8], b: &[u8], mask: &dyn Fn(usize) -> bool) -> f64 {
    let (mut num, mut n) = (0.0f64, 0usize);
    for i in 0..a.len() / 3 {
        if !mask(i) {
            continue;
        }
        for c in 0..3 {
            let d = a[3 * i + c] as f64 - b[3 * i + c] as f64;
            num += d * d;
            n += 1;
        }
    }
    psnr_from_mse(num / n.max(1) as f64)
}

fn psnr_from_mse(mse: f64) -> f64 {
    if mse <= 0.0 {
        f64::INFINITY
    } else {
        10.0 * (255.0 * 255.0 / mse).log10()
    }
}

/// Output pixels of `table` within `r` px of a boundary between two cameras' cells
/// (equirectangular tables wrap around in x).
pub fn seam_mask(table: &crate::RemapTable, r: i64) -> Vec<bool> {
    use crate::remap::NO_CAMERA;
    let (w, h) = (table.width() as i64, table.height() as i64);
    let cam = |x: i64, y: i64| table.taps()[(y * w + x.rem_euclid(w)) as usize].camera;
    (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let c = cam(x, y);
            c != NO_CAMERA
                && (-r..=r).any(|dy| {
                    (-r..=r).any(|dx| {
                        let yy = y + dy;
                        yy >= 0 && yy < h && {
                            let o = cam(x + dx, yy);
                            o != c && o != NO_CAMERA
                        }
                    })
                })
        })
        .collect()
}

/// Output pixels of `table` whose main source pixel has a mixing ratio strictly between
/// 0.02 and 0.98 in its camera's map: the mixing bands, as the panorama shows them.
pub fn band_mask(
    table: &crate::RemapTable,
    alphas: &[&hemicam_core::image::Image<f32>],
) -> Vec<bool> {
    table
        .taps()
        .iter()
        .map(|t| {
            t.camera != crate::remap::NO_CAMERA && {
                let a = alphas[t.camera as usize].data[t.index as usize];
                a > 0.02 && a < 0.98
            }
        })
        .collect()
}

/// CIEDE2000 colour differences across the cell boundaries.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeamColour {
    /// Per seam (pair of cameras), the ΔE₀₀ between the mean colours (in CIELAB) of the
    /// two sides' last pixels, averaged over seams weighted by their length: how much
    /// one cell differs from its neighbour in brightness and colour, whatever the scene
    /// does across the boundary.
    pub sides: f64,
    /// The mean ΔE₀₀ of every pair of adjacent pixels across a boundary (scene detail
    /// that crosses a seam counts too).
    pub pairs: f64,
    /// Pairs of pixels.
    pub pair_count: usize,
    /// Seams (pairs of cameras that share a boundary).
    pub seams: usize,
}

/// Visits every pair of horizontally or vertically adjacent covered output pixels whose
/// cameras differ (the last pixels of each cell; across a gap no camera sees, the
/// readings on either side of its fill, up to 4 px of it): `visit(i, j, c, o)` with the
/// two pixels and their cameras. Equirect tables wrap around in x when `wrap`.
fn seam_pairs(table: &crate::RemapTable, wrap: bool, mut visit: impl FnMut(usize, usize, u8, u8)) {
    use crate::remap::NO_CAMERA;
    let (w, h) = (table.width() as i64, table.height() as i64);
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            let c = table.seen_camera(i);
            if c == NO_CAMERA {
                continue;
            }
            for (dx, dy) in [(1i64, 0i64), (0, 1)] {
                let mut step = 1;
                let j = loop {
                    let (nx, ny) = (x + dx * step, y + dy * step);
                    if ny >= h || (!wrap && nx >= w) {
                        break None;
                    }
                    let j = (ny * w + nx.rem_euclid(w)) as usize;
                    let filled = table.covered(j) && table.seen_camera(j) == NO_CAMERA;
                    if !filled || step == 5 {
                        break Some(j);
                    }
                    step += 1;
                };
                let Some(j) = j else { continue };
                let o = table.seen_camera(j);
                if o != NO_CAMERA && o != c {
                    visit(i, j, c, o);
                }
            }
        }
    }
}

fn lab_at(rgb: &[u8], i: usize) -> lab::Lab {
    lab::Lab::from_rgb(&[rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]])
}

/// Per seam (the lower camera first), the sums of the CIELAB values of its lower
/// camera's side and of its higher camera's side in `rgb`, and the count of pairs.
type SeamSides = std::collections::BTreeMap<(u8, u8), ([f64; 3], [f64; 3], usize)>;

fn add_side(e: &mut ([f64; 3], [f64; 3], usize), lo: lab::Lab, hi: lab::Lab) {
    for (acc, l) in [(&mut e.0, lo), (&mut e.1, hi)] {
        acc[0] += l.l as f64;
        acc[1] += l.a as f64;
        acc[2] += l.b as f64;
    }
    e.2 += 1;
}

fn mean_lab(s: &[f64; 3], count: usize, shift: [f64; 3]) -> lab::Lab {
    let n = count.max(1) as f64;
    lab::Lab {
        l: (s[0] / n + shift[0]) as f32,
        a: (s[1] / n + shift[1]) as f32,
        b: (s[2] / n + shift[2]) as f32,
    }
}

/// The colour differences across every cell boundary of a stitched panorama: over each
/// pair of adjacent pixels of two cameras (see [`seam_pairs`]).
pub fn seam_delta_e(table: &crate::RemapTable, rgb: &[u8], wrap: bool) -> SeamColour {
    let (mut sum, mut n) = (0.0f64, 0usize);
    let mut seams = SeamSides::new();
    seam_pairs(table, wrap, |i, j, c, o| {
        let (li, lj) = (lab_at(rgb, i), lab_at(rgb, j));
        sum += delta_e::DE2000::new(li, lj) as f64;
        n += 1;
        let (lo, hi) = if c < o { (li, lj) } else { (lj, li) };
        add_side(seams.entry((c.min(o), c.max(o))).or_default(), lo, hi);
    });
    let (mut sides, mut weight) = (0.0f64, 0usize);
    for (a, b, count) in seams.values() {
        let de = delta_e::DE2000::new(mean_lab(a, *count, [0.0; 3]), mean_lab(b, *count, [0.0; 3]));
        sides += de as f64 * *count as f64;
        weight += count;
    }
    SeamColour {
        sides: sides / weight.max(1) as f64,
        pairs: sum / n.max(1) as f64,
        pair_count: n,
        seams: seams.len(),
    }
}

/// How much the two sides of the seams differ in brightness and colour beyond what
/// `reference` (the scene's truth on the same grid, interleaved sRGB8) shows at the same
/// pixels: per seam, the sides' mean colours in CIELAB are each moved by half the
/// reference's step across the seam, towards each other, and the ΔE₀₀ between them is
/// averaged over the seams weighted by their length. Where the scene itself changes
/// across a boundary (a wall's edge along a seam) [`SeamColour::sides`] counts that too;
/// this counts only what the cameras and the stitch add (0 for a panorama equal to the
/// reference).
pub fn seam_delta_e_beyond(
    table: &crate::RemapTable,
    rgb: &[u8],
    reference: &[u8],
    wrap: bool,
) -> f64 {
    let (mut got, mut truth) = (SeamSides::new(), SeamSides::new());
    seam_pairs(table, wrap, |i, j, c, o| {
        let (lo, hi) = if c < o { (i, j) } else { (j, i) };
        let key = (c.min(o), c.max(o));
        add_side(
            got.entry(key).or_default(),
            lab_at(rgb, lo),
            lab_at(rgb, hi),
        );
        add_side(
            truth.entry(key).or_default(),
            lab_at(reference, lo),
            lab_at(reference, hi),
        );
    });
    let (mut sides, mut weight) = (0.0f64, 0usize);
    for (key, (a, b, count)) in &got {
        let (ta, tb, _) = &truth[key];
        let n = *count as f64;
        // Half the reference's step, lower side minus higher side.
        let half: [f64; 3] = std::array::from_fn(|k| (ta[k] - tb[k]) / n / 2.0);
        let de = delta_e::DE2000::new(
            mean_lab(a, *count, half.map(|d| -d)),
            mean_lab(b, *count, half),
        );
        sides += de as f64 * n;
        weight += count;
    }
    sides / weight.max(1) as f64
}

/// One stitched panorama's figures against the truth, as the demo and the tests report
/// them: WS-PSNR over the covered pixels, PSNR in the mixing bands and around the seams.
pub struct AgainstTruth<'a> {
    table: &'a crate::RemapTable,
    projection: &'a crate::Projection,
    truth: &'a [u8],
    band: Vec<bool>,
    seams: Vec<bool>,
}

impl<'a> AgainstTruth<'a> {
    /// Scores outputs of `table` (an equirect of `projection`) against `truth`
    /// (interleaved sRGB8): the bands are the pixels whose source has a true α inside
    /// (0.02, 0.98) ([`band_mask`]), the seams the pixels within `seam_px` of a cell
    /// boundary ([`seam_mask`]).
    pub fn new(
        table: &'a crate::RemapTable,
        projection: &'a crate::Projection,
        truth: &'a [u8],
        true_alpha: &[&hemicam_core::image::Image<f32>],
        seam_px: i64,
    ) -> Self {
        AgainstTruth {
            table,
            projection,
            truth,
            band: band_mask(table, true_alpha),
            seams: seam_mask(table, seam_px),
        }
    }

    /// WS-PSNR of `img` over the covered pixels (dB).
    pub fn ws(&self, img: &[u8]) -> f64 {
        equirect_ws_psnr(self.table, self.projection, img, self.truth)
    }

    /// PSNR of `img` in the mixing bands (dB).
    pub fn band(&self, img: &[u8]) -> f64 {
        psnr(img, self.truth, &|i| self.band[i])
    }

    /// PSNR of `img` around the seams (dB).
    pub fn seam(&self, img: &[u8]) -> f64 {
        psnr(img, self.truth, &|i| self.seams[i])
    }

    /// Which output pixels are in the bands.
    pub fn band_mask(&self) -> &[bool] {
        &self.band
    }

    /// Output pixels in the bands.
    pub fn band_pixels(&self) -> usize {
        self.band.iter().filter(|&&b| b).count()
    }
}

/// R = (PSNR_method − PSNR_off) / (PSNR_pinhole − PSNR_off) in the bands: the share of
/// the loss to mixing that a compensation method wins back (1: all of it).
pub fn recovered(method_db: f64, off_db: f64, pinhole_db: f64) -> f64 {
    (method_db - off_db) / (pinhole_db - off_db)
}

#[cfg(test)]
mod tests {
    #[test]
    fn seams_beyond_the_reference_count_only_what_differs_from_it() {
        let rig = hemicam_core::RigSpec::prototype().build().unwrap();
        let proj = crate::Projection::rig_equirect(&rig, 720);
        let table = crate::RemapTable::build(&rig, &proj);
        // A scene that steps at every boundary: each cell its own grey.
        let reference: Vec<u8> = (0..(table.width() * table.height()) as usize)
            .flat_map(|i| {
                let c = table.seen_camera(i);
                let v = if c == crate::remap::NO_CAMERA {
                    0
                } else {
                    60 + 20 * c
                };
                [v, v, v]
            })
            .collect();
        let stepped = super::seam_delta_e(&table, &reference, true);
        assert_eq!(stepped.seams, 12);
        assert!(stepped.sides > 5.0, "{}", stepped.sides);
        let same = super::seam_delta_e_beyond(&table, &reference, &reference, true);
        assert!(same < 1e-3, "{same}");
        // Camera 3 recorded 10 % brighter: its three seams show it.
        let brighter: Vec<u8> = reference
            .chunks_exact(3)
            .enumerate()
            .flat_map(|(i, p)| {
                let k = if table.seen_camera(i) == 3 { 1.1 } else { 1.0 };
                [p[0], p[1], p[2]].map(|v| (v as f64 * k).round() as u8)
            })
            .collect();
        let beyond = super::seam_delta_e_beyond(&table, &brighter, &reference, true);
        assert!(beyond > 0.5 && beyond < 5.0, "{beyond}");
    }

    #[test]
    fn ciede2000_matches_sharmas_test_data() {
        // Pairs 1 and 7 of Sharma, Wu and Dalal (2005), Table 1.
        for (a, b, want) in [
            ([50.0, 2.6772, -79.7751], [50.0, 0.0, -82.7485], 2.0425),
            ([50.0, 0.0, 0.0], [50.0, -1.0, 2.0], 2.3669),
        ] {
            let lab = |v: [f32; 3]| lab::Lab {
                l: v[0],
                a: v[1],
                b: v[2],
            };
            let got = delta_e::DE2000::new(lab(a), lab(b)) as f64;
            assert!((got - want).abs() < 1e-3, "{got} vs {want}");
        }
    }
}
