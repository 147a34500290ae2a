"""Which end is the tip, read from the frame: the bevel and the square-cut tail, not the heading bits.

The network's direction bits (``angle_up``, ``angle_left``) learn the tip from whole
pictures and turn with the look: on a held-out look they name the wrong end on most frames
of whole clips (README, "On a look it was never trained on"). The two ends' shapes do not
change with the look: the tip narrows to a point over its bevel, the tail is cut square and
the thread leaves it. Here each visible end is resampled in the needle's own frame (the end
at a fixed column, the needle along -x, 0.1 mm per sample), normalised by its own contrast,
and scored by :class:`magsuture.nn.endnet.EndNet` (log-odds of being the tip); these and the
bits' own log-odds add (:func:`tip_index`), so sure bits keep the frames the ends' shape
cannot tell, and a clear bevel overrules unsure or wrong bits.

The shipped weights (``magsuture/data/endnet.npz``) are trained by ``make endnet`` on the
training look only (datasets/sim-train.yaml), never on an evaluation or held-out clip.
"""

from __future__ import annotations

import functools
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from magsuture.localize.rescue.sampling import sample_colours

__all__ = ["PATCH_ROWS", "PATCH_COLS", "ENDNET_PATH", "end_patch", "EndCall", "call_tip", "bits_log_odds", "tip_index",
           "load_endnet", "endnet_logits", "endnet_fingerprint", "labelled_end_patches"]

PATCH_ROWS, PATCH_COLS = 32, 64
_STEP_MM = 0.1
# Columns: 4.3 mm of needle before the end, 2.0 mm beyond it (a bevel is 1-3 mm long and the
# detected end may fall short of the point by a millimetre). Rows: +-1.55 mm, about two
# needle widths either side of the axis.
_ALONG_MM = (np.arange(PATCH_COLS) - 43) * _STEP_MM
_ACROSS_MM = (np.arange(PATCH_ROWS) - (PATCH_ROWS - 1) / 2) * _STEP_MM

ENDNET_PATH = Path(__file__).resolve().parents[2] / "data" / "endnet.npz"


def end_patch(image: np.ndarray, end_px, outward_px, px_per_mm: float) -> np.ndarray:
    """The frame around one needle end, in the needle's frame, normalised by its contrast.

    Parameters
    ----------
    image : numpy.ndarray, uint8, shape (H, W, 3)
        The original frame (BGR).
    end_px, outward_px : array_like, shape (2,)
        The end ``(u, v)`` and the direction out of the needle there, frame pixels.
    px_per_mm : float
        Frame pixels per millimetre at the dish.

    Returns
    -------
    numpy.ndarray, float32, shape (3, PATCH_ROWS, PATCH_COLS)
        Zero median per channel, unit standard deviation overall.
    """
    d = np.asarray(outward_px, dtype=float)
    d = d / max(float(np.hypot(*d)), 1e-12)
    n = np.array([-d[1], d[0]])
    k = float(px_per_mm)
    pts = (np.asarray(end_px, dtype=float)[None, None, :]
           + (_ALONG_MM * k)[None, :, None] * d + (_ACROSS_MM * k)[:, None, None] * n)
    img = image if image.ndim == 3 else np.repeat(image[:, :, None], 3, axis=2)
    colours = sample_colours(img, pts).reshape(PATCH_ROWS, PATCH_COLS, 3).transpose(2, 0, 1)
    colours = colours - np.median(colours.reshape(3, -1), axis=1)[:, None, None]
    return (colours / max(float(colours.std()), 1.0)).astype(np.float32)


@dataclass(frozen=True)
class EndCall:
    """What the two ends look like to :class:`~magsuture.nn.endnet.EndNet`.

    Attributes
    ----------
    logits : numpy.ndarray, shape (2,)
        Each end's log-odds of being the tip, in the order the ends were given.
    """

    logits: np.ndarray

    @property
    def tip_index(self) -> int:
        """The end that looks more like a tip (0 or 1)."""
        return int(self.logits[1] > self.logits[0])


def bits_log_odds(end_a_mm, end_b_mm, angle_up: float, angle_left: float) -> float:
    """The direction bits' log-odds that the heading runs ``end_a -> end_b`` (``end_b`` the tip).

    Each bit speaks in proportion to how much its component decides: ``angle_up`` (sin > 0)
    through ``sin(theta)``, ``angle_left`` (cos < 0) through ``-cos(theta)``. Near the
    horizontal ``angle_up`` says little and ``angle_left`` much, as in the paper's hard rule
    (:func:`magsuture.geometry.heading_consistent_with_bits`), which this softens.
    """
    d = np.asarray(end_b_mm, dtype=float) - np.asarray(end_a_mm, dtype=float)
    c, s = d / max(float(np.hypot(*d)), 1e-12)
    return float(s * _logit(angle_up) - c * _logit(angle_left))


def tip_index(call: EndCall | None, ends_mm, bits) -> int | None:
    """Which end is the tip on the bits' and the ends' evidence together (their log-odds add).

    Parameters
    ----------
    call : EndCall or None
        None: no image evidence, and the caller keeps the bits' own rule.
    ends_mm : array_like, shape (2, 2)
        The two ends, dish frame, in the order of ``call``.
    bits : array_like, shape (4,)
        ``angle_up, angle_left, tip_visible, tail_visible``.
    """
    if call is None:
        return None
    ends = np.asarray(ends_mm, dtype=float).reshape(2, 2)
    b = np.asarray(bits, dtype=float).reshape(-1)
    z = bits_log_odds(ends[0], ends[1], float(b[0]), float(b[1])) + float(call.logits[1] - call.logits[0])
    return int(z > 0.0)


def _logit(p: float, eps: float = 1e-4) -> float:
    q = min(max(float(p), eps), 1.0 - eps)
    return math.log(q / (1.0 - q))


@functools.lru_cache(maxsize=4)
def load_endnet(path: str | None = None) -> dict[str, np.ndarray] | None:
    """The EndNet weights of ``path`` (default: the shipped ones) as arrays; None when there is no file.

    The weights are an ``.npz`` of :class:`~magsuture.nn.endnet.EndNet`'s ``state_dict``;
    :func:`endnet_logits` runs them in numpy, so that localizing with the ONNX runtime
    never imports torch for two 32 x 64 patches (3 s of import; and on busy cores torch's
    thread pool took 7 ms for what numpy does in 1-4: BENCHMARKS.md).
    """
    p = Path(path) if path is not None else ENDNET_PATH
    if not p.is_file():
        return None
    with np.load(p) as z:
        return {k: np.asarray(z[k], dtype=np.float32) for k in z.files}


def _conv3x3_relu_pool(x: np.ndarray, weight: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """Conv2d(3 x 3, padding 1) -> ReLU -> MaxPool2d(2), ``x`` (N, C, H, W) with H, W even."""
    n, c, h, w = x.shape
    padded = np.pad(x, ((0, 0), (0, 0), (1, 1), (1, 1)))
    # im2col: the nine shifted copies, in the (c, i, j) order of the weight's flattening.
    cols = np.stack([padded[:, :, i : i + h, j : j + w] for i in range(3) for j in range(3)], axis=2)
    y = weight.reshape(len(weight), -1) @ cols.reshape(n, c * 9, h * w) + bias[None, :, None]
    np.maximum(y, 0.0, out=y)
    y = y.reshape(n, len(weight), h, w)
    # 2 x 2 max pooling as three maxima of strided views (a reduce over reshaped axes is 20x slower).
    return np.maximum(np.maximum(y[:, :, ::2, ::2], y[:, :, 1::2, ::2]), np.maximum(y[:, :, ::2, 1::2], y[:, :, 1::2, 1::2]))


def endnet_logits(weights: dict[str, np.ndarray], patches: np.ndarray) -> np.ndarray:
    """:class:`~magsuture.nn.endnet.EndNet`'s forward pass in numpy.

    Parameters
    ----------
    weights : dict
        Its ``state_dict`` as arrays (:func:`load_endnet`).
    patches : numpy.ndarray, float32, shape (N, 3, PATCH_ROWS, PATCH_COLS)

    Returns
    -------
    numpy.ndarray, shape (N,)
        Log-odds that each patch shows a tip.
    """
    x = np.asarray(patches, dtype=np.float32)
    convs = sorted({int(k.split(".")[1]) for k in weights if k.startswith("features.") and k.endswith(".weight")})
    for i in convs:
        x = _conv3x3_relu_pool(x, weights[f"features.{i}.weight"], weights[f"features.{i}.bias"])
    features = x.mean(axis=2).reshape(len(x), -1)
    return features @ weights["head.weight"][0] + weights["head.bias"][0]


def endnet_fingerprint(path: str | None = None) -> str:
    """SHA-256 of the EndNet weights the localizer uses (recorded in poses files); "none" without weights."""
    p = Path(path) if path is not None else ENDNET_PATH
    return hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "none"


def call_tip(image: np.ndarray, ends_px: np.ndarray, px_per_mm: float, net=None) -> EndCall | None:
    """Which of two needle ends the frame shows as the tip.

    Parameters
    ----------
    image : numpy.ndarray, uint8, shape (H, W, 3)
    ends_px : array_like, shape (2, 2)
        The two ends, frame pixels, in any order.
    px_per_mm : float
    net : dict, optional
        EndNet weights (:func:`load_endnet`); default the shipped ones.

    Returns
    -------
    EndCall or None
        None without a network.
    """
    net = net if net is not None else load_endnet()
    if net is None:
        return None
    ends = np.asarray(ends_px, dtype=float).reshape(2, 2)
    axis = ends[1] - ends[0]
    x = np.stack([end_patch(image, ends[0], -axis, px_per_mm), end_patch(image, ends[1], axis, px_per_mm)])
    return EndCall(logits=endnet_logits(net, x).astype(float))


def labelled_end_patches(frames, labels, rng: np.random.Generator, *, copies: int = 2,
                         along_jitter_mm: float = 0.8, angle_jitter_deg: float = 5.0,
                         across_jitter_mm: float = 0.15, misplaced_mm: tuple[float, float] = (2.0, 5.0),
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Patches at the labelled visible ends of a video, each end a few times with its place shaken.

    The detected ends of a frame fall short of or beyond the true ones by up to a millimetre
    and the fitted axis is a few degrees off: the training patches are drawn the same way.
    A found end can also be no end at all (the mask stops under blood or at a tissue edge):
    one more patch per end is taken ``misplaced_mm`` along the axis from it, inward or
    outward, with the target 0.5, so that a patch that shows no end says nothing.

    Parameters
    ----------
    frames : iterable of (int, numpy.ndarray)
        ``(frame index, BGR frame)``, e.g. a video read in order.
    labels : magsuture.formats.labels.VideoLabels
    rng : numpy.random.Generator
    copies : int
        Patches per visible end.
    along_jitter_mm, angle_jitter_deg, across_jitter_mm : float
        Half-widths of the uniform shakes.
    misplaced_mm : (float, float)
        Range of the distance of the patch that shows no end.

    Returns
    -------
    patches : numpy.ndarray, float32, shape (N, 3, PATCH_ROWS, PATCH_COLS)
    target : numpy.ndarray, float32, shape (N,)
        1 at a tip, 0 at a tail, 0.5 where the patch shows no end.
    """
    k = float(labels.dish.px_per_mm)
    patches, targets = [], []
    for i, frame in frames:
        if not labels.present[i]:
            continue
        tip, tail = np.asarray(labels.tip_px[i], dtype=float), np.asarray(labels.tail_px[i], dtype=float)
        for end, other, visible, tip_end in ((tip, tail, labels.tip_visible[i], True), (tail, tip, labels.tail_visible[i], False)):
            if not visible:
                continue
            axis = (end - other) / max(float(np.hypot(*(end - other))), 1e-12)
            for copy in range(copies + 1):
                a = np.deg2rad(rng.uniform(-angle_jitter_deg, angle_jitter_deg))
                out = np.array([np.cos(a) * axis[0] - np.sin(a) * axis[1], np.sin(a) * axis[0] + np.cos(a) * axis[1]])
                normal = np.array([-out[1], out[0]])
                if copy < copies:
                    along, target = rng.uniform(-along_jitter_mm, along_jitter_mm), float(tip_end)
                else:
                    along, target = rng.choice([-1.0, 1.0]) * rng.uniform(*misplaced_mm), 0.5
                at = end + k * (along * out + rng.uniform(-across_jitter_mm, across_jitter_mm) * normal)
                patches.append(end_patch(frame, at, out, k))
                targets.append(target)
    if not patches:
        return np.zeros((0, 3, PATCH_ROWS, PATCH_COLS), np.float32), np.zeros(0, np.float32)
    return np.stack(patches), np.asarray(targets, dtype=np.float32)
