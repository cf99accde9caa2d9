"""The bindings against the CLI's own files, byte for byte, and their errors."""

import threading
import time
from pathlib import Path

import numpy as np
import pytest

import hemicam
from conftest import ROOT, cli, cli_json, frames_of, read_rgb


def test_rigs_are_the_cli_rigs(tmp):
    cli("rig", "--preset", "prototype", "--out", "proto.toml", cwd=tmp)
    assert hemicam.Rig.preset("prototype").to_toml() == (tmp / "proto.toml").read_text()
    cli("rig", "--faces", "4", "--optimal", "--sensor", "1280x720", "--out", "four.toml", cwd=tmp)
    assert hemicam.Rig.ideal(4, sensor=(1280, 720)).to_toml() == (tmp / "four.toml").read_text()
    cli("rig", "--faces", "7", "--optimal", "--sensor", "800x600", "--out", "seven.toml", cwd=tmp)
    seven = hemicam.Rig.ideal(7, sensor=(800, 600))
    assert seven.to_toml() == (tmp / "seven.toml").read_text()
    cli("rig", "--faces", "5", "--tilt-deg", "35", "--out", "five.toml", cwd=tmp)
    assert hemicam.Rig.ideal(5, tilt_deg=35.0).to_toml() == (tmp / "five.toml").read_text()
    # Load and save give the same bytes; the loaded rig knows its file.
    rig = hemicam.Rig.load(tmp / "seven.toml")
    assert rig == seven and rig.faces == 7 and len(rig.cameras) == 8
    assert rig.path == tmp / "seven.toml"
    rig.save(tmp / "again.toml")
    assert (tmp / "again.toml").read_bytes() == (tmp / "seven.toml").read_bytes()
    with pytest.raises(hemicam.HemicamError, match="no optimal 8-face design"):
        hemicam.Rig.ideal(8)


def test_design_table_is_the_cli_table(tmp):
    want = cli_json("design", "--json", cwd=tmp)["designs"]
    assert hemicam.design_table() == want
    want = cli_json("design", "--faces", "6", "--aspect", "0.5625", "--json", cwd=tmp)["designs"]
    assert hemicam.design_table([6], aspect=0.5625) == want
    # Paper §2: the hexagonal prototype's optimal tilt for a 4:3 sensor.
    assert abs(hemicam.design_table([6])[0]["tilt_deg"] - 40.9) < 0.1


def test_simulate_gives_the_cli_frames(lobby):
    rig = hemicam.Rig.load(lobby / "rig.toml")
    out = hemicam.simulate(rig, "builtin:lobby", samples=2, seed=7, perturb_rot_deg=0.3, perturb_mm=0.3)
    assert out["rig"].to_toml() == (lobby / "sim" / "rig-actual.toml").read_text()
    for k, (got, want) in enumerate(zip(out["frames"], frames_of(lobby / "sim"))):
        assert got.dtype == np.uint8 and got.shape == (480, 640, 3)
        assert np.array_equal(got, want), f"cam{k}"
    alpha = out["alpha"][1]
    assert alpha.dtype == np.float32 and alpha.shape == (480, 640)
    # α is 1 deep inside a side cell, and falls to 0 past the mirror's edges.
    assert alpha[240, 320] == 1.0 and alpha.min() == 0.0
    assert out["truth"] is None


def test_remap_table_gives_the_cli_panoramas(lobby, tmp):
    rig = hemicam.Rig.load(lobby / "sim" / "rig-actual.toml")
    frames = frames_of(lobby / "sim")
    table = hemicam.RemapTable(rig)
    pano = table.apply(frames)
    cli("stitch", "--rig", lobby / "sim" / "rig-actual.toml", "--frames", lobby / "sim", "--out", "eq.png", cwd=tmp)
    assert pano.shape[:2][::-1] == table.size
    assert np.array_equal(pano, read_rgb(tmp / "eq.png"))
    # A view of the bindings' own making, as the CLI makes it.
    view = hemicam.Projection.perspective(400, 300, hfov_deg=80, yaw_deg=30, pitch_deg=20)
    cli("stitch", "--rig", lobby / "sim" / "rig-actual.toml", "--frames", lobby / "sim", "--projection", "perspective",
        "--yaw", "30", "--pitch", "20", "--fov-deg", "80", "--width", "400", "--out", "view.png", cwd=tmp)
    assert np.array_equal(hemicam.RemapTable(rig, view).apply(frames), read_rgb(tmp / "view.png"))
    # Strided (non-contiguous) frames are copied, with the same result.
    strided = [np.ascontiguousarray(f[:, ::-1])[:, ::-1] for f in frames]
    assert not strided[0].flags["C_CONTIGUOUS"]
    assert np.array_equal(table.apply(strided), pano)


def test_mixing_and_photometric_correction_as_the_cli(tmp):
    # Cameras with mismatched photometry, and α maps beside the rig.
    cli("rig", "--out", "rig.toml", cwd=tmp)
    cli("simulate", "--rig", "rig.toml", "--samples", "2", "--photometric-jitter", "--no-truth", "--out", "sim", cwd=tmp)
    text = (tmp / "sim" / "rig-actual.toml").read_text()
    blocks = text.split("[[cameras]]")
    for k in range(1, len(blocks)):
        blocks[k] = blocks[k].replace("\nrole = ", f'\nalpha_map = "alpha/cam{k - 1}.exr"\nrole = ', 1)
    (tmp / "sim" / "mixed.toml").write_text("[[cameras]]".join(blocks))
    rig = hemicam.Rig.load(tmp / "sim" / "mixed.toml")
    frames = frames_of(tmp / "sim")
    for mixing in ["off", "paper"]:
        cli("stitch", "--rig", tmp / "sim" / "mixed.toml", "--frames", tmp / "sim", "--mixing", mixing,
            "--width", "1200", "--out", f"{mixing}.png", cwd=tmp)
        table = hemicam.RemapTable(rig, hemicam.Projection.equirect(rig, 1200), mixing=mixing)
        assert np.array_equal(table.apply(frames), read_rgb(tmp / f"{mixing}.png")), mixing
    with pytest.raises(hemicam.HemicamError, match="Rig.load"):
        hemicam.RemapTable(hemicam.Rig.from_toml(rig.to_toml()), mixing="paper")


def test_apply_releases_the_gil(lobby):
    rig = hemicam.Rig.load(lobby / "sim" / "rig-actual.toml")
    frames = frames_of(lobby / "sim")
    table = hemicam.RemapTable(rig, hemicam.Projection.equirect(rig, 8000))
    done = threading.Event()
    ticks = 0

    def work():
        for _ in range(6):
            table.apply(frames)
        done.set()

    t = threading.Thread(target=work)
    t.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0)
    t.join()
    # Holding the GIL through apply would leave this thread a handful of turns.
    assert ticks > 1000, ticks


def test_calibrate_intrinsics_matches_the_cli_on_real_photos(tmp):
    import cv2

    # The same pixels for both: the photographs decoded once (JPEG decoders differ in
    # their last bits) and kept as grey PNGs.
    grey = []
    for p in sorted((ROOT / "data" / "chessboard").glob("*.jpg")):
        g = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(tmp / (p.stem + ".png")), g)
        grey.append(g)
    want = cli_json("calibrate", "intrinsics", "--images", str(tmp / "*.png"),
                    "--board", "9x6", "--square-mm", "25", "--json", cwd=tmp)
    got = hemicam.calibrate_intrinsics(grey, board=(9, 6), square_mm=25.0)
    k = got["K"]
    assert [k[0, 0], k[1, 1], k[0, 2], k[1, 2]] == [want["fx"], want["fy"], want["cx"], want["cy"]]
    assert list(got["dist"]) == want["dist"] and got["rms_px"] == want["rms_px"]
    assert len(got["views_used"]) == want["views_used"]


def test_calibrate_placement_matches_the_cli(tmp):
    cli("rig", "--out", "rig.toml", cwd=tmp)
    cli("simulate", "--rig", "rig.toml", "--scene", "builtin:mirror-light", "--samples", "4", "--seed", "2",
        "--perturb-rot-deg", "0.5", "--perturb-mm", "0.5", "--no-truth", "--out", "lit", cwd=tmp)
    cli("calibrate", "rig", "--images", "lit", "--rig", "rig.toml", "--out", "placed.toml", cwd=tmp)
    placed, reports = hemicam.calibrate_placement(hemicam.Rig.load(tmp / "rig.toml"), frames_of(tmp / "lit"))
    assert placed.to_toml() == (tmp / "placed.toml").read_text()
    assert [r["camera"] for r in reports] == placed.cameras
    # And it is near the truth the simulator rendered.
    truth = hemicam.Rig.load(tmp / "lit" / "rig-actual.toml")
    for k in range(7):
        c = placed.camera(k)["rig_from_cam"][:3, 3]
        assert np.linalg.norm(c - truth.camera(k)["rig_from_cam"][:3, 3]) < 0.5, k


def test_calibrate_drift_matches_the_cli(tmp):
    cli("rig", "--out", "rig.toml", cwd=tmp)
    cli("simulate", "--rig", "rig.toml", "--scene", "builtin:lobby", "--pinhole", "--samples", "4", "--seed", "5",
        "--noise", "--perturb-rot-deg", "0.4", "--frames", "2", "--no-truth", "--out", "seq", cwd=tmp)
    cli("calibrate", "drift", "--rig", "rig.toml", "--video", "seq", "--out", "drifted.toml", cwd=tmp)
    frames = [[read_rgb(tmp / "seq" / f"cam{k}" / f"{f:06}.png") for k in range(7)] for f in range(2)]
    drifted, report = hemicam.calibrate_drift(hemicam.Rig.load(tmp / "rig.toml"), frames)
    assert drifted.to_toml() == (tmp / "drifted.toml").read_text()
    assert report["absolute"] and report["seam_residual_after"] < report["seam_residual_before"]
    # Near the truth the simulator rendered.
    truth = hemicam.Rig.load(tmp / "seq" / "rig-actual.toml")
    for k in range(7):
        r = drifted.camera(k)["rig_from_cam"][:3, :3] @ truth.camera(k)["rig_from_cam"][:3, :3].T
        angle = np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1)))
        assert angle < 0.05, (k, angle)
    with pytest.raises(hemicam.HemicamError, match="frame 0"):
        hemicam.calibrate_drift(hemicam.Rig.load(tmp / "rig.toml"), [frames[0][:6]])


def test_projection_maps_invert_each_other_and_follow_the_rig():
    rig = hemicam.Rig.preset()
    for p in [hemicam.Projection.equirect(rig, 1200), hemicam.Projection.perspective(320, 240, 70, 10, 40, 5),
              hemicam.Projection.fisheye(300), hemicam.Projection.equirect(width=512)]:
        w, h = p.size
        xy = np.stack(np.meshgrid(np.linspace(1, w - 2, 17), np.linspace(1, h - 2, 13)), -1).reshape(-1, 2)
        d = p.dirs(xy)
        ok = ~np.isnan(d[:, 0])
        assert ok.mean() > 0.7, p
        assert np.allclose(p.pixels(d[ok] * 5.0), xy[ok], atol=1e-6), p
    # The side camera's optical axis shows in the panorama at its azimuth and tilt.
    cam = rig.camera(2)
    axis = rig.pixel_dirs(2, np.array([[cam["K"][0, 2], cam["K"][1, 2]]]))[0]
    az, el = np.degrees(np.arctan2(axis[1], axis[0])), np.degrees(np.arcsin(axis[2]))
    assert abs(az - 60.0) < 1e-9 and abs(el - 42.5) < 1e-9
    eq = hemicam.Projection.equirect(rig, 3600)
    x, y = eq.pixels(axis[None, :])[0]
    assert abs((x + 0.5) / 3600 - (180.0 - az) / 360.0) < 1e-9
    # Directions below the field have no pixel in the rig's equirect.
    assert np.isnan(eq.pixels(np.array([[1.0, 0.0, -0.2]]))).all()


def test_errors_are_the_cli_messages(tmp, monkeypatch):
    monkeypatch.chdir(tmp)
    (tmp / "bad.toml").write_text(hemicam.Rig.preset().to_toml().replace("fx = 472.97297297297297", "fx = -3.0", 1))
    cli_err = cli("rig", "show", "bad.toml", cwd=tmp, check=False).stderr.strip()
    assert cli_err.startswith("hemicam: error: ")
    with pytest.raises(hemicam.HemicamError) as e:
        hemicam.Rig.load("bad.toml")
    assert str(e.value) == cli_err[len("hemicam: error: "):]
    assert "cameras[0].fx" in str(e.value)
    rig = hemicam.Rig.preset()
    table = hemicam.RemapTable(rig, hemicam.Projection.equirect(rig, 200))
    with pytest.raises(hemicam.HemicamError, match="rig has 7 cameras, got 6 frames"):
        table.apply([np.zeros((480, 640, 3), np.uint8)] * 6)
    with pytest.raises(hemicam.HemicamError, match="frame of cam3: is \\[480, 320, 3\\]"):
        table.apply([np.zeros((480, 640, 3), np.uint8)] * 3 + [np.zeros((480, 320, 3), np.uint8)] * 4)
    with pytest.raises(hemicam.HemicamError, match="mixing \"soft\""):
        hemicam.RemapTable(rig, mixing="soft")
    with pytest.raises(hemicam.HemicamError, match="unknown built-in scene"):
        hemicam.simulate(rig, "builtin:nowhere")
    cli_err = cli("rig", "--faces", "6", "--tilt-deg", "60", "--side-vfov-deg", "80", cwd=tmp, check=False).stderr.strip()
    with pytest.raises(hemicam.HemicamError) as e:
        hemicam.Rig.ideal(6, tilt_deg=60.0, side_vfov_deg=80.0)
    assert "hemicam: error: " + str(e.value) == cli_err


def test_the_readme_example_runs():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-P", str(ROOT / "python" / "examples" / "quickstart.py")],
                         capture_output=True, text=True, check=True).stdout
    assert "panorama (399, 2048, 3)" in out and "cam2's axis shows at panorama pixel" in out


def test_simulate_truth_is_the_cli_truth(tmp):
    import OpenEXR

    def exr(path):
        channels = OpenEXR.File(str(path)).channels()
        return next(iter(channels.values())).pixels

    cli("rig", "--out", "rig.toml", cwd=tmp)
    cli("simulate", "--rig", "rig.toml", "--samples", "1", "--pinhole", "--truth-width", "256", "--out", "sim", cwd=tmp)
    out = hemicam.simulate(hemicam.Rig.load(tmp / "rig.toml"), samples=1, pinhole=True, truth=True, truth_width=256)
    want = exr(tmp / "sim" / "truth.exr")
    assert want.dtype == np.float32 and out["truth"].shape == (128, 256, 3)
    assert np.array_equal(out["truth"], want)
    # The α map file is grey stored in R, G and B.
    assert np.array_equal(out["alpha"][3], exr(tmp / "sim" / "alpha" / "cam3.exr")[..., 0])
