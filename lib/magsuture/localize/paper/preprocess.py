"""Pre-processing of a camera frame for the network (paper Sec. III-B), and the pixel mapping.

The frame is cropped to a square around the calibrated dish centre, masked by the
dish circle, resized to the network's input size with area averaging, converted
from OpenCV's BGR to RGB and normalised with the ImageNet statistics.

:class:`NetGeometry` owns the affine map between network-input pixels and pixels
of the ORIGINAL frame; everything the localizer reports in frame pixels goes
through it. With a crop of ``C`` frame pixels whose top-left pixel is the frame
pixel ``(u0, v0)`` resized to ``S`` network pixels, pixel centres map as::

    u_frame = (u_net + 0.5) * C / S - 0.5 + u0        (the same for v)

which is how ``cv2.resize`` with ``INTER_AREA`` places its output pixels.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np

from magsuture.errors import InputError
from magsuture.geometry import DishCalibration
from magsuture.normalization import IMAGENET_MEAN, IMAGENET_STD

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "DEFAULT_CROP_MARGIN",
    "NetGeometry",
    "PreprocessedFrame",
    "Preprocessor",
    "default_crop_px",
]

log = logging.getLogger(__name__)

DEFAULT_CROP_MARGIN = 0.02
"""Default extra crop side beyond the dish diameter, as a fraction (room for calibration error)."""


def default_crop_px(radius_px: float, input_size: int, *, crop_margin: float = DEFAULT_CROP_MARGIN) -> int:
    """The crop side for a dish of ``radius_px``: ``2 r (1 + margin)``, snapped when that is cheap.

    ``cv2.resize`` with ``INTER_AREA`` is about 8x faster for an integer scale
    factor (3.2 ms against 0.4 ms from 1044 to 512 px on a 2-core Xeon), so
    when a multiple of ``input_size`` lies within ``[2 r, 2 r (1 + 2 margin)]``
    it is used instead: the paper's 1024 px crop for its dish of radius ~512 px.

    Parameters
    ----------
    radius_px : float
        Dish radius in frame pixels.
    input_size : int
        Network input side ``S`` in pixels.
    crop_margin : float
        Fractional margin beyond the dish diameter (default 0.02).

    Returns
    -------
    int
        Crop side in frame pixels.
    """
    diameter = 2.0 * float(radius_px)
    k = math.ceil(diameter / input_size - 1e-9)
    if k >= 1 and k * input_size <= diameter * (1.0 + 2.0 * crop_margin):
        return int(k * input_size)
    return int(math.ceil(diameter * (1.0 + crop_margin)))


@dataclass(frozen=True)
class NetGeometry:
    """The affine map between network-input pixels and original frame pixels.

    Parameters
    ----------
    dish : DishCalibration
        The dish of the frames (fixes millimetres).
    input_size : int
        Network input side ``S`` in pixels (the input is ``S`` x ``S``).
    crop_origin_px : tuple of int
        Frame pixel ``(u0, v0)`` of the crop's top-left pixel (may be negative:
        the crop is zero-padded where it leaves the frame).
    crop_px : int
        Crop side ``C`` in frame pixels.
    """

    dish: DishCalibration
    input_size: int
    crop_origin_px: tuple[int, int]
    crop_px: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "input_size", int(self.input_size))
        object.__setattr__(self, "crop_px", int(self.crop_px))
        object.__setattr__(self, "crop_origin_px", (int(self.crop_origin_px[0]), int(self.crop_origin_px[1])))
        if self.input_size < 8:
            raise InputError(f"input_size must be at least 8 pixels, got {self.input_size}")
        if self.crop_px < 1:
            raise InputError(f"crop_px must be a positive number of pixels, got {self.crop_px}")

    @classmethod
    def around(
        cls,
        dish: DishCalibration,
        input_size: int = 512,
        crop_px: int | None = None,
        *,
        center_px: tuple[float, float] | None = None,
        crop_margin: float = DEFAULT_CROP_MARGIN,
    ) -> "NetGeometry":
        """The crop of side ``crop_px`` centred (to the nearest pixel) on ``center_px``.

        Parameters
        ----------
        dish : DishCalibration
        input_size : int
            Network input side in pixels.
        crop_px : int, optional
            Crop side in frame pixels; default :func:`default_crop_px` of the dish radius.
        center_px : tuple of float, optional
            Crop centre in frame pixels; default the dish centre. Another centre
            gives a region of interest (for tracking).
        crop_margin : float
            Margin used by the default crop side.
        """
        if crop_px is None:
            crop_px = default_crop_px(dish.radius_px, input_size, crop_margin=crop_margin)
        crop_px = int(crop_px)
        if crop_px < 1:
            raise InputError(f"crop_px must be a positive number of pixels, got {crop_px}")
        cu, cv = dish.center_px if center_px is None else (float(center_px[0]), float(center_px[1]))
        if not (math.isfinite(cu) and math.isfinite(cv)):
            raise InputError(f"crop centre must be finite, got {(cu, cv)}")
        half = (crop_px - 1) / 2.0
        origin = (int(math.floor(cu - half + 0.5)), int(math.floor(cv - half + 0.5)))
        return cls(dish=dish, input_size=input_size, crop_origin_px=origin, crop_px=crop_px)

    @property
    def scale(self) -> float:
        """Network pixels per frame pixel, ``S / C``."""
        return self.input_size / self.crop_px

    @property
    def net_px_per_mm(self) -> float:
        """Network-input pixels per millimetre in the dish plane."""
        return self.dish.px_per_mm * self.scale

    def length_mm_to_net_px(self, length_mm: float) -> float:
        """A length in mm as network-input pixels."""
        return float(length_mm) * self.net_px_per_mm

    @property
    def crop_center_px(self) -> tuple[float, float]:
        """Frame coordinates of the crop's centre (maps to the input's centre)."""
        half = (self.crop_px - 1) / 2.0
        return (self.crop_origin_px[0] + half, self.crop_origin_px[1] + half)

    def net_to_frame(self, uv: np.ndarray) -> np.ndarray:
        """Network-input pixels to original frame pixels.

        Parameters
        ----------
        uv : array_like, shape (..., 2)
            ``(u, v)`` in network-input pixels.

        Returns
        -------
        numpy.ndarray, shape (..., 2)
            ``(u, v)`` in frame pixels.
        """
        uv = np.asarray(uv, dtype=float)
        k = self.crop_px / self.input_size
        origin = np.asarray(self.crop_origin_px, dtype=float)
        return (uv + 0.5) * k - 0.5 + origin

    def frame_to_net(self, uv: np.ndarray) -> np.ndarray:
        """Original frame pixels to network-input pixels; inverse of :meth:`net_to_frame`.

        Parameters
        ----------
        uv : array_like, shape (..., 2)

        Returns
        -------
        numpy.ndarray, shape (..., 2)
        """
        uv = np.asarray(uv, dtype=float)
        origin = np.asarray(self.crop_origin_px, dtype=float)
        return (uv - origin + 0.5) * self.scale - 0.5

    def net_to_mm(self, uv: np.ndarray) -> np.ndarray:
        """Network-input pixels to dish millimetres (through the frame and the dish calibration)."""
        return self.dish.px_to_mm(self.net_to_frame(uv))

    def mm_to_net(self, xy: np.ndarray) -> np.ndarray:
        """Dish millimetres to network-input pixels."""
        return self.frame_to_net(self.dish.mm_to_px(xy))


class PreprocessedFrame(NamedTuple):
    """The network's input for one frame. Both arrays are the preprocessor's buffers,
    overwritten by its next call: copy them to keep them."""

    rgb: np.ndarray
    """uint8 (S, S, 3): the cropped, masked, resized frame in RGB order."""
    batch: np.ndarray
    """float32 (1, 3, S, S): ``rgb`` normalised with the ImageNet mean and std, NCHW."""


class Preprocessor:
    """Crop, circle-mask, resize and normalise frames; allocation-free per frame.

    Parameters
    ----------
    dish : DishCalibration
        Dish centre and radius in frame pixels (the crop and the circle mask).
    input_size : int
        Network input side ``S`` (default 512, the paper's).
    crop_px : int, optional
        Crop side in frame pixels; default ``2 r (1 + crop_margin)``
        (see :func:`default_crop_px`: the paper's 1024 for a dish of radius 512 px).
    crop_margin : float
        Margin of the default crop side.
    center_px : tuple of float, optional
        Crop centre in frame pixels; default the dish centre. Another centre gives
        a region of interest (for tracking); pixels outside the dish are still masked.
    circle_mask : bool
        Zero pixels outside the dish circle (the paper does).

    Notes
    -----
    Input frames are BGR uint8 images of shape (H, W, 3), as OpenCV decodes them.
    The crop is padded with zeros where it leaves the frame.
    """

    def __init__(
        self,
        dish: DishCalibration,
        input_size: int = 512,
        crop_px: int | None = None,
        *,
        crop_margin: float = DEFAULT_CROP_MARGIN,
        center_px: tuple[float, float] | None = None,
        circle_mask: bool = True,
    ) -> None:
        self._geometry = NetGeometry.around(dish, input_size, crop_px, center_px=center_px, crop_margin=crop_margin)
        self._circle = bool(circle_mask)
        c, s = self._geometry.crop_px, self._geometry.input_size
        self._crop = np.zeros((c, c, 3), dtype=np.uint8)
        self._mask3 = np.empty((c, c, 3), dtype=np.uint8)
        self._mask_is_full = True
        self._small = np.empty((s, s, 3), dtype=np.uint8)
        self._rgb = np.empty((s, s, 3), dtype=np.uint8)
        self._batch = np.empty((1, 3, s, s), dtype=np.float32)
        # x_norm = x * gain + offset with gain = 1 / (255 std), offset = -mean / std
        std = np.asarray(IMAGENET_STD, dtype=np.float64)
        self._gain = (1.0 / (255.0 * std)).astype(np.float32)
        self._offset = (-np.asarray(IMAGENET_MEAN, dtype=np.float64) / std).astype(np.float32)
        self._frame_shape: tuple[int, int] | None = None
        self._slices: tuple[tuple[slice, slice], tuple[slice, slice]] | None = None
        self._build_mask()

    @property
    def geometry(self) -> NetGeometry:
        """The network <-> frame pixel mapping of the current crop."""
        return self._geometry

    @property
    def dish(self) -> DishCalibration:
        return self._geometry.dish

    @property
    def input_size(self) -> int:
        return self._geometry.input_size

    @property
    def crop_px(self) -> int:
        return self._geometry.crop_px

    @property
    def net_px_per_mm(self) -> float:
        """Network-input pixels per millimetre."""
        return self._geometry.net_px_per_mm

    def net_to_frame(self, uv: np.ndarray) -> np.ndarray:
        """Network-input pixels (..., 2) to original frame pixels (..., 2)."""
        return self._geometry.net_to_frame(uv)

    def frame_to_net(self, uv: np.ndarray) -> np.ndarray:
        """Original frame pixels (..., 2) to network-input pixels (..., 2)."""
        return self._geometry.frame_to_net(uv)

    def recenter(self, center_px: tuple[float, float]) -> NetGeometry:
        """Move the crop (same side) to be centred on ``center_px``; reuses every buffer.

        Costs one pass over the crop to rebuild the circle mask (about 2 ms for a
        1024 px crop; none when the crop lies wholly inside the dish).

        Returns
        -------
        NetGeometry
            The new mapping.
        """
        g = self._geometry
        self._geometry = NetGeometry.around(g.dish, g.input_size, g.crop_px, center_px=center_px)
        self._frame_shape = None
        self._build_mask()
        return self._geometry

    def _build_mask(self) -> None:
        g = self._geometry
        c = g.crop_px
        cu, cv = g.dish.center_px
        du = np.arange(c, dtype=np.float64) + (g.crop_origin_px[0] - cu)
        dv = np.arange(c, dtype=np.float64) + (g.crop_origin_px[1] - cv)
        r2 = g.dish.radius_px**2
        corner = max(du[0] ** 2, du[-1] ** 2) + max(dv[0] ** 2, dv[-1] ** 2)
        self._mask_is_full = (not self._circle) or corner <= r2
        if self._mask_is_full:
            self._mask3.fill(255)
            return
        inside = np.add.outer(dv * dv, du * du) <= r2
        self._mask3[...] = np.where(inside, np.uint8(255), np.uint8(0))[..., None]

    def _frame_slices(self, h: int, w: int) -> tuple[tuple[slice, slice], tuple[slice, slice]]:
        """Slices of the frame and of the crop buffer where they overlap."""
        if self._frame_shape != (h, w) or self._slices is None:
            g = self._geometry
            u0, v0 = g.crop_origin_px
            c = g.crop_px
            fu0, fu1 = max(u0, 0), min(u0 + c, w)
            fv0, fv1 = max(v0, 0), min(v0 + c, h)
            if fu1 <= fu0 or fv1 <= fv0:
                fu0 = fu1 = fv0 = fv1 = 0
            frame_sl = (slice(fv0, fv1), slice(fu0, fu1))
            crop_sl = (slice(fv0 - v0, fv1 - v0), slice(fu0 - u0, fu1 - u0)) if fu1 > fu0 else (slice(0, 0), slice(0, 0))
            size = g.dish.image_size
            if size is not None and size != (w, h):
                log.warning("frames are %dx%d px but the dish was calibrated on %dx%d px frames", w, h, size[0], size[1])
            # Pixels outside the overlap are never written again: zero them once.
            self._crop.fill(0)
            self._frame_shape = (h, w)
            self._slices = (frame_sl, crop_sl)
        return self._slices

    def __call__(self, frame_bgr: np.ndarray) -> PreprocessedFrame:
        """Pre-process one frame.

        Parameters
        ----------
        frame_bgr : numpy.ndarray, uint8, shape (H, W, 3)
            A frame in OpenCV's BGR channel order.

        Returns
        -------
        PreprocessedFrame
            ``rgb`` uint8 (S, S, 3) and ``batch`` float32 (1, 3, S, S); buffers
            reused by the next call.

        Raises
        ------
        InputError
            The frame is not a uint8 array of shape (H, W, 3).
        """
        if not isinstance(frame_bgr, np.ndarray) or frame_bgr.dtype != np.uint8 or frame_bgr.ndim != 3 or frame_bgr.shape[2] != 3:
            found = (
                f"{type(frame_bgr).__name__}"
                if not isinstance(frame_bgr, np.ndarray)
                else f"dtype {frame_bgr.dtype}, shape {frame_bgr.shape}"
            )
            raise InputError(f"frame: expected a BGR uint8 image of shape (H, W, 3), found {found}")
        h, w = frame_bgr.shape[:2]
        frame_sl, crop_sl = self._frame_slices(h, w)
        src = frame_bgr[frame_sl]
        if src.size:
            dst = self._crop[crop_sl]
            if self._mask_is_full:
                dst[...] = src
            else:
                cv2.bitwise_and(src, self._mask3[crop_sl], dst=dst)
        cv2.resize(self._crop, (self.input_size, self.input_size), dst=self._small, interpolation=cv2.INTER_AREA)
        cv2.cvtColor(self._small, cv2.COLOR_BGR2RGB, dst=self._rgb)
        for ch in range(3):
            out = self._batch[0, ch]
            np.multiply(self._rgb[..., ch], self._gain[ch], out=out, casting="unsafe")
            np.add(out, self._offset[ch], out=out)
        return PreprocessedFrame(self._rgb, self._batch)
