"""``msx plan-path``: write a tip reference path (path.yaml), checked against the rig, with a preview."""

from __future__ import annotations

from pathlib import Path

import click

from magsuture_cli._common import Number

_MM = Number(0, 1000, min_open=True)
_COMMON = [
    click.option("--speed", "speed_mm_s", type=Number(0, 100, min_open=True), default=0.2, help="Reference speed v_des along the path, mm/s."),
    click.option("--out", "out", type=click.Path(dir_okay=False), required=True, help="Path YAML to write."),
    click.option("--preview", type=click.Path(dir_okay=False), default=None, help="Also draw the path over the dish to this PNG."),
    click.option("--rig", "rig_name", default="default", help="Rig name or rig YAML the path must suit."),
    click.option("--margin", "margin_mm", type=Number(0, 100), default=None, help="Needle ends must stay this far inside the rim, mm [default: rig margin + 2]."),
    click.option("--speed-margin", type=Number(1, 100), default=2.0, help="The rig must reach this multiple of --speed along the path (1: just --speed)."),
]


def _common(fn):
    for option in reversed(_COMMON):
        fn = option(fn)
    return fn


from magsuture.errors import InputError  # noqa: E402 - light, and needed by _finish's except


def _finish(path, out: str, preview: str | None, rig_name: str, margin_mm: float | None, speed_margin: float) -> None:
    from magsuture.control.planning import FeasibilityConfig, check_path, require_feasible
    from magsuture.formats.outputs import check_output
    from magsuture.formats.path import write_path
    from magsuture.rig import load_rig

    rig = load_rig(rig_name)
    if margin_mm is not None and margin_mm >= rig.dish_radius_m * 1e3:
        raise InputError(f"--margin {margin_mm:g} mm: leaves no workspace in the {rig.dish_diameter_m * 1e3:g} mm dish")
    rig_file = rig_name if Path(rig_name).is_file() else None
    check_output(out, "path", inputs=[rig_file])
    if preview:
        check_output(preview, "image", inputs=[rig_file, out], option="--preview")
    try:
        check = check_path(path, rig, FeasibilityConfig(margin_mm=margin_mm, speed_margin=speed_margin))
    except InputError as exc:  # a waypoint outside the dish
        raise InputError(f"{out}: the rig cannot follow this path: {exc}") from None
    if preview:
        from magsuture.metrics.plots import draw_path_preview

        draw_path_preview(preview, path, rig, check)
        click.echo(f"wrote {preview}", err=True)
    try:
        require_feasible(check, source=out)
    except InputError:
        if preview:
            click.echo(f"the preview {preview} shows where", err=True)
        raise
    write_path(out, path)
    body = check.body
    click.echo(
        f"{path.kind} path: {len(path.waypoints_mm)} waypoints, {path.length_mm:.1f} mm, {path.duration_s:.1f} s at "
        f"{path.speed_mm_s:g} mm/s; slowest reach {check.capacity_mm_s.min():.2f} mm/s; "
        f"needle backs up tail first on {100 * body.backwards.mean():.0f}% of it"
    )
    click.echo(f"wrote {out}", err=True)


@click.group("plan-path")
def command() -> None:
    """Plan the needle tip's reference path; refuse one the rig cannot follow.

    The path is a polyline in dish millimetres followed at a constant speed
    (paper Sec. IV-C: t_i = t_{i-1} + |q_i - q_{i-1}| / v_des). A path is refused,
    naming the waypoint, when the needle dragged along it would leave the
    workspace or the coils cannot drive the tip fast enough there.
    """


@command.command("running")
@click.option("--tissue-center", nargs=2, type=Number(-1000, 1000), default=(0.0, 0.0), metavar="X Y", help="Centre of the tissue band, dish mm.")
@click.option("--tissue-angle", type=Number(-360, 360), default=90.0, help="Direction of the band's long axis, degrees counter-clockwise from +x.")
@click.option("--tissue-thickness", type=_MM, default=5.0, help="Thickness of the band (across it), mm.")
@click.option("--tissue-length", type=_MM, default=30.0, help="Length of the band (for the preview and scenes), mm.")
@click.option("--passes", type=Number(1, integer=True), default=3, help="Crossings of the tissue (as many as fit in the dish at --spacing).")
@click.option("--bite", "bite_mm", type=_MM, default=3.0, help="Where each pass starts and ends outside the band's edges, mm.")
@click.option("--spacing", "spacing_mm", type=_MM, default=5.0, help="Distance between passes along the band, mm.")
@click.option("--turn", type=click.Choice(["sharp", "round"]), default="sharp", help="Join passes by a straight step or a half circle.")
@_common
def running(tissue_center, tissue_angle, tissue_thickness, tissue_length, passes, bite_mm, spacing_mm, turn, speed_mm_s, out, preview, rig_name, margin_mm, speed_margin) -> None:
    """A running suture: PASSES back-and-forth crossings of a tissue band."""
    from magsuture.control.planning import running_suture
    from magsuture.formats.path import TissueBand

    from magsuture.rig import load_rig

    dish_mm = load_rig(rig_name).dish_diameter_m * 1e3
    if (passes - 1) * spacing_mm > dish_mm:
        # Refused before planning: 100,000 passes would take minutes to plan and then fail the workspace check.
        raise InputError(f"--passes {passes} at --spacing {spacing_mm:g} mm span {(passes - 1) * spacing_mm:g} mm; "
                         f"the dish is {dish_mm:g} mm across (at most {int(dish_mm // spacing_mm) + 1} passes)")
    tissue = TissueBand(tuple(tissue_center), tissue_angle, tissue_thickness, tissue_length)
    path = running_suture(tissue, passes=passes, bite_mm=bite_mm, spacing_mm=spacing_mm, speed_mm_s=speed_mm_s, turn=turn)
    _finish(path, out, preview, rig_name, margin_mm, speed_margin)


# Negative coordinates ("-3,0") look like options to click; unknown "options" are taken as points.
@command.command("waypoints", context_settings={"ignore_unknown_options": True})
@click.argument("points", nargs=-1, required=True, metavar="X,Y X,Y ...")
@_common
def waypoints(points, speed_mm_s, out, preview, rig_name, margin_mm, speed_margin) -> None:
    """Any polyline through the tip positions X,Y (dish mm), in order (e.g. -5,0 5,0 5,4)."""
    import numpy as np

    from magsuture.control.planning import waypoint_path

    parsed = []
    for i, text in enumerate(points):
        try:
            x, y = (float(v) for v in text.split(","))
        except ValueError:
            raise InputError(f"waypoint {i} {text!r}: expected X,Y in mm, e.g. -5.5,0") from None
        if not (np.isfinite(x) and np.isfinite(y)):
            raise InputError(f"waypoint {i} {text!r}: coordinates must be finite numbers of mm")
        parsed.append((x, y))
    _finish(waypoint_path(np.array(parsed), speed_mm_s=speed_mm_s), out, preview, rig_name, margin_mm, speed_margin)


