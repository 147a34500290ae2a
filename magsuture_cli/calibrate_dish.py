"""``msx calibrate-dish``: find the dish rim, write dish.yaml and a preview PNG."""

from __future__ import annotations

from pathlib import Path

import click

from magsuture_cli._common import Number

MAX_FRAMES = 100
"""Most frames in the median image: each is held in memory (1280 x 1024 x 3 bytes), and 15 already remove the needle."""

_YAML_SUFFIXES = (".yaml", ".yml")
_PREVIEW_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


@click.command("calibrate-dish")
@click.argument("source", type=click.Path(dir_okay=False))
@click.option("--out", "out", type=click.Path(dir_okay=False), default=None, help="Output YAML [default: SOURCE stem + .dish.yaml].")
@click.option("--preview", type=click.Path(dir_okay=False), default=None, help="Preview PNG with the fitted circle [default: beside --out].")
@click.option("--center", nargs=2, type=Number(-1e6, 1e6), default=None, metavar="U V", help="Dish centre in pixels; skips detection (with --radius).")
@click.option("--radius", type=Number(0, 1e6, min_open=True), default=None, help="Inner rim radius in pixels; skips detection (with --center).")
@click.option("--diameter-mm", type=Number(0, 1000, min_open=True), default=85.0, help="Real inner diameter of the dish, mm.")
@click.option("--frames", "max_frames", type=Number(1, MAX_FRAMES, integer=True), default=15, help="Frames sampled for the median image.")
@click.option("--min-quality", type=Number(0, 1), default=0.45, help="Refuse a circle scoring below this (0-1).")
def command(source: str, out: str | None, preview: str | None, center, radius, diameter_mm: float, max_frames: int, min_quality: float) -> None:
    """Find the Petri dish's inner rim in SOURCE (a video or an image) and write its calibration.

    Writes centre, radius, diameter and a quality score to dish.yaml, and a PNG
    with the fitted circle drawn. Exits 1 without writing when no convincing
    circle exists, and writes neither file unless both can be written.
    """
    from magsuture.calib import DishDetectConfig, detect_dish, draw_dish_preview, median_frame
    from magsuture.errors import InputError
    from magsuture.geometry import DishCalibration
    from magsuture.video import open_source

    src_path = Path(source)
    out_path = Path(out) if out else src_path.with_name(src_path.stem + ".dish.yaml")
    preview_path = Path(preview) if preview else out_path.with_suffix(".png")
    if (center is None) != (radius is None):
        raise click.UsageError("--center and --radius go together")
    _check_outputs(src_path, out_path, preview_path, preview_given=preview is not None)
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
    _write_outputs(out_path, preview_path, dish, draw_dish_preview(image, detection, dish), source=str(src_path))
    q = "given by hand" if dish.quality is None else f"quality {dish.quality:.2f}"
    click.echo(f"dish: centre ({dish.center_px[0]:.2f}, {dish.center_px[1]:.2f}) px, radius {dish.radius_px:.2f} px, "
               f"{dish.mm_per_px * 1000:.1f} um/px, {q}")
    click.echo(f"wrote {out_path} and {preview_path}", err=True)


def _check_outputs(source: Path, out: Path, preview: Path, *, preview_given: bool) -> None:
    """Refuse, before any work, outputs that would replace an input or another file, or cannot be written.

    The YAML must end in .yaml or .yml: only then does a later run recognise it
    as a dish file it may replace. The preview must be an image OpenCV can write.
    """
    from magsuture.errors import InputError
    from magsuture.formats.outputs import check_output

    preview_option = "--preview" if preview_given else "--preview (default: --out with .png)"
    if out.suffix.lower() not in _YAML_SUFFIXES:
        raise InputError(f"--out {out}: expected a .yaml file name (found suffix '{out.suffix}')")
    if preview.suffix.lower() not in _PREVIEW_SUFFIXES:
        raise InputError(f"{preview_option} {preview}: expected an image file name "
                         f"({', '.join(_PREVIEW_SUFFIXES)}; found suffix '{preview.suffix}')")
    check_output(out, "dish", inputs=[source])
    check_output(preview, "image", inputs=[source, out], option=preview_option)  # by content: a text file named p.png is kept


def _write_outputs(out: Path, preview: Path, dish, image, *, source: str) -> None:
    """Write the preview and the YAML, each atomically, the YAML last; on a failure neither is left new.

    The image is encoded before anything is written (an encoder failure writes
    nothing); a failure after the preview is in place removes it again unless it
    replaced an earlier preview.
    """
    import cv2

    from magsuture.errors import InputError
    from magsuture.formats.common import atomic_path
    from magsuture.formats.dish import write_dish

    ok, encoded = cv2.imencode(preview.suffix.lower(), image)
    if not ok:
        raise InputError(f"--preview {preview}: OpenCV cannot encode a '{preview.suffix}' image")
    preview_existed = preview.exists()
    try:
        with atomic_path(out) as tmp_yaml:
            write_dish(tmp_yaml, dish, source=source)
            with atomic_path(preview) as tmp_png:
                tmp_png.write_bytes(encoded.tobytes())
            # The YAML is renamed into place as this block ends: last, so a dish.yaml always has its preview.
    except BaseException:
        # The preview is new only if the YAML's rename failed after it; a failed command leaves no output.
        if not preview_existed:
            preview.unlink(missing_ok=True)
        raise
