"""Render the camera's view of a :class:`~magsuture.sim.scene.Scene` with the needle at a given pose.

The image is a stack of layers (:func:`magsuture.sim.textures.build_static_layers`).
Below the needle lies the surface seen through the dish bottom. Above it,
everything acts on what lies below as a per-pixel affine map
``out = below * transmit + emit``: the medium's tint and haze, the blood
(absorbing, and scattering its own colour), the tissue plates and their
shadows, fibres, bubbles, the wall and meniscus, reflections of the ring light
and glare, and the illumination gain. :class:`SceneRenderer` builds that map
once per video, and the camera's exposure of the whole frame without the
needle. A frame then paints the needle (motion-blurred over the shutter time)
and its thread into the ``below`` layer around them, re-exposes only the
strips the needle reaches (optical blur, static sensor noise, tone curve),
JPEG-codes the window around them, and adds fresh sensor noise drawn from a
bank at a random offset to the whole frame.

Windows are aligned to JPEG's 16-pixel blocks and computed with margins for the
blur and the chroma upsampling, so a window is pixel-identical to the same part
of a whole-frame render: no seams for a network to learn.

Ground truth is exact: ``needle_mask`` holds the pixels whose centres lie
inside the needle's outline at the labelled (mid-exposure) pose; the outline's
tip and tail are the axis points at ``+-NEEDLE_LENGTH_MM / 2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from magsuture.errors import InputError
from magsuture.geometry import NEEDLE_DIAMETER_MM, NEEDLE_LENGTH_MM, needle_endpoints, wrap_angle
from magsuture.sim.scene import Scene, ThreadLook
from magsuture.sim.textures import PixelGrid, build_static_layers, polygon_signed_distance, smoothstep

__all__ = ["RenderedFrame", "SceneRenderer", "needle_outline_mm", "end_hidden_by_tissue"]

_BLOCK = 16  # JPEG minimum coded unit with 4:2:0 chroma
_THREAD_NODE_MM = 1.0
_THREAD_CHUNK = 6  # nodes per stretch of thread redrawn at once
_NOISE_PAD = 64
_LUT_SCALE = 1023.0  # linear exposure 1.0 -> LUT index
_LUT_SIZE = 4096  # exposures up to 4x saturate smoothly


@dataclass(frozen=True)
class RenderedFrame:
    """One synthetic camera frame and its exact labels.

    Attributes
    ----------
    frame_bgr : numpy.ndarray, shape (H, W, 3), uint8
        The image, OpenCV BGR order.
    needle_mask : numpy.ndarray, shape (H, W), bool
        Pixels whose centre lies inside the needle's outline, before occlusion.
    visible_mask : numpy.ndarray, shape (H, W), bool
        ``needle_mask`` minus the pixels under tissue.
    tip_visible, tail_visible : bool
        That end of the needle is not hidden by tissue.
    tip_px, tail_px, center_px : numpy.ndarray, shape (2,)
        The labelled pose in image pixels ``(u, v)``.
    theta : float
        The labelled heading, dish frame, radians in (-pi, pi].
    """

    frame_bgr: np.ndarray
    needle_mask: np.ndarray
    visible_mask: np.ndarray
    tip_visible: bool
    tail_visible: bool
    tip_px: np.ndarray
    tail_px: np.ndarray
    center_px: np.ndarray
    theta: float


def _bevel_profile(t: np.ndarray) -> np.ndarray:
    """Half-width of the bevelled tip as a fraction of the radius, ``t`` = 0 at the point, 1 at the bevel's heel."""
    t = np.clip(t, 0.0, 1.0)
    return 1.0 - (1.0 - t) ** 2


def needle_outline_mm(center_mm, theta: float, *, bevel_length_mm: float, points: int = 24) -> np.ndarray:
    """The needle's silhouette as a polygon in the dish frame.

    A cylinder of :data:`NEEDLE_DIAMETER_MM` whose flat tail lies at
    ``-NEEDLE_LENGTH_MM / 2`` along the heading and whose bevel narrows to the
    point at ``+NEEDLE_LENGTH_MM / 2`` over ``bevel_length_mm``.

    Returns
    -------
    numpy.ndarray, shape (2 * points + 3, 2)
        Vertices in mm, the tip first.
    """
    c = np.asarray(center_mm, dtype=float).reshape(2)
    h = np.array([math.cos(theta), math.sin(theta)])
    n = np.array([-h[1], h[0]])
    half_l, radius = NEEDLE_LENGTH_MM / 2.0, NEEDLE_DIAMETER_MM / 2.0
    t = np.linspace(0.0, 1.0, points + 1)[1:]
    along = half_l - t * bevel_length_mm
    width = radius * _bevel_profile(t)
    side = [c + a * h + w * n for a, w in zip(along, width)]
    other = [c + a * h - w * n for a, w in zip(along, width)]
    tail = [c - half_l * h + radius * n, c - half_l * h - radius * n]
    return np.array([c + half_l * h] + side + tail + other[::-1])


def end_hidden_by_tissue(point_mm, polygons_mm: list[np.ndarray], radius_mm: float) -> bool:
    """Whether a disc of ``radius_mm`` around a needle end touches any tissue polygon."""
    p = np.asarray(point_mm, dtype=float).reshape(2)
    return any(float(polygon_signed_distance(p[0], p[1], poly)) < radius_mm for poly in polygons_mm)


def _sensor_noise(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Unit-variance noise of a colour camera: mostly shared by the channels (demosaicing mixes them)."""
    common = rng.standard_normal(shape, dtype=np.float32)[..., None]
    own = rng.standard_normal(shape + (3,), dtype=np.float32)
    return np.float32(0.8) * common + np.float32(0.6) * own


class _Thread:
    """The suture thread's state in dish mm: a limp, inextensible chain of nodes from the tail.

    In a viscous medium a thread has no inertia and little stiffness: a node
    moves only when the thread before it pulls it taut, so the thread trails
    along the path the tail took and lies still where it is slack.
    """

    def __init__(self, look: ThreadLook, dish_radius_mm: float) -> None:
        self.look = look
        self.limit_mm = dish_radius_mm - 0.8
        self.nodes: np.ndarray | None = None

    def _inside(self, nodes: np.ndarray) -> np.ndarray:
        r = np.hypot(nodes[:, 0], nodes[:, 1])
        over = r > self.limit_mm
        nodes[over] *= (self.limit_mm / r[over])[:, None]
        return nodes

    def lay_out(self, tail_mm: np.ndarray, theta: float) -> None:
        """The resting shape: backwards from the tail, bending with the look's curvature."""
        look = self.look
        n = max(2, int(round(look.length_mm / _THREAD_NODE_MM)) + 1)
        s = np.arange(n - 1) * _THREAD_NODE_MM
        curvature = np.zeros(n - 1)
        for i, (amp, ph) in enumerate(zip(look.curvature_amplitudes, look.curvature_phases)):
            curvature += amp * np.sin(2 * math.pi * (i + 1) * s / look.length_mm + ph)
        heading = theta + math.pi + look.start_angle + np.cumsum(curvature) * _THREAD_NODE_MM
        steps = _THREAD_NODE_MM * np.column_stack([np.cos(heading), np.sin(heading)])
        self.nodes = self._inside(np.asarray(tail_mm, float) + np.vstack([np.zeros(2), np.cumsum(steps, axis=0)]))

    def follow(self, tail_mm: np.ndarray, center_mm: np.ndarray, theta: float) -> None:
        """Move the chain after the needle moved to ``(center_mm, theta)`` with its tail at ``tail_mm``."""
        if self.nodes is None:
            self.lay_out(tail_mm, theta)
            return
        nodes = self.nodes
        nodes[0] = tail_mm
        # The needle pushes slack thread aside instead of passing over it.
        h = np.array([math.cos(theta), math.sin(theta)])
        rel = nodes[1:] - center_mm
        a = np.clip(rel @ h, -NEEDLE_LENGTH_MM / 2, NEEDLE_LENGTH_MM / 2)
        off = rel - a[:, None] * h
        dist = np.hypot(off[:, 0], off[:, 1])
        clear = NEEDLE_DIAMETER_MM / 2 + self.look.width_mm / 2
        push = (dist < clear) & (np.abs(a) < NEEDLE_LENGTH_MM / 2 - 0.3)
        last_pushed = 0
        if np.any(push):
            side = np.where(dist[push, None] > 1e-9, off[push] / np.maximum(dist[push, None], 1e-9),
                            np.array([-h[1], h[0]]))
            nodes[1:][push] = center_mm + a[push, None] * h + side * clear
            last_pushed = int(np.nonzero(push)[0].max()) + 1
        pts = nodes.tolist()
        px, py = pts[0]
        for i in range(1, len(pts)):
            x, y = pts[i]
            dx, dy = x - px, y - py
            d = math.hypot(dx, dy)
            if d > _THREAD_NODE_MM:
                f = _THREAD_NODE_MM / d
                x, y = px + dx * f, py + dy * f
                pts[i] = [x, y]
            elif i > last_pushed:
                break  # slack from here on: nothing further moves
            px, py = x, y
        self.nodes = self._inside(np.asarray(pts))


class SceneRenderer:
    """Frames of one scene at given needle poses; the static layers are built once here.

    Parameters
    ----------
    scene : Scene
        Everything that is fixed during the video; its ``texture_seed`` fixes the textures.
    rng : numpy.random.Generator
        Per-frame randomness (sensor noise); the same seed and the same calls give the same frames.
    end_radius_mm : float
        An end counts as hidden when a disc of this radius around it touches tissue.
    thread_budget : int
        Most stretches of moving thread redrawn per frame (the one at the tail always is);
        the far thread catches up over the next frames. Keeps a frame's cost bounded.

    Notes
    -----
    The renderer keeps the suture thread's state, so a frame depends on the
    poses rendered before it: render a video's frames in order.
    """

    def __init__(self, scene: Scene, rng: np.random.Generator, *, end_radius_mm: float = 0.5,
                 thread_budget: int = 3) -> None:
        self.scene = scene
        self.dish = scene.dish
        self._rng = rng
        self._end_radius_mm = float(end_radius_mm)
        self._thread_budget = max(1, int(thread_budget))
        self._width, self._height = scene.image_size
        self._k = self.dish.px_per_mm
        self._half_l = NEEDLE_LENGTH_MM / 2.0 * self._k
        self._radius = NEEDLE_DIAMETER_MM / 2.0 * self._k
        # How far beyond its outline the needle changes the image: anti-aliasing and contact shadow.
        self._reach_px = 2.5 * (1.5 * self._radius + 1.0) + 2.0
        self._grid = PixelGrid.of(self.dish, self._width, self._height)
        tex_rng = np.random.default_rng(scene.texture_seed)
        self._polygons_mm = scene.tissue_polygons_mm()
        self._layers = build_static_layers(scene, self._grid, tex_rng)
        cam = scene.camera
        self._sigma0 = cam.noise_sigma / 255.0
        self._blur_sigma = cam.defocus_sigma_px
        self._blur_ksize = 2 * int(math.ceil(3.0 * self._blur_sigma)) + 1 if self._blur_sigma > 0.05 else 0
        self._lut = self._tone_curve(cam.gamma)
        self._static_noise = _sensor_noise(tex_rng, (self._height, self._width))
        bank = 0.85 * cam.noise_sigma * _sensor_noise(tex_rng, (self._height + _NOISE_PAD, self._width + _NOISE_PAD))
        self._bank_pos = np.clip(np.rint(bank), 0, 255).astype(np.uint8)
        self._bank_neg = np.clip(np.rint(-bank), 0, 255).astype(np.uint8)
        self._pre = self._expose((0, 0, self._width, self._height), None)
        self._base = self._compress(self._pre).copy()
        self._thread = _Thread(scene.thread, self.dish.radius_mm) if scene.thread.present else None
        self._thread_drawn: np.ndarray | None = None

    @property
    def tissue_mask(self) -> np.ndarray:
        """Pixels whose centre lies under a tissue plate, (H, W) bool."""
        return self._layers.tissue_mask

    @property
    def static_frame(self) -> np.ndarray:
        """The finished frame without the needle (with the thread where it was last drawn), (H, W, 3) uint8."""
        return self._base

    def _px(self, xy) -> np.ndarray:
        return self.dish.mm_to_px(np.asarray(xy, dtype=float))

    # ------------------------------------------------------------------ camera

    @staticmethod
    def _tone_curve(gamma: float) -> np.ndarray:
        """8-bit output of linear exposures ``i / _LUT_SCALE``: a soft shoulder instead of clipping, then gamma."""
        x = np.arange(_LUT_SIZE) / _LUT_SCALE
        knee = 0.82
        y = np.where(x > knee, knee + (1 - knee) * np.tanh((x - knee) / (1 - knee)), x) ** gamma
        return np.clip(np.rint(y * 255.0), 0, 255).astype(np.uint8)

    def _expose(self, box: tuple[int, int, int, int], draw,
                painted: tuple[np.ndarray, int, int] | None = None) -> np.ndarray:
        """The camera's 8-bit image (before compression) of the window ``box`` = (u0, v0, u1, v1).

        Composites the layers, blurs (reading a margin around the window, so the
        result equals the same pixels of a whole-frame exposure), adds the static
        share of the sensor noise and applies the tone curve. ``draw(below, u0, v0)``
        paints the needle and thread into the ``below`` layer of the computation
        window, whose top-left pixel is ``(u0, v0)``. Or ``painted = (below, pu, pv)``
        gives a ``below`` layer already painted over a larger window with top-left ``(pu, pv)``.
        """
        u0, v0, u1, v1 = box
        bm = self._blur_ksize // 2 + 1
        cu0, cv0 = max(0, u0 - bm), max(0, v0 - bm)
        cu1, cv1 = min(self._width, u1 + bm), min(self._height, v1 + bm)
        layers = self._layers
        if painted is not None:
            array, pu, pv = painted
            below = array[cv0 - pv:cv1 - pv, cu0 - pu:cu1 - pu]
        else:
            below = layers.bottom[cv0:cv1, cu0:cu1].copy()
            if draw is not None:
                draw(below, cu0, cv0)
        out = below * layers.transmit[cv0:cv1, cu0:cu1]
        out += layers.emit[cv0:cv1, cu0:cu1]
        if self._blur_ksize:
            out = cv2.GaussianBlur(out, (self._blur_ksize, self._blur_ksize), self._blur_sigma,
                                   borderType=cv2.BORDER_REFLECT_101)
        out = out[v0 - cv0:v1 - cv0, u0 - cu0:u1 - cu0]
        # Shot plus read noise, stronger in bright pixels. This share is frozen into the
        # video (fixed pattern, and what the codec sees); the temporal share comes per frame.
        sigma = np.sqrt(np.maximum(0.25 + 1.5 * out, 0.0)) * np.float32(0.5 * self._sigma0)
        out += sigma * self._static_noise[v0:v1, u0:u1]
        np.multiply(out, np.float32(_LUT_SCALE), out=out)
        np.clip(out + np.float32(0.5), 0, _LUT_SIZE - 1, out=out)
        return self._lut[out.astype(np.uint16)]

    def _windows(self, box: tuple[int, int, int, int]):
        """The window ``box`` widened to whole JPEG blocks, and that plus one block each side for the codec."""
        a = _BLOCK if self.scene.camera.jpeg_quality else 1
        t = (max(0, (box[0] // a) * a), max(0, (box[1] // a) * a),
             min(self._width, -(-box[2] // a) * a), min(self._height, -(-box[3] // a) * a))
        # One block more on every side: the decoder's chroma upsampling reads neighbours.
        m = _BLOCK if self.scene.camera.jpeg_quality else 0
        j = (max(0, t[0] - m), max(0, t[1] - m), min(self._width, t[2] + m), min(self._height, t[3] + m))
        return t, j

    def _compress(self, image: np.ndarray) -> np.ndarray:
        quality = self.scene.camera.jpeg_quality
        if not quality:
            return image
        _, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
        return cv2.imdecode(buf, cv2.IMREAD_COLOR)

    def _update_base(self, box: tuple[int, int, int, int], draw) -> None:
        """Re-expose ``box`` of the cached frame (with what ``draw`` paints) and re-compress around it."""
        t, j = self._windows(box)
        if t[2] <= t[0] or t[3] <= t[1]:
            return
        self._pre[t[1]:t[3], t[0]:t[2]] = self._expose(t, draw)
        coded = self._compress(self._pre[j[1]:j[3], j[0]:j[2]])
        self._base[t[1]:t[3], t[0]:t[2]] = coded[t[1] - j[1]:t[3] - j[1], t[0] - j[0]:t[2] - j[0]]

    def _strips(self, t: tuple[int, int, int, int], hull: np.ndarray):
        """Windows, one per band of block rows of ``t``, covering every pixel within blur reach of ``hull``."""
        u0, v0, u1, v1 = t
        mask = np.zeros((v1 - v0, u1 - u0), np.uint8)
        cv2.fillConvexPoly(mask, np.rint((hull - [u0, v0]) * 16).astype(np.int32), 1, cv2.LINE_8, 4)
        bm = self._blur_ksize // 2 + 1
        for r0 in range(v0, v1, _BLOCK):
            r1 = min(v1, r0 + _BLOCK)
            cols = np.flatnonzero(mask[max(0, r0 - bm - v0):min(v1, r1 + bm) - v0].any(axis=0))
            if cols.size:
                yield (max(u0, u0 + int(cols[0]) - bm), r0, min(u1, u0 + int(cols[-1]) + 1 + bm), r1)

    # ------------------------------------------------------------------ needle

    def _poses_px(self, center_mm: np.ndarray, theta: float, velocity: np.ndarray, omega: float, dt_s: float):
        """Image poses ``(cu, cv, du, dv)`` sampled over the exposure (motion blur), and the mid-exposure pose."""
        exposure = min(self.scene.camera.exposure_s, dt_s)
        travel_px = (float(np.hypot(*velocity)) + abs(omega) * NEEDLE_LENGTH_MM / 2.0) * exposure * self._k
        n = int(np.clip(math.ceil(travel_px / 0.75), 1, 12))
        times = (np.arange(n) + 0.5) / n * exposure - exposure / 2.0 if n > 1 else np.zeros(1)
        centers = self._px(center_mm[None, :] + times[:, None] * velocity[None, :])
        thetas = theta + omega * times
        # The image's v axis points down: dish heading theta is the image direction (cos, -sin).
        poses = [(float(c[0]), float(c[1]), math.cos(t), -math.sin(t)) for c, t in zip(centers, thetas)]
        c = self._px(center_mm)
        return poses, (float(c[0]), float(c[1]), math.cos(theta), -math.sin(theta))

    def _needle_frame(self, pu: np.ndarray, pv: np.ndarray, du: float, dv: float):
        """Axis coordinates (along tail->tip, across) of points relative to the centre, and a signed distance.

        The signed distance is exact in sign (the outline) and close to Euclidean
        near it (for anti-aliasing); pixels.
        """
        along = pu * du + pv * dv
        across = pv * du - pu * dv
        bevel = self.scene.needle.bevel_length_mm * self._k
        half_w = self._radius * _bevel_profile((self._half_l - along) / bevel)
        sd = np.maximum(np.maximum(np.abs(across) - half_w, along - self._half_l), -self._half_l - along)
        return along, across, sd

    def _hull(self, poses, extra_px: float) -> np.ndarray:
        """Convex hull (K, 2) in image pixels of the needle at all ``poses``, grown by ``extra_px``."""
        half_l, half_w = self._half_l + extra_px, self._radius + extra_px
        corners = [(cu + sa * half_l * du - sb * half_w * dv, cv + sa * half_l * dv + sb * half_w * du)
                   for cu, cv, du, dv in poses for sa in (-1.0, 1.0) for sb in (-1.0, 1.0)]
        return cv2.convexHull(np.asarray(corners, np.float32)).reshape(-1, 2)

    def _support(self, poses, u0: int, v0: int, w: int, h: int, extra_px: float):
        """Flat indices (and pixel coordinates) of a window's pixels within ``extra_px`` of any pose's needle."""
        hull = self._hull(poses, extra_px) - np.float32([u0, v0])
        mask = np.zeros((h, w), np.uint8)
        cv2.fillConvexPoly(mask, np.rint(hull * 16).astype(np.int32), 1, cv2.LINE_8, 4)
        idx = np.flatnonzero(mask)
        return idx, (idx % w + u0).astype(np.float32), (idx // w + v0).astype(np.float32)

    def _draw_needle(self, below: np.ndarray, u0: int, v0: int, poses, label) -> None:
        look = self.scene.needle
        h, w = below.shape[:2]
        k, radius, half_l = self._k, self._radius, self._half_l
        flat = below.reshape(-1, 3)
        # A soft contact shadow on the dish bottom where the needle rests.
        idx, uu, vv = self._support([label], u0, v0, w, h, self._reach_px)
        if idx.size:
            cu, cv, du, dv = label
            along, across, _ = self._needle_frame(uu - cu, vv - cv, du, dv)
            gap = np.hypot(np.maximum(np.abs(along) - half_l, 0.0), np.maximum(np.abs(across) - radius, 0.0))
            flat[idx] *= (1.0 - look.contact_shadow * np.exp(-(gap / (1.5 * radius + 1.0)) ** 2))[:, None]
        idx, uu, vv = self._support(poses, u0, v0, w, h, 1.5)
        if idx.size == 0:
            return
        steel = np.asarray(look.steel_bgr, np.float32)
        bevel = look.bevel_length_mm * k
        s0, sw = look.specular_offset, look.specular_width
        alpha = np.zeros(idx.size, np.float32)
        paint = np.zeros((idx.size, 3), np.float32)
        for cu, cv, du, dv in poses:
            along, across, sd = self._needle_frame(uu - cu, vv - cv, du, dv)
            cover = np.clip(0.5 - sd, 0.0, 1.0)
            s = np.clip(across / radius, -1.0, 1.0)
            # Polished cylinder under an off-centre ring light: dark flanks, one side a little
            # lighter, a sharp highlight line off the axis and a weaker one on the other side.
            body = (look.edge_darkness + (1.0 - look.edge_darkness) * np.sqrt(1.0 - s * s) ** 0.6) * (1.0 + 0.2 * s)
            wobble = 1.0 + 0.18 * np.sin(along / (2.3 * k) + 1.3) * np.sin(along / (0.9 * k))
            spec = look.specular * wobble * (np.exp(-((s - s0) / sw) ** 2) + 0.3 * np.exp(-((s + 0.8 * s0) / sw) ** 2))
            colour = steel * body[:, None] + spec[:, None]
            # The bevel's flat face, and the lumen it opens (glue, the first magnet).
            near_tip = along > half_l - bevel - 0.5
            if np.any(near_tip):
                a_t, c_t = along[near_tip], across[near_tip]
                face = smoothstep(half_l - bevel - 0.5, half_l - bevel + 1.0, a_t)[:, None]
                bevel_face = steel * look.bevel_brightness + 0.3 * spec[near_tip, None]
                tip_colour = colour[near_tip] * (1 - face) + bevel_face * face
                lumen = (((a_t - (half_l - 0.62 * bevel)) / (0.3 * bevel)) ** 2
                         + (c_t / (0.42 * radius + 0.3)) ** 2 < 1.0)
                tip_colour[lumen] *= 0.45
                colour[near_tip] = tip_colour
            alpha += cover
            paint += cover[:, None] * colour
        n = np.float32(len(poses))
        flat[idx] = flat[idx] * (1.0 - alpha / n)[:, None] + paint / n

    def _needle_mask(self, label, box: tuple[int, int, int, int]) -> np.ndarray:
        mask = np.zeros((self._height, self._width), bool)
        u0, v0, u1, v1 = box
        if u1 <= u0 or v1 <= v0:
            return mask
        idx, uu, vv = self._support([label], u0, v0, u1 - u0, v1 - v0, 2.0)
        cu, cv, du, dv = label
        inside = self._needle_frame(uu.astype(float) - cu, vv.astype(float) - cv, du, dv)[2] <= 0.0
        window = np.zeros((v1 - v0) * (u1 - u0), bool)
        window[idx[inside]] = True
        mask[v0:v1, u0:u1] = window.reshape(v1 - v0, u1 - u0)
        return mask

    # ------------------------------------------------------------------ thread

    def _thread_polyline_px(self, nodes_mm: np.ndarray) -> np.ndarray:
        pts = self._px(nodes_mm)
        for _ in range(2):  # Chaikin corner cutting: a smooth curve through the nodes
            q = 0.75 * pts[:-1] + 0.25 * pts[1:]
            r = 0.25 * pts[:-1] + 0.75 * pts[1:]
            mid = np.empty((2 * len(q), 2))
            mid[0::2], mid[1::2] = q, r
            pts = np.vstack([pts[:1], mid, pts[-1:]])
        return pts

    def _draw_thread(self, below: np.ndarray, u0: int, v0: int) -> None:
        if self._thread_drawn is None:
            return
        look = self.scene.thread
        h, w = below.shape[:2]
        pts = np.rint((self._thread_polyline_px(self._thread_drawn) - [u0, v0]) * 16).astype(np.int32)
        canvas = np.zeros((h, w), np.uint8)
        thickness = max(1, int(round(look.width_mm * self._k)))
        cv2.polylines(canvas, [pts], False, 255, thickness, cv2.LINE_AA, shift=4)
        idx = np.flatnonzero(canvas)
        if idx.size == 0:
            return
        alpha = (canvas.reshape(-1)[idx].astype(np.float32) * np.float32(look.opacity / 255.0))[:, None]
        colour = np.broadcast_to(np.asarray(look.colour_bgr, np.float32), (idx.size, 3))
        if thickness >= 3:
            # A twisted thread shows a lighter crest along its middle.
            core = np.zeros((h, w), np.uint8)
            cv2.polylines(core, [pts], False, 255, 1, cv2.LINE_AA, shift=4)
            colour = colour * (1.0 + 0.4 * core.reshape(-1)[idx, None].astype(np.float32) / 255.0)
        flat = below.reshape(-1, 3)
        flat[idx] = flat[idx] * (1.0 - alpha) + alpha * colour

    def _refresh_thread(self) -> None:
        """Redraw the cached frame where the thread moved, a few stretches per frame, the tail's first."""
        new = self._thread.nodes
        pad = self.scene.thread.width_mm * self._k + 3.0
        n = len(new)
        chunks = range(0, n, _THREAD_CHUNK)
        if self._thread_drawn is None:
            self._thread_drawn = new.copy()
            chosen = list(chunks)
            old = new
        else:
            old = self._thread_drawn.copy()
            moved = np.max(np.abs(new - old), axis=1)
            lag = [float(moved[j:j + _THREAD_CHUNK].max()) for j in chunks]
            dirty = [j for j, d in zip(chunks, lag) if d > 0.02]
            if not dirty:
                return
            first = [j for j in dirty if j == 0]
            rest = sorted((j for j in dirty if j != 0), key=lambda j: -lag[j // _THREAD_CHUNK])
            chosen = (first + rest)[: self._thread_budget]
        for j in chosen:
            self._thread_drawn[j:j + _THREAD_CHUNK] = new[j:j + _THREAD_CHUNK]
            # Two nodes either side: the smoothed curve there changes too.
            a, b = max(0, j - 2), min(n, j + _THREAD_CHUNK + 2)
            pts = self._px(np.vstack([old[a:b], self._thread_drawn[a:b]]))
            lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
            self._update_base((int(lo[0]), int(lo[1]), int(math.ceil(hi[0])), int(math.ceil(hi[1]))),
                              self._draw_thread)

    def reset_thread(self) -> None:
        """Forget the thread: the next frame lays it out afresh behind the needle."""
        if self._thread is not None:
            self._thread.nodes = None
        if self._thread_drawn is not None:
            self._thread_drawn = None
            self._pre = self._expose((0, 0, self._width, self._height), None)
            self._base = self._compress(self._pre).copy()

    # ------------------------------------------------------------------ frames

    def render(
        self,
        center_mm,
        theta: float,
        *,
        velocity_mm_s=(0.0, 0.0),
        omega: float = 0.0,
        dt_s: float = 1.0 / 60.0,
    ) -> RenderedFrame:
        """The camera frame with the needle at a pose, and its labels.

        Parameters
        ----------
        center_mm : array_like, shape (2,)
            Needle centre in the dish frame (mm), at mid-exposure.
        theta : float
            Heading (tail to tip) in the dish frame, radians.
        velocity_mm_s : array_like, shape (2,)
            Centre velocity during the exposure (motion blur), mm/s.
        omega : float
            Turning rate during the exposure, rad/s.
        dt_s : float
            Frame interval; the shutter stays open ``min(exposure_s, dt_s)``.

        Returns
        -------
        RenderedFrame
        """
        center = np.asarray(center_mm, dtype=float).reshape(-1)
        velocity = np.asarray(velocity_mm_s, dtype=float).reshape(-1)
        if center.shape != (2,) or not np.all(np.isfinite(center)):
            raise InputError(f"center_mm must be two finite numbers (mm), got {center_mm!r}")
        if velocity.shape != (2,) or not np.all(np.isfinite(velocity)):
            raise InputError(f"velocity_mm_s must be two finite numbers (mm/s), got {velocity_mm_s!r}")
        if not (math.isfinite(theta) and math.isfinite(omega)):
            raise InputError(f"theta and omega must be finite numbers (rad, rad/s), got {theta!r}, {omega!r}")
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise InputError(f"dt_s must be a positive number of seconds, got {dt_s!r}")
        theta = float(wrap_angle(theta))
        tip_mm, tail_mm = needle_endpoints(center, theta)
        if self._thread is not None:
            self._thread.follow(tail_mm, center, theta)
            self._refresh_thread()

        poses, label = self._poses_px(center, theta, velocity, float(omega), float(dt_s))
        hull = self._hull(poses + [label], self._reach_px)
        lo, hi = hull.min(axis=0) - 1.0, hull.max(axis=0) + 1.0
        box = (int(math.floor(lo[0])), int(math.floor(lo[1])), int(math.ceil(hi[0])), int(math.ceil(hi[1])))

        def draw(below: np.ndarray, u0: int, v0: int) -> None:
            self._draw_thread(below, u0, v0)
            self._draw_needle(below, u0, v0, poses, label)

        # Temporal sensor noise: the bank at a fresh random offset, added with saturation.
        ou, ov = (int(x) for x in self._rng.integers(0, _NOISE_PAD + 1, 2))
        pos = self._bank_pos[ov:ov + self._height, ou:ou + self._width]
        neg = self._bank_neg[ov:ov + self._height, ou:ou + self._width]
        frame = cv2.subtract(cv2.add(self._base, pos), neg)
        t, j = self._windows(box)
        if t[2] > t[0] and t[3] > t[1]:
            # Re-expose only the strips the needle reaches, then code the window as the camera would.
            # Paint once over the whole window, expose strip by strip.
            bm = self._blur_ksize // 2 + 1
            pu, pv = max(0, t[0] - bm), max(0, t[1] - bm)
            below = self._layers.bottom[pv:min(self._height, t[3] + bm), pu:min(self._width, t[2] + bm)].copy()
            draw(below, pu, pv)
            window = self._pre[j[1]:j[3], j[0]:j[2]].copy()
            for s in self._strips(t, hull):
                window[s[1] - j[1]:s[3] - j[1], s[0] - j[0]:s[2] - j[0]] = self._expose(s, None, (below, pu, pv))
            coded = self._compress(window)[t[1] - j[1]:t[3] - j[1], t[0] - j[0]:t[2] - j[0]]
            win = (slice(t[1], t[3]), slice(t[0], t[2]))
            frame[win] = cv2.subtract(cv2.add(coded, pos[win]), neg[win])
        needle_mask = self._needle_mask(label, t)
        return RenderedFrame(
            frame_bgr=frame,
            needle_mask=needle_mask,
            visible_mask=needle_mask & ~self._layers.tissue_mask,
            tip_visible=not end_hidden_by_tissue(tip_mm, self._polygons_mm, self._end_radius_mm),
            tail_visible=not end_hidden_by_tissue(tail_mm, self._polygons_mm, self._end_radius_mm),
            tip_px=self._px(tip_mm),
            tail_px=self._px(tail_mm),
            center_px=self._px(center),
            theta=theta,
        )
