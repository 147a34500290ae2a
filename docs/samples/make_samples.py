"""Regenerate the sample frames in this folder and measure the renderer's speed.

Usage: ``python docs/samples/make_samples.py [--seed N] [--frames N]``

For each category A-D it draws one scene at the paper's 1280 x 1024, drives the
needle for a second (so the suture thread trails it and the frame shows motion
blur), writes the last frame at half size as ``category_X.png`` and prints the
frames per second of :meth:`SceneRenderer.render` over that second, single
threaded. To keep the repository small the PNGs are reduced to a 256-colour
dithered palette (Pillow, which matplotlib brings); pass ``--full-colour`` to
keep all colours (about 500 KB a file). ``--crops`` also writes full-resolution
crops around the needle (``crop_X.png``) to look at the detail.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from magsuture.sim.render import SceneRenderer  # noqa: E402
from magsuture.sim.scene import CATEGORIES, sample_scene  # noqa: E402


def _write_png(path: Path, image_bgr: np.ndarray, *, palette: bool) -> None:
    if not palette:
        cv2.imwrite(str(path), image_bgr, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        return
    from PIL import Image

    rgb = Image.fromarray(np.ascontiguousarray(image_bgr[..., ::-1]))
    rgb.quantize(colors=256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.FLOYDSTEINBERG).save(
        path, format="PNG", optimize=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=2024, help="seed of the scenes and the sensor noise")
    parser.add_argument("--frames", type=int, default=60, help="frames per category (60 = one second at 60 FPS)")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent, help="folder for the PNGs")
    parser.add_argument("--full-colour", action="store_true", help="write 24-bit PNGs instead of palette ones")
    parser.add_argument("--crops", action="store_true", help="also write full-resolution crops around the needle")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    dt = 1.0 / 60.0
    for i, category in enumerate(CATEGORIES):
        rng = np.random.default_rng(args.seed + i)
        scene = sample_scene(category, rng)
        start = time.perf_counter()
        renderer = SceneRenderer(scene, rng)
        setup_s = time.perf_counter() - start
        center, theta = np.array([-6.0, -4.0]) + rng.uniform(-3, 3, 2), float(rng.uniform(-math.pi, math.pi))
        speed, times = 6.0, []
        for k in range(args.frames):
            omega = 1.5 * math.sin(2.0 * k * dt)
            velocity = speed * np.array([math.cos(theta), math.sin(theta)])
            start = time.perf_counter()
            frame = renderer.render(center, theta, velocity_mm_s=velocity, omega=omega, dt_s=dt)
            times.append(time.perf_counter() - start)
            center, theta = center + velocity * dt, theta + omega * dt
        half = cv2.resize(frame.frame_bgr, (scene.image_size[0] // 2, scene.image_size[1] // 2),
                          interpolation=cv2.INTER_AREA)
        path = args.out / f"category_{category}.png"
        _write_png(path, half, palette=not args.full_colour)
        if args.crops:
            u, v = (int(round(c)) for c in frame.center_px)
            crop = frame.frame_bgr[max(0, v - 200):v + 200, max(0, u - 250):u + 250]
            _write_png(args.out / f"crop_{category}.png", crop, palette=False)
        per_frame = np.asarray(times[5:])
        print(f"{category}: setup {setup_s:.2f} s, render {1e3 * per_frame.mean():.1f} ms/frame mean "
              f"({1.0 / per_frame.mean():.0f} FPS), p95 {1e3 * np.percentile(per_frame, 95):.1f} ms; "
              f"blood {scene.blood.level}, {len(scene.tissue)} plates, tip_visible={frame.tip_visible}; "
              f"{path} {path.stat().st_size // 1024} KB")


if __name__ == "__main__":
    main()
