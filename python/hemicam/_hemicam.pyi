"""Type stubs of the compiled module (python/src/lib.rs)."""

from os import PathLike
from pathlib import Path
from typing import Any, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

Frame = npt.NDArray[np.uint8]
"""An H × W × 3 uint8 frame, RGB."""

class HemicamError(ValueError):
    """What hemicam refused, with the CLI's one-line message."""

class Rig:
    """A HEM rig: the mirror prism and its N + 1 cameras (docs/rig-format.md)."""

    @staticmethod
    def load(path: Union[str, PathLike[str]]) -> "Rig":
        """Reads and validates a rig file; α and direct maps are found beside it."""
    @staticmethod
    def from_toml(text: str) -> "Rig": ...
    @staticmethod
    def preset(name: str = "prototype") -> "Rig":
        """A preset: "prototype" is the paper's §6.1 camera."""
    @staticmethod
    def ideal(
        faces: int,
        *,
        tilt_deg: Optional[float] = None,
        side_vfov_deg: Optional[float] = None,
        centre_vfov_deg: Optional[float] = None,
        slope_deg: Optional[float] = None,
        sensor: Tuple[int, int] = (640, 480),
    ) -> "Rig":
        """The ideal rig of a new design (tilt None: the optimum of paper §2)."""
    def save(self, path: Union[str, PathLike[str]]) -> None:
        """Writes the canonical rig file, atomically."""
    def to_toml(self) -> str: ...
    @property
    def name(self) -> str: ...
    @property
    def faces(self) -> int: ...
    @property
    def cameras(self) -> list[str]: ...
    @property
    def path(self) -> Optional[Path]: ...
    def camera(self, index: int) -> dict[str, Any]:
        """name, role, width, height, K, dist, rig_from_cam, virtual_K, virtual_dist,
        rig_from_virtual."""
    def project(self, index: int, points: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """N × 2 pixels of rig points (N × 3, mm) seen directly; NaN behind the camera."""
    def pixel_dirs(self, index: int, pixels: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """N × 3 unit directions from O that pixels (N × 2) show; NaN where none."""
    def __eq__(self, other: object) -> bool: ...

def design_table(faces: Optional[Sequence[int]] = None, aspect: float = 0.75) -> list[dict[str, Any]]:
    """The optimal designs of paper §2, as `hemicam design --json` lists them."""

def simulate(
    rig: Rig,
    scene: str = "builtin:lobby",
    *,
    samples: int = 16,
    seed: int = 0,
    pinhole: bool = False,
    perturb_rot_deg: float = 0.0,
    perturb_mm: float = 0.0,
    truth: bool = False,
    truth_width: int = 2048,
) -> dict[str, Any]:
    """frames (list of Frame), alpha (list of H × W float32), truth (H × W × 3 float32
    or None) and rig (the rig rendered)."""

def calibrate_intrinsics(
    images: Sequence[npt.NDArray[np.uint8]],
    *,
    board: Tuple[int, int] = (9, 6),
    square_mm: float = 25.0,
) -> dict[str, Any]:
    """K, dist, rms_px, views_used, per_view_rms_px, rejected."""

def calibrate_placement(rig: Rig, frames: Sequence[Frame]) -> Tuple[Rig, list[dict[str, Any]]]:
    """The placed rig from mirror-light frames, and a report per camera."""

def calibrate_drift(
    rig: Rig, frames: Sequence[Sequence[Frame]], *, max_uncertainty_deg: Optional[float] = None
) -> Tuple[Rig, dict[str, Any]]:
    """The rig with each camera's rotation since calibration found from ordinary frames
    (a list of frames, each the cameras' frames), and a report."""

def mirrored_frame(rig: Rig, index: int, frame: Frame) -> Frame:
    """The frame as camera index's virtual camera sees it."""

class Projection:
    """An output projection: its size and pixel ↔ direction maps (rig frame)."""

    @staticmethod
    def equirect(
        rig: Optional[Rig] = None, width: Optional[int] = None, min_elevation_deg: float = -90.0
    ) -> "Projection": ...
    @staticmethod
    def perspective(
        width: int,
        height: int,
        hfov_deg: float = 90.0,
        yaw_deg: float = 0.0,
        pitch_deg: float = 90.0,
        roll_deg: float = 0.0,
    ) -> "Projection": ...
    @staticmethod
    def fisheye(
        size: int, vfov_deg: float = 140.0, yaw_deg: float = 0.0, pitch_deg: float = 90.0, roll_deg: float = 0.0
    ) -> "Projection": ...
    @staticmethod
    def cubemap(size: int) -> "Projection": ...
    @staticmethod
    def pyramid(rig: Rig) -> "Projection": ...
    @property
    def size(self) -> Tuple[int, int]: ...
    def dirs(self, pixels: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """N × 3 unit directions of pixel positions (N × 2); NaN outside."""
    def pixels(self, dirs: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """N × 2 pixel positions of directions (N × 3); NaN where not shown."""

class RemapTable:
    """A rig's remap table for a projection, with `stitch`'s per-frame work."""

    def __init__(
        self,
        rig: Rig,
        projection: Optional[Projection] = None,
        *,
        mixing: str = "off",
        window: int = 3,
        unmix_depth_mm: Optional[float] = None,
    ) -> None: ...
    @property
    def size(self) -> Tuple[int, int]: ...
    @property
    def blind_fraction(self) -> float: ...
    def coverage(self) -> npt.NDArray[np.bool_]: ...
    def apply(self, frames: Sequence[Frame]) -> Frame:
        """The panorama of one set of frames, as `hemicam stitch` writes it."""
