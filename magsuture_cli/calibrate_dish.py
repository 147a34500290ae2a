"""``msx calibrate-dish``: find the dish rim, write dish.yaml and a preview PNG."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("calibrate-dish")
@click.argument("source", type=click.Path(dir_okay=False))
@click.option("--out", "out", type=click.Path(dir_okay=False), default=None, help="Output YAML [default: SOURCE stem + .dish.yaml].")
@click.option("--preview", type=click.Path(dir_okay=False), default=None, help="Preview PNG with the fitted circle [default: beside --out].")
@click.option("--center", nargs=2, type=float, default=None, metavar="U V", help="Dish centre in pixels; skips detection (with --radius).")
@click.option("--radius", type=float, default=None, help="Inner rim radius in pixels; skips detection (with --center).")
@click.option("--diameter-mm", type=float, default=85.0, help="Real inner diameter of the dish, mm.")
@click.option("--frames", "max_frames", type=click.IntRange(min=1), default=15, help="Frames sampled for the median image.")
@click.option("--min-quality", type=float, default=0.45, help="Refuse a circle scoring below this (0-1).")
def command(source: str, out: str | None, preview: str | None, center, radius, diameter_mm: float, max_frames: int, min_quality: float) -> None:
    """Find the Petri dish's inner rim in SOURCE (a video or an image) and write its calibration.

    Writes centre, radius, diameter and a quality score to dish.yaml, and a PNG
    with the fitted circle drawn. Exits 1 without writing when no convincing
    circle exists.
    """
    import cv2

    from magsuture.calib import DishDetectConfig, detect_dish, draw_dish_preview, median_frame
    from magsuture.errors import InputError
    from magsuture.formats.dish import write_dish
    from magsuture.frames import DishCalibration
    from magsuture.video import open_source

    src_path = Path(source)
    out_path = Path(out) if out else src_path.with_name(src_path.stem + ".dish.yaml")
    preview_path = Path(preview) if preview else out_path.with_suffix(".png")
    if (center is None) != (radius is None):
        raise click.UsageError("--center and --radius go together")
    with open_source(src_path) as frames_src:
        info = frames_src.info
        image = median_frame((f.image for f in frames_src), max_frames=max_frames, n_total=info.n_frames if info.n_frames > 0 else None)
    h, w = image.shape[:2]
    if center is not None:
        dish = DishCalibration(center_px=tuple(center), radius_px=radius, diameter_mm=diameter_mm, image_size=(w, h), method="manual")
        if not dish.fits_image(w, h):
            raise InputError(f"--center {center[0]} {center[1]} lies outside the {w}x{h} frames of {src_path}")
        detection = None
    else:
        detection = detect_dish(image, DishDetectConfig(max_frames=max_frames, min_quality=min_quality, diameter_mm=diameter_mm))
        dish = detection.dish
    write_dish(out_path, dish, source=str(src_path))
    ok = cv2.imwrite(str(preview_path), draw_dish_preview(image, detection, dish))
    if not ok:
        raise InputError(f"{preview_path}: cannot write the preview PNG")
    q = "given by hand" if dish.quality is None else f"quality {dish.quality:.2f}"
    click.echo(f"dish: centre ({dish.center_px[0]:.2f}, {dish.center_px[1]:.2f}) px, radius {dish.radius_px:.2f} px, "
               f"{dish.mm_per_px * 1000:.1f} um/px, {q}")
    click.echo(f"wrote {out_path} and {preview_path}", err=True)
