//! The design figures of paper §2 (Figs. 6a, 6b, 7a, 7b), as SVG and PNG.
//!
//! Text is rendered with DejaVu Sans, which ships with hemicam
//! (`assets/fonts/DejaVuSans.ttf`, Bitstream Vera licence), so the PNGs have their axis
//! labels on a machine without system fonts.

use std::path::{Path, PathBuf};
use std::sync::Once;

use hemicam_core::design;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::atomic::write_atomic;
use crate::IoError;

/// A filled star marker at `center` (plotters has no public type to return it by).
macro_rules! star {
    ($center:expr, $size:expr, $color:expr) => {
        EmptyElement::at($center) + Polygon::new(star_points($size), $color.filled())
    };
}

static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        for style in [
            FontStyle::Normal,
            FontStyle::Bold,
            FontStyle::Italic,
            FontStyle::Oblique,
        ] {
            // The font is compiled in and known to parse; a failure would only lose text.
            let _ = plotters::style::register_font("sans-serif", style, FONT);
        }
    });
}

const SIZE: (u32, u32) = (860, 600);

/// The design figures hemicam draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Figure {
    /// Fig. 6a: sensor utilisation R against tilt for N = 6, the optimum starred.
    Fig6a,
    /// Fig. 6b: D_H − d_H against tilt for N = 4…9; its zeros are the optimal tilts.
    Fig6b,
    /// Fig. 7a: the feasible slope interval of eq. (2) for each N.
    Fig7a,
    /// Fig. 7b: the overall vertical FOV for each N.
    Fig7b,
}

impl Figure {
    /// All figures, in the paper's order.
    pub const ALL: [Figure; 4] = [Figure::Fig6a, Figure::Fig6b, Figure::Fig7a, Figure::Fig7b];

    /// File stem.
    pub fn stem(self) -> &'static str {
        match self {
            Figure::Fig6a => "fig6a-utilization",
            Figure::Fig6b => "fig6b-width-mismatch",
            Figure::Fig7a => "fig7a-slope-interval",
            Figure::Fig7b => "fig7b-vertical-fov",
        }
    }

    /// Caption.
    pub fn caption(self) -> &'static str {
        match self {
            Figure::Fig6a => "Sensor utilisation vs. tilt, N = 6 (paper Fig. 6a)",
            Figure::Fig6b => "D_H − d_H vs. tilt, N = 4…9 (paper Fig. 6b)",
            Figure::Fig7a => "Feasible mirror slope per N (paper Fig. 7a)",
            Figure::Fig7b => "Overall vertical FOV per N (paper Fig. 7b)",
        }
    }
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;

fn series_color(i: usize) -> RGBColor {
    const C: [RGBColor; 6] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
    ];
    C[i % C.len()]
}

fn draw<DB: DrawingBackend>(fig: Figure, root: DrawingArea<DB, Shift>, aspect: f64) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let font = ("sans-serif", 22).into_font();
    let label = ("sans-serif", 18).into_font();
    match fig {
        Figure::Fig6a => {
            let n = 6;
            let pts: Vec<(f64, f64)> = (0..=900)
                .map(|i| {
                    let t = i as f64 * 0.1;
                    (
                        t,
                        100.0 * design::utilization_at_tilt(n, aspect, t.to_radians()),
                    )
                })
                .filter(|(_, r)| r.is_finite() && *r >= 0.0)
                .collect();
            let mut chart = ChartBuilder::on(&root)
                .caption(fig.caption(), font)
                .margin(20)
                .x_label_area_size(50)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..90.0, 0.0..80.0)?;
            chart
                .configure_mesh()
                .x_desc("tilt θ of the side camera (°)")
                .y_desc("sensor utilisation R (%)")
                .label_style(label.clone())
                .axis_desc_style(label.clone())
                .draw()?;
            chart
                .draw_series(LineSeries::new(pts, series_color(0).stroke_width(3)))?
                .label("R(θ), φ = 90° − θ")
                .legend(|(x, y)| {
                    PathElement::new([(x, y), (x + 24, y)], series_color(0).stroke_width(3))
                });
            if let Ok(opt) = design::optimal(n, aspect) {
                let p = (opt.tilt.to_degrees(), 100.0 * opt.utilization);
                chart
                    .draw_series(std::iter::once(star!(p, 12, RED)))?
                    .label(format!(
                        "optimum: θ = {:.1}°, R = {:.2} % (D_H = d_H)",
                        p.0, p.1
                    ))
                    .legend(|(x, y)| star!((x + 12, y), 8, RED));
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.9))
                .border_style(BLACK)
                .label_font(label)
                .position(SeriesLabelPosition::LowerRight)
                .draw()?;
        }
        Figure::Fig6b => {
            let mut chart = ChartBuilder::on(&root)
                .caption(fig.caption(), font)
                .margin(20)
                .x_label_area_size(50)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..180.0, -1.5..1.5)?;
            chart
                .configure_mesh()
                .x_desc("tilt θ of the side camera (°)")
                .y_desc("(D_H − d_H) / 2f")
                .label_style(label.clone())
                .axis_desc_style(label.clone())
                .draw()?;
            chart.draw_series(LineSeries::new(
                [(0.0, 0.0), (180.0, 0.0)],
                BLACK.stroke_width(1),
            ))?;
            for (i, n) in (4..=9).enumerate() {
                let pts: Vec<(f64, f64)> = (0..=1800)
                    .map(|j| {
                        let t = j as f64 * 0.1;
                        (t, design::width_mismatch(n, aspect, t.to_radians()))
                    })
                    .collect();
                let c = series_color(i);
                chart
                    .draw_series(LineSeries::new(pts, c.stroke_width(2)))?
                    .label(format!("N = {n}"))
                    .legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 24, y)], c.stroke_width(2))
                    });
                if let Some(t) = design::optimal_tilt(n, aspect) {
                    let t = t.to_degrees();
                    if t > 0.0 {
                        chart.draw_series(
                            [t, 180.0 - t].map(|x| Circle::new((x, 0.0), 5, c.filled())),
                        )?;
                    }
                }
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.9))
                .border_style(BLACK)
                .label_font(label)
                .position(SeriesLabelPosition::UpperLeft)
                .draw()?;
        }
        Figure::Fig7a => {
            let mut chart = ChartBuilder::on(&root)
                .caption(fig.caption(), font)
                .margin(20)
                .x_label_area_size(50)
                .y_label_area_size(70)
                .build_cartesian_2d(2.5..7.5, 40.0..160.0)?;
            chart
                .configure_mesh()
                .x_desc("number of faces N")
                .y_desc("mirror slope ψ (°)")
                .x_labels(5)
                .x_label_formatter(&|x| format!("{:.0}", x))
                .label_style(label.clone())
                .axis_desc_style(label.clone())
                .draw()?;
            chart
                .draw_series(LineSeries::new(
                    [(2.5, 90.0), (7.5, 90.0)],
                    BLACK.mix(0.5).stroke_width(1),
                ))?
                .label("ψ = 90°: prism")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 24, y)], BLACK.mix(0.5)));
            let mut lows = Vec::new();
            let mut highs = Vec::new();
            for n in 3..=7u32 {
                if let Some(t) = design::optimal_tilt(n, aspect) {
                    let (lo, hi) = design::slope_interval(t, std::f64::consts::FRAC_PI_2 - t);
                    let (lo, hi) = (lo.to_degrees(), hi.to_degrees());
                    let nf = n as f64;
                    let color = if lo < hi { series_color(0) } else { RED };
                    chart.draw_series(LineSeries::new(
                        [(nf, lo), (nf, hi)],
                        color.stroke_width(4),
                    ))?;
                    if lo >= hi {
                        chart.draw_series(std::iter::once(Text::new(
                            "infeasible: lower > upper",
                            (nf + 0.1, 0.5 * (lo + hi)),
                            label.clone().color(&RED),
                        )))?;
                    }
                    lows.push((nf, lo));
                    highs.push((nf, hi));
                }
            }
            chart
                .draw_series(lows.iter().map(|p| star!(*p, 11, RED)))?
                .label("lower limit (no self-occlusion)")
                .legend(|(x, y)| star!((x + 12, y), 8, RED));
            chart
                .draw_series(
                    highs
                        .iter()
                        .map(|p| Circle::new(*p, 8, BLUE.stroke_width(2))),
                )?
                .label("upper limit (no FOV gap)")
                .legend(|(x, y)| Circle::new((x + 12, y), 6, BLUE.stroke_width(2)));
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.9))
                .border_style(BLACK)
                .label_font(label)
                .position(SeriesLabelPosition::UpperRight)
                .draw()?;
        }
        Figure::Fig7b => {
            let pts: Vec<(f64, f64)> = (3..=7u32)
                .filter_map(|n| {
                    design::optimal_tilt(n, aspect)
                        .map(|t| (n as f64, 3.0 * (90.0 - t.to_degrees())))
                })
                .collect();
            let mut chart = ChartBuilder::on(&root)
                .caption(fig.caption(), font)
                .margin(20)
                .x_label_area_size(50)
                .y_label_area_size(70)
                .build_cartesian_2d(2.5..7.5, 0.0..320.0)?;
            chart
                .configure_mesh()
                .x_desc("number of faces N")
                .y_desc("overall vertical FOV Ω = 3(90° − θ) (°)")
                .x_labels(5)
                .x_label_formatter(&|x| format!("{:.0}", x))
                .label_style(label.clone())
                .axis_desc_style(label.clone())
                .draw()?;
            chart.draw_series(LineSeries::new(
                pts.clone(),
                series_color(0).stroke_width(2),
            ))?;
            chart.draw_series(
                pts.iter()
                    .map(|p| Circle::new(*p, 6, series_color(0).filled())),
            )?;
            chart.draw_series(pts.iter().map(|&(n, fov)| {
                Text::new(format!("{fov:.1}°"), (n + 0.08, fov + 8.0), label.clone())
            }))?;
        }
    }
    root.present()?;
    Ok(())
}

/// Pixel offsets of a five-pointed star of outer radius `size`.
fn star_points(size: i32) -> Vec<(i32, i32)> {
    (0..10)
        .map(|i| {
            let r = if i % 2 == 0 {
                size as f64
            } else {
                0.42 * size as f64
            };
            let a = std::f64::consts::PI * (i as f64 / 5.0) - std::f64::consts::FRAC_PI_2;
            ((r * a.cos()).round() as i32, (r * a.sin()).round() as i32)
        })
        .collect()
}

/// Draws one figure for sensor aspect `aspect` and writes `DIR/<stem>.svg` and
/// `DIR/<stem>.png`. Returns the two paths.
pub fn write_figure(fig: Figure, dir: &Path, aspect: f64) -> Result<[PathBuf; 2], IoError> {
    register_font();
    let svg_path = dir.join(format!("{}.svg", fig.stem()));
    let png_path = dir.join(format!("{}.png", fig.stem()));
    let plot_err = |path: &Path| {
        let path = path.to_path_buf();
        move |e: Box<dyn std::error::Error>| IoError::Plot {
            path,
            message: e.to_string(),
        }
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        draw(fig, root, aspect).map_err(plot_err(&svg_path))?;
    }
    let mut rgb = vec![0u8; (SIZE.0 * SIZE.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area();
        draw(fig, root, aspect).map_err(plot_err(&png_path))?;
    }
    let png = png_from_rgb(&rgb, SIZE.0, SIZE.1).map_err(|message| IoError::Image {
        path: png_path.clone(),
        message,
    })?;
    write_atomic(&svg_path, svg.as_bytes())?;
    write_atomic(&png_path, &png)?;
    Ok([svg_path, png_path])
}

/// PNG bytes of an 8-bit RGB buffer.
pub fn png_from_rgb(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>, String> {
    png_encode(rgb, width, height, image::ExtendedColorType::Rgb8)
}

/// PNG bytes of an 8-bit RGBA buffer (straight alpha).
pub fn png_from_rgba(rgba: &[u8], width: u32, height: u32) -> Result<Vec<u8>, String> {
    png_encode(rgba, width, height, image::ExtendedColorType::Rgba8)
}

fn png_encode(
    bytes: &[u8],
    width: u32,
    height: u32,
    color: image::ExtendedColorType,
) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(bytes, width, height, color)
        .map_err(|e| e.to_string())?;
    Ok(out)
}

use image::ImageEncoder;

/// A map over azimuth × elevation, for [`write_heatmap`].
pub struct Heatmap<'a> {
    /// Title above the map.
    pub title: &'a str,
    /// Columns: azimuth 0…360°.
    pub width: usize,
    /// Rows: from 90° elevation down to `min_elevation_deg`.
    pub height: usize,
    /// Lowest elevation (degrees).
    pub min_elevation_deg: f64,
    /// Values row by row; `None` is drawn as blind (hatched grey).
    pub values: &'a [Option<f64>],
    /// Colour scale.
    pub range: (f64, f64),
}

/// A perceptual blue → green → yellow scale (viridis' end points and middle).
fn scale_color(t: f64) -> RGBColor {
    const STOPS: [(f64, [f64; 3]); 5] = [
        (0.0, [68.0, 1.0, 84.0]),
        (0.25, [59.0, 82.0, 139.0]),
        (0.5, [33.0, 145.0, 140.0]),
        (0.75, [94.0, 201.0, 98.0]),
        (1.0, [253.0, 231.0, 37.0]),
    ];
    let t = t.clamp(0.0, 1.0);
    let i = STOPS.iter().rposition(|s| s.0 <= t).unwrap_or(0).min(3);
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let u = (t - a.0) / (b.0 - a.0);
    let c: Vec<u8> = (0..3)
        .map(|k| (a.1[k] + u * (b.1[k] - a.1[k])).round() as u8)
        .collect();
    RGBColor(c[0], c[1], c[2])
}

/// Draws a heat map with axes and a colour bar, as a PNG.
pub fn write_heatmap(path: &Path, map: &Heatmap) -> Result<(), IoError> {
    register_font();
    const W: u32 = 900;
    const H: u32 = 330;
    let mut rgb = vec![0u8; (W * H * 3) as usize];
    let err = |e: Box<dyn std::error::Error>| IoError::Plot {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (W, H)).into_drawing_area();
        draw_heatmap(root, map).map_err(err)?;
    }
    let png = png_from_rgb(&rgb, W, H).map_err(|message| IoError::Image {
        path: path.to_path_buf(),
        message,
    })?;
    write_atomic(path, &png)
}

fn draw_heatmap<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, map: &Heatmap) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (main, bar) = root.split_horizontally(780);
    let label = ("sans-serif", 15).into_font();
    let mut chart = ChartBuilder::on(&main)
        .caption(map.title, ("sans-serif", 19).into_font())
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..360.0, map.min_elevation_deg..90.0)?;
    let (lo, hi) = map.range;
    let dx = 360.0 / map.width as f64;
    let dy = (90.0 - map.min_elevation_deg) / map.height as f64;
    chart.draw_series((0..map.height).flat_map(|j| {
        (0..map.width).map(move |i| {
            let (x0, y1) = (i as f64 * dx, 90.0 - j as f64 * dy);
            let color = match map.values[j * map.width + i] {
                Some(v) => scale_color((v - lo) / (hi - lo).max(1e-12)).filled(),
                None => RGBColor(200, 200, 200).filled(),
            };
            Rectangle::new([(x0, y1 - dy), (x0 + dx, y1)], color)
        })
    }))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("azimuth (°)")
        .y_desc("elevation (°)")
        .x_labels(9)
        .label_style(label.clone())
        .axis_desc_style(label.clone())
        .draw()?;
    let mut cb = ChartBuilder::on(&bar)
        .margin_top(40)
        .margin_bottom(50)
        .margin_right(45)
        .y_label_area_size(0)
        .right_y_label_area_size(40)
        .build_cartesian_2d(0.0..1.0, lo..hi)?;
    let steps = 100;
    cb.draw_series((0..steps).map(|k| {
        let (a, b) = (
            lo + (hi - lo) * k as f64 / steps as f64,
            lo + (hi - lo) * (k + 1) as f64 / steps as f64,
        );
        Rectangle::new(
            [(0.0, a), (1.0, b)],
            scale_color(k as f64 / (steps - 1) as f64).filled(),
        )
    }))?;
    cb.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(6)
        .label_style(label.clone())
        .axis_desc_style(label)
        .draw()?;
    root.present()?;
    Ok(())
}
