//! `hemicam demo --quick`: the whole pipeline, its report and its summary.

mod common;
use common::{fails, hemicam, ok, pixels_differing};

use std::path::Path;

/// Every `src="…"` and `href="…"` of the report that is a relative path.
fn links(html: &str) -> Vec<String> {
    let mut out = Vec::new();
    for attr in ["src=\"", "href=\""] {
        let mut rest = html;
        while let Some(i) = rest.find(attr) {
            rest = &rest[i + attr.len()..];
            let end = rest.find('"').expect("closed attribute");
            let link = &rest[..end];
            if !link.starts_with("http") && !link.starts_with('#') {
                out.push(link.to_string());
            }
            rest = &rest[end..];
        }
    }
    out
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn quick_demo_writes_a_complete_report_whose_figures_follow_the_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let stdout = ok(&hemicam(&["demo", "--quick", "--out", "a"], d));
    assert!(
        stdout.contains("report") && stdout.contains("WS-PSNR"),
        "{stdout}"
    );
    let html = std::fs::read_to_string(d.join("a/report.html")).unwrap();
    let links = links(&html);
    assert!(links.len() >= 20, "only {} links", links.len());
    for l in &links {
        let p = d.join("a").join(l);
        assert!(p.is_file(), "report links to missing {l}");
        if l.ends_with(".png") || l.ends_with(".jpg") {
            let img = image::open(&p).unwrap_or_else(|e| panic!("{l}: {e}"));
            assert!(img.width() > 10 && img.height() > 10, "{l}");
        }
    }
    for section in [
        "Design",
        "Placement",
        "Panoramas",
        "uniformly",
        "Live video",
        "Photometry",
        "Timings",
    ] {
        assert!(html.contains(section), "no {section} section");
    }
    let a = summary(&d.join("a"));
    // The computed figures are plausible…
    let ws = a["panorama"]["ws_psnr_db_pinhole"].as_f64().unwrap();
    assert!(ws > 18.0 && ws < 60.0, "{ws}");
    let tilt = a["design"]["tilt_deg"].as_f64().unwrap();
    assert!((tilt - 40.897).abs() < 0.01, "{tilt}");
    let uni = &a["uniformity"];
    assert!(uni[0]["blind_fraction"].as_f64().unwrap() < 0.01);
    // The bands: every method's PSNR, and the unmixing winning more of the loss back
    // than eq. 15 on the lobby's sharp stripes.
    let bands = &a["panorama"]["bands"];
    for key in [
        "pinhole",
        "off",
        "paper",
        "unmix",
        "paper_true_alpha",
        "unmix_true_alpha",
    ] {
        let v = bands[key].as_f64().unwrap_or_else(|| panic!("bands.{key}"));
        assert!(v > 5.0 && v < 80.0, "bands.{key} = {v}");
    }
    let r = &a["panorama"]["recovered"];
    assert!(
        r["unmix"].as_f64().unwrap() > r["paper"].as_f64().unwrap() + 0.1,
        "{r}"
    );
    let blind = a["panorama"]["blind_fraction"].as_f64().unwrap();
    assert!(blind > 0.0 && blind < 0.02, "{blind}");
    // The live video: every frame written, the lobby's sphere moving between them.
    let v = &a["video"];
    assert_eq!(v["frames"], 30);
    assert_eq!(v["moving"], true);
    let frame = |k: u32| {
        image::open(d.join(format!("a/video/{k:06}.jpg")))
            .unwrap()
            .to_rgb8()
    };
    let (f0, f29) = (frame(0), frame(29));
    assert_eq!(f0.width() as u64, v["width"].as_u64().unwrap());
    let moved = pixels_differing(&f0, &f29, 60);
    assert!(moved > 100, "the live frames do not change: {moved}");
    // The mismatched cameras: calibrated from flats, their panorama matches the ideal
    // cameras' far better than uncorrected, and the seams agree.
    let p = &a["photometric"];
    let (before, after) = (
        p["ws_psnr_db_uncorrected"].as_f64().unwrap(),
        p["ws_psnr_db_corrected"].as_f64().unwrap(),
    );
    assert!(
        after > 45.0 && after > before + 15.0,
        "{before} → {after} dB"
    );
    assert!(
        p["seam_delta_e_corrected"].as_f64().unwrap()
            < p["seam_delta_e_uncorrected"].as_f64().unwrap()
    );
    // Beyond the scene's own step across the seams the calibrated cameras add no more
    // than ideal ones do.
    let beyond = |k: &str| {
        p[format!("seam_delta_e_beyond_truth_{k}")]
            .as_f64()
            .unwrap()
    };
    assert!(
        beyond("corrected") < beyond("ideal_cameras") + 0.3,
        "{} vs {}",
        beyond("corrected"),
        beyond("ideal_cameras")
    );
    assert!(
        p["auto_exposure"]["worst_gain_error_pct_after_10_frames"]
            .as_f64()
            .unwrap()
            < 2.0
    );
    // The knocked rig: the rotations found from its frames close the seams' tears and
    // bring the stitch nearer the one the knocked rig's true geometry gives.
    let dr = &a["drift"];
    let f = |k: &str| dr[k].as_f64().unwrap();
    assert!(
        f("seam_tears_px_after") < 0.6 * f("seam_tears_px_before"),
        "{dr}"
    );
    assert!(
        f("ws_psnr_db_updated_rig") > f("ws_psnr_db_calibrated_rig") + 3.0,
        "{dr}"
    );
    assert!(d.join("a/drift/before.png").exists() && d.join("a/drift/after.png").exists());
    // …and follow the inputs: a larger misplacement changes the placement figures and
    // the stitched panorama's.
    ok(&hemicam(
        &[
            "demo",
            "--quick",
            "--out",
            "b",
            "--perturb-mm",
            "2.5",
            "--seed",
            "11",
        ],
        d,
    ));
    let b = summary(&d.join("b"));
    for (section, key) in [
        ("placement", "before_mm_max"),
        ("placement", "after_mm_max"),
        ("panorama", "ws_psnr_db_mixing_off"),
        ("photometric", "ws_psnr_db_uncorrected"),
    ] {
        let (x, y) = (
            a[section][key].as_f64().unwrap(),
            b[section][key].as_f64().unwrap(),
        );
        assert!((x - y).abs() > 1e-6, "{section}.{key} unchanged: {x}");
    }
    assert!(
        b["placement"]["before_mm_max"].as_f64().unwrap()
            > a["placement"]["before_mm_max"].as_f64().unwrap()
    );
}

#[test]
fn demo_refuses_bad_input_and_leaves_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    fails(
        &hemicam(
            &[
                "demo",
                "--quick",
                "--scene",
                "builtin:mirror-light",
                "--out",
                "x",
            ],
            d,
        ),
        &["builtin:mirror-light", "scene"],
    );
    fails(
        &hemicam(&["demo", "--quick", "--scene", "nope.exr", "--out", "x"], d),
        &["nope.exr"],
    );
    fails(
        &hemicam(&["demo", "--quick", "--perturb-mm", "9", "--out", "x"], d),
        &["--perturb-mm"],
    );
    assert!(
        std::fs::read_dir(d).unwrap().next().is_none(),
        "something was written"
    );
}
