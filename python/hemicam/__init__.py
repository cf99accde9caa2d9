"""hemicam: the HEM hemispherical camera (Gao, Hua and Ahuja, CVIU 2010) from Python.

The same library as the ``hemicam`` command line, so what these functions return equals
the CLI's files byte for byte:

- :class:`Rig` — load, save, presets and new ideal designs; cameras as numpy matrices;
- :func:`design_table` — the optimal designs of paper §2;
- :func:`simulate` — the physically based renders of the rig's seven cameras;
- :func:`calibrate_intrinsics`, :func:`calibrate_placement`, :func:`calibrate_drift` —
  calibration from arrays;
- :class:`RemapTable` — panoramas from seven frames (``apply``), with photometric
  correction and mixing compensation;
- :class:`Projection` — equirectangular, perspective, fisheye, cube map and pyramid
  layouts, with their pixel ↔ direction maps.

Frames are ``H × W × 3`` ``uint8`` arrays in RGB order; errors are :class:`HemicamError`.
"""

from ._hemicam import (
    HemicamError,
    Projection,
    RemapTable,
    Rig,
    __version__,
    calibrate_drift,
    calibrate_intrinsics,
    calibrate_placement,
    design_table,
    mirrored_frame,
    simulate,
)

__all__ = [
    "HemicamError",
    "Projection",
    "RemapTable",
    "Rig",
    "__version__",
    "calibrate_drift",
    "calibrate_intrinsics",
    "calibrate_placement",
    "design_table",
    "mirrored_frame",
    "simulate",
]
