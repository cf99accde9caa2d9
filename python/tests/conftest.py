"""Shared helpers: the CLI beside the bindings, and reading its images."""

import json
import os
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def hemicam_bin():
    exe = os.environ.get("HEMICAM_BIN", str(ROOT / "target" / "debug" / "hemicam"))
    if not os.path.exists(exe):
        pytest.fail(f"{exe}: the CLI is not built (python/run-tests builds it)")
    return exe


def cli(*args, cwd, check=True):
    """Runs `hemicam ARGS` in cwd; returns the completed process."""
    p = subprocess.run([hemicam_bin(), *map(str, args)], cwd=cwd, capture_output=True, text=True)
    if check and p.returncode != 0:
        raise AssertionError(f"hemicam {' '.join(map(str, args))}: {p.stderr}")
    return p


def cli_json(*args, cwd):
    return json.loads(cli(*args, cwd=cwd).stdout)


def read_rgb(path):
    """An 8-bit PNG as H × W × 3 uint8, RGB."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None, f"{path}: cannot read"
    return img[..., ::-1].copy()


@pytest.fixture
def tmp(tmp_path):
    return tmp_path


@pytest.fixture(scope="session")
def lobby(tmp_path_factory):
    """The prototype and the CLI's render of the lobby through a misplaced rig."""
    d = tmp_path_factory.mktemp("lobby")
    cli("rig", "--out", "rig.toml", cwd=d)
    cli("simulate", "--rig", "rig.toml", "--scene", "builtin:lobby", "--samples", "2",
        "--seed", "7", "--perturb-rot-deg", "0.3", "--perturb-mm", "0.3", "--no-truth", "--out", "sim", cwd=d)
    return d


def frames_of(folder, n=7):
    return [read_rgb(Path(folder) / f"cam{k}.png") for k in range(n)]


def psnr(a, b):
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)
