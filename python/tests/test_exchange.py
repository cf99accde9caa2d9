"""`rig export --opencv/--colmap` read by OpenCV and COLMAP themselves, and OpenCV's
files imported by `calibrate intrinsics --from-opencv`."""

import cv2
import numpy as np
import pycolmap
import pytest

import hemicam
from conftest import cli, frames_of, read_rgb


def grid(cam, n=9):
    w, h = cam["width"], cam["height"]
    xs, ys = np.meshgrid(np.linspace(20, w - 21, n), np.linspace(20, h - 21, n))
    return np.stack([xs.ravel(), ys.ravel()], -1)


def mirrored(cam, px):
    return np.stack([cam["width"] - 1 - px[:, 0], px[:, 1]], -1) if cam["role"] == "side" else px


@pytest.fixture(scope="module")
def distorted(tmp_path_factory):
    """A misplaced rig whose cameras have distortion and shifted principal points."""
    d = tmp_path_factory.mktemp("distorted")
    text = hemicam.Rig.preset().to_toml()
    blocks = text.split("[[cameras]]")
    for k, (dist, dcx) in {1: ("[-0.12, 0.03, 0.0015, -0.001, 0.004]", 6.0), 3: ("[0.05, -0.01, -0.002, 0.0012, 0.0]", -4.0),
                           0: ("[-0.03, 0.01, 0.0, 0.0005, 0.0]", 3.0)}.items():
        b = blocks[k + 1].replace("dist = [0.0, 0.0, 0.0, 0.0, 0.0]", f"dist = {dist}")
        cx = next(l for l in b.splitlines() if l.startswith("cx = "))
        blocks[k + 1] = b.replace(cx, f"cx = {float(cx[5:]) + dcx!r}")
    (d / "rig.toml").write_text("[[cameras]]".join(blocks))
    cli("simulate", "--rig", "rig.toml", "--samples", "1", "--pinhole", "--no-truth", "--perturb-rot-deg", "0.4",
        "--perturb-mm", "0.4", "--seed", "5", "--out", "sim", cwd=d)
    return d


def test_opencv_reads_the_export_and_projects_as_hemicam(distorted):
    d = distorted
    cli("rig", "export", "sim/rig-actual.toml", "--opencv", "cv", cwd=d)
    rig = hemicam.Rig.load(d / "sim" / "rig-actual.toml")
    for k in range(7):
        cam = rig.camera(k)
        fs = cv2.FileStorage(str(d / "cv" / f"cam{k}.yml"), cv2.FILE_STORAGE_READ)
        K = fs.getNode("camera_matrix").mat()
        dist = fs.getNode("distortion_coefficients").mat().ravel()
        rig_from_cam = fs.getNode("rig_from_cam").mat()
        assert (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real())) == (640, 480)
        assert np.array_equal(K, cam["K"]) and np.array_equal(dist, cam["dist"])
        # OpenCV's projection of rig points with the exported pose is hemicam's.
        # Points in front of the camera, on rays across its field, 0.5 m away.
        xy = np.stack(np.meshgrid(np.linspace(-0.5, 0.5, 7), np.linspace(-0.4, 0.4, 7)), -1).reshape(-1, 2)
        in_cam = np.hstack([xy, np.ones((len(xy), 1))]) * 500.0
        pts = in_cam @ rig_from_cam[:3, :3].T + rig_from_cam[:3, 3]
        cam_from_rig = np.linalg.inv(rig_from_cam)
        rvec, _ = cv2.Rodrigues(cam_from_rig[:3, :3])
        ours = rig.project(k, pts)
        theirs, _ = cv2.projectPoints(pts, rvec, cam_from_rig[:3, 3], K, dist)
        assert np.abs(theirs.reshape(-1, 2) - ours).max() < 1e-6, f"cam{k}"
        # The virtual camera at O sees the mirrored frame: a direction lands where the
        # camera's pixel showing it lands, mirrored.
        px = grid(cam)
        dirs = rig.pixel_dirs(k, px)
        rig_from_virtual = fs.getNode("rig_from_virtual").mat()
        v_from_rig = np.linalg.inv(rig_from_virtual)
        rvec, _ = cv2.Rodrigues(v_from_rig[:3, :3])
        far = dirs * 1e7 + rig_from_virtual[:3, 3]
        vk, vd = fs.getNode("virtual_camera_matrix").mat(), fs.getNode("virtual_distortion_coefficients").mat()
        seen, _ = cv2.projectPoints(far, rvec, v_from_rig[:3, 3], vk, vd)
        assert np.abs(seen.reshape(-1, 2) - mirrored(cam, px)).max() < 1e-3, f"cam{k}"
        assert int(fs.getNode("mirrored").real()) == (cam["role"] == "side")


def test_calibrations_saved_by_opencv_are_imported(tmp):
    cli("rig", "--out", "rig.toml", cwd=tmp)
    K = np.array([[551.25, 0, 322.5], [0, 550.75, 236.25], [0, 0, 1]])
    dist = np.array([[-0.21, 0.07, 0.0011, -0.0007, -0.012]])
    fs = cv2.FileStorage(str(tmp / "cam2.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", dist)
    fs.release()
    cli("calibrate", "intrinsics", "--from-opencv", "cam2.yml", "--rig", "rig.toml", "--camera", "cam2",
        "--out", "rig2.toml", cwd=tmp)
    cam = hemicam.Rig.load(tmp / "rig2.toml").camera(2)
    assert np.array_equal(cam["K"], K) and np.array_equal(cam["dist"], dist.ravel())
    # OpenCV's rational model with non-zero k4 is refused, naming the coefficient.
    fs = cv2.FileStorage(str(tmp / "rational.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", np.array([[-0.2, 0.07, 0, 0, 0, 0.3, 0, 0]]))
    fs.release()
    p = cli("calibrate", "intrinsics", "--from-opencv", "rational.yml", "--rig", "rig.toml", "--camera", "cam2",
            "--out", "rig3.toml", cwd=tmp, check=False)
    assert p.returncode == 1 and "rational.yml: distortion_coefficients: coefficient 5 is 0.3" in p.stderr
    assert not (tmp / "rig3.toml").exists()


def test_colmap_loads_the_export_and_projects_as_hemicam(distorted):
    d = distorted
    cli("rig", "export", "sim/rig-actual.toml", "--colmap", "colmap", "--frames", "sim", cwd=d)
    rec = pycolmap.Reconstruction(str(d / "colmap"))
    assert (rec.num_cameras(), rec.num_images()) == (7, 7)
    rig = hemicam.Rig.load(d / "sim" / "rig-actual.toml")
    frames = frames_of(d / "sim")
    for k in range(7):
        cam = rig.camera(k)
        image = rec.images[k + 1]
        assert image.name == f"images/cam{k}.png"
        # The image COLMAP is told about is the frame its virtual camera sees.
        written = read_rgb(d / "colmap" / image.name)
        assert np.array_equal(written, hemicam.mirrored_frame(rig, k, frames[k]))
        if cam["role"] == "side":
            assert np.array_equal(written, frames[k][:, ::-1])
        # COLMAP's projection of a scene direction through the exported camera and pose
        # is the mirrored pixel that shows it (COLMAP's pixel centres are at +0.5).
        px = grid(cam)
        dirs = rig.pixel_dirs(k, px)
        centre = cam["rig_from_virtual"][:3, 3]
        seen = np.array([image.project_point(centre + 1e7 * v) for v in dirs])
        assert np.abs(seen - (mirrored(cam, px) + 0.5)).max() < 1e-3, f"cam{k}"
        c = rec.cameras[image.camera_id]
        assert c.model_name == ("FULL_OPENCV" if cam["dist"][4] != 0 else "OPENCV")
