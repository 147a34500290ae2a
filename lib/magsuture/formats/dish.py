"""``dish.yaml``: where the Petri dish lies in the video (written by ``msx calibrate-dish``).

Layout (kind ``dish``, version 1)::

    msx_format: dish
    msx_version: 1
    msx_software_version: 0.1.0
    msx_command: msx calibrate-dish trial.mp4
    center_px: [640.2, 511.8]     # (u, v) of the inner rim's centre, pixels
    radius_px: 498.7              # inner rim radius, pixels
    diameter_mm: 85.0             # real inner diameter
    image_size: [1280, 1024]      # (width, height) of the frames
    quality: 0.93                 # detection score in [0, 1]; null when given by hand
    method: hough+edge-fit        # how it was found
    source: trial.mp4             # what it was measured on
"""

from __future__ import annotations

import os
from pathlib import Path

from magsuture.errors import FormatError
from magsuture.formats.common import as_float_array, read_yaml, reject_unknown_keys, require_keys, write_yaml
from magsuture.geometry import DishCalibration

__all__ = ["KIND", "VERSION", "write_dish", "read_dish"]

KIND = "dish"
VERSION = 1
_KEYS = ("center_px", "radius_px", "diameter_mm", "image_size", "quality", "method", "source")


def write_dish(path: os.PathLike | str, dish: DishCalibration, *, source: str = "") -> Path:
    """Write ``dish`` to ``path`` atomically."""
    body = {
        "center_px": [round(dish.center_px[0], 3), round(dish.center_px[1], 3)],
        "radius_px": round(dish.radius_px, 3),
        "diameter_mm": dish.diameter_mm,
        "image_size": list(dish.image_size) if dish.image_size else None,
        "quality": None if dish.quality is None else round(float(dish.quality), 4),
        "method": dish.method,
        "source": str(source),
    }
    return write_yaml(path, KIND, VERSION, body)


def read_dish(path: os.PathLike | str) -> DishCalibration:
    """Read and validate a dish calibration.

    Raises
    ------
    FormatError
        Wrong kind or version, missing or unknown keys, invalid values.
    """
    _, body = read_yaml(path, KIND, (VERSION,))
    reject_unknown_keys(path, body, _KEYS)
    require_keys(path, body, ("center_px", "radius_px"))
    center = as_float_array(path, "center_px", body["center_px"], (2,))
    radius = as_float_array(path, "radius_px", body["radius_px"], ())
    if radius <= 0:
        raise FormatError(f"{path}: 'radius_px' is {float(radius)}; expected a positive number of pixels")
    diameter = as_float_array(path, "diameter_mm", body.get("diameter_mm", 85.0), ())
    if diameter <= 0:
        raise FormatError(f"{path}: 'diameter_mm' is {float(diameter)}; expected a positive length")
    size = body.get("image_size")
    if size is not None:
        size_arr = as_float_array(path, "image_size", size, (2,))
        if (size_arr <= 0).any():
            raise FormatError(f"{path}: 'image_size' is {size}; expected positive (width, height)")
        size = (int(size_arr[0]), int(size_arr[1]))
    quality = body.get("quality")
    if quality is not None:
        quality = float(as_float_array(path, "quality", quality, ()))
    return DishCalibration(
        center_px=(float(center[0]), float(center[1])),
        radius_px=float(radius),
        diameter_mm=float(diameter),
        image_size=size,
        quality=None if quality is None else float(quality),
        method=str(body.get("method") or "manual"),
    )
