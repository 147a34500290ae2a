"""``msx servo``: run the closed loop (simulated or on a rig) along a path; stream servo.h5."""

from __future__ import annotations

from pathlib import Path

import click

from magsuture_cli._common import Number

_SOURCE_HELP = "Frames: sim (the plant), video:FILE (replay) or camera:N (OpenCV camera N)."
_DRIVER_HELP = "Coils: sim (the plant), dry-run (log only), serial:PORT (docs/coil-protocol.md) or package.module:Class."


@click.command("servo")
@click.option("--path", "path_file", type=click.Path(exists=True, dir_okay=False), required=True, help="Reference path YAML (msx plan-path).")
@click.option("--log", "log_file", type=click.Path(dir_okay=False), required=True, help="servo.h5 to write as the loop runs.")
@click.option("--sim", is_flag=True, help="Simulate: the plant is both the frame source and the coils.")
@click.option("--source", default=None, help=_SOURCE_HELP)
@click.option("--driver", default=None, help=_DRIVER_HELP)
@click.option("--driver-option", "driver_options", multiple=True, metavar="KEY=VALUE", help="Keyword argument for a plugin driver (repeatable).")
@click.option("--localizer", type=click.Choice(["network", "truth"]), default=None,
              help="Pose sensor: the network pipeline (the default), or (--sim only) the simulation's true pose.")
@click.option("--model", default=None, help="Network localizer: model directory or name [default: the shipped model].")
@click.option("--dish", "dish_file", type=click.Path(exists=True, dir_okay=False), default=None, help="On a rig: dish.yaml (msx calibrate-dish; a simulation calibrates its own).")
@click.option("--config", "config_file", type=click.Path(exists=True, dir_okay=False), default=None,
              help="YAML of the loop's options by section: loop, controller, safety, polarity, sim, localizer (docs/options.md), e.g. configs/paper-law.yaml.")
@click.option("--set", "overrides", multiple=True, metavar="SECTION.KEY=VALUE", help="Override one option of --config, e.g. --set safety.recover_attempts=0 (repeatable).")
@click.option("--rig", "rig_name", default=None, help="Rig name or rig YAML (the controller's model) [default: the project's, else default].")
@click.option("--project", "project_file", type=click.Path(exists=True, dir_okay=False), default=None,
              help="The lab's defaults (rig, source, driver, dish, model, localizer, servo config) [default: msx.yaml here, if any].")
@click.option("--category", type=click.Choice(["A", "B", "C", "D"]), default="A", help="Simulation: the scene's environment (paper Sec. V-B).")
@click.option("--seed", type=Number(0, 2**32 - 1, integer=True), default=0, help="Simulation: seed of the scene, the plant's mismatch and the noise.")
@click.option("--seconds", "max_seconds", type=Number(0, 7 * 86400, min_open=True), default=None, help="Stop after this many seconds even if the path is not done.")
@click.option("--threads", type=Number(1, 256, integer=True), default=None, help="Network localizer's inference threads.")
@click.option("--backend", type=click.Choice(["auto", "torch", "onnx"]), default="auto", help="Network localizer's inference runtime.")
@click.option("--record-video", type=click.Path(dir_okay=False), default=None,
              help="Also write the frames the loop reads to this video (.mp4/.avi); in simulation their exact labels go beside it (FILE.labels.h5), ready for build-masks.")
@click.option("--record-every", type=Number(1, 100000, integer=True), default=1, show_default=True, help="With --record-video: keep one frame in this many.")
def command(path_file, log_file, sim, source, driver, driver_options, localizer, model, dish_file, config_file, overrides, rig_name,
            project_file, category, seed, max_seconds, threads, backend, record_video, record_every) -> None:
    """Steer the needle's tip along PATH, logging every tick to LOG.

    The coils stay off until the needle is found, steady, at the path's start
    pose (the acquisition); the path's clock starts then. Every stop (end of
    path, Ctrl-C, no needle at the start, stale localization, a pose outside the
    workspace, a driver fault) zeroes the coils and is recorded in the log's
    /events; the zeroing command is the log's last row. A lost localization
    first holds (safety.recover_attempts times a run): coils zeroed, the path's
    clock stopped, the needle found again near where it was lost, then the path
    goes on. Every other option is a key of --config or --set (docs/options.md).
    A project file (msx.yaml here, or --project) gives the rig's defaults, so that
    on a rig `msx servo --path P --log L` runs its camera, coils and network.
    Exits 1 on a safety stop.
    """
    import time
    from dataclasses import replace

    import numpy as np

    from magsuture.control.controller import TipController
    from magsuture.control.planning import check_path, require_feasible
    from magsuture.errors import InputError, MsxError
    from magsuture.formats.path import read_path
    from magsuture.rig import load_rig
    from magsuture.servo.loop import run_servo
    from magsuture_cli._common import progress_interval_s, stderr_is_terminal
    from magsuture.servo.config import config_source
    from magsuture_cli._servo_parts import make_driver, make_sensor, make_source, parse_driver_options, rig_file_text, servo_plant

    from magsuture.project import find_project

    project = find_project(project_file)
    if project.path is not None:
        click.echo(project.describe(), err=True)
    if not sim:
        source, driver = source or project.source, driver or project.driver
    source, driver = _frames_and_coils(sim, source, driver)
    rig_name = rig_name or project.rig or "default"
    model = model or project.model
    localizer = localizer or project.localizer or "network"
    config_file = config_file or project.servo
    if dish_file is None and source != "sim":
        dish_file = project.dish
    config = _read_config(config_file, overrides)
    options_source = config_source(config_file, overrides)
    if config.localizer and localizer != "network":
        raise InputError(f"{options_source}: localizer options apply to --localizer network only")
    path = read_path(path_file)
    rig = load_rig(rig_name)
    rng = np.random.default_rng(seed)
    _check_outputs(log_file, record_video, source, inputs=[path_file, rig_name if Path(rig_name).is_file() else None, config_file, dish_file,
                                                           project.path])
    # Checked here, before any current can flow: a hand-written path may leave the workspace or ask
    # for more speed than the coils give (msx plan-path refuses such a path; a file can be edited).
    try:
        check = check_path(path, rig, _servo_path_check())
    except InputError as exc:  # a waypoint outside the dish
        raise InputError(f"--path {path_file}: the rig cannot follow this path: {exc}") from None
    require_feasible(check, source=f"--path {path_file}")
    loop = replace(config.loop, realtime=config.loop.realtime or source != "sim",
                   max_seconds=max_seconds if max_seconds is not None else config.loop.max_seconds)
    plant = servo_plant(config.sim.plant, config.sim.plant_options, rig, source=options_source or "defaults")
    cam, drv, dish = make_source(source, path, rig, plant, rng, category, render=localizer == "network" or record_video is not None)
    if record_video is not None:
        from magsuture.servo.record import RecordingSource

        scene = getattr(getattr(cam, "renderer", None), "scene", None) if source == "sim" else None
        cam = RecordingSource(cam, record_video, fps=loop.rate_hz / max(record_every, 1), every=record_every, scene=scene,
                              category=category if source == "sim" else "")
    if dish_file:
        from magsuture.formats.dish import read_dish

        dish = read_dish(dish_file)
    if driver != "sim":
        # The project's driver options go with the project's driver, unless --driver-option gives others.
        kwargs = parse_driver_options(driver_options) if driver_options or driver != project.driver else dict(project.driver_options)
        drv = make_driver(driver, kwargs, rig)
    sim_cfg = config.sim
    sensor = make_sensor(localizer, source, sim_cfg.noise_mm, sim_cfg.noise_deg, sim_cfg.latency_s, sim_cfg.dropout, rng, dish=dish,
                         model=model, backend=backend, threads=threads, settings=dict(config.localizer),
                         settings_source=options_source or None)
    controller = TipController(rig, config.controller)
    environment = category if source == "sim" else "rig"
    attrs = {"rig_yaml": rig_file_text(rig_name), "environment": environment, "source": source, "driver": driver, "localizer": localizer,
             "path_file": str(path_file), "plant": sim_cfg.plant if source == "sim" else "none", "seed": int(seed)}
    if project.path is not None:
        attrs["project_file"] = str(project.path)
    if config.localizer:
        import json

        attrs["localizer_options"] = json.dumps(dict(config.localizer), sort_keys=True)
    live = stderr_is_terminal()
    line_every_s = progress_interval_s()
    last_line = [time.monotonic()]

    def progress(info: dict) -> None:
        text = (f"t {info['t_s']:7.1f}/{info['duration_s']:.0f} s  tip error {info['tip_error_mm']:6.3f} mm  "
                f"RMS {info['tip_rms_mm']:6.3f} mm  {info['rate_hz']:6.1f} ticks/s  {info['status']:<14}")
        if live:
            click.echo("\r " + text, nl=False, err=True)
        elif time.monotonic() - last_line[0] >= line_every_s:  # a log file or nohup: a line now and then
            last_line[0] = time.monotonic()
            click.echo("servo: " + text.rstrip(), err=True)

    # Every stop signal (SIGINT, SIGTERM, SIGHUP, SIGQUIT) reaches the loop as errors.Interrupted
    # (magsuture_cli.main.install_stop_handlers): the loop zeroes the coils and logs the signal's name.
    try:
        result = run_servo(path, rig, source=cam, sensor=sensor, controller=controller, driver=drv, log_path=log_file,
                           safety=config.safety, polarity=config.polarity, loop=loop, attrs=attrs, progress=progress,
                           occluders_mm=_occluders(path, cam, source))
    finally:
        if live:
            click.echo("", err=True)
    click.echo(
        f"servo: {result.code.name.lower()} after {result.ticks} ticks ({result.t_s:.1f} s): tip RMS "
        f"{result.tip_rms_true_mm:.3f} mm true, {result.tip_rms_measured_mm:.3f} mm measured; "
        f"{result.deadline_misses} deadline misses; "
        + (f"{result.holds} hold{'s' if result.holds != 1 else ''} ({result.held_s:.1f} s); " if result.holds else "")
        + f"coils {'zeroed' if result.zeroed else 'NOT confirmed zero'}"
    )
    click.echo(f"wrote {log_file}", err=True)
    if record_video is not None and cam.frames_written:
        click.echo(f"wrote {record_video} ({cam.frames_written} frames)" + (" and its labels" if source == "sim" else ""), err=True)
    if not result.ok:
        raise MsxError(f"servo stopped: {result.reason}")


def _read_config(config_file: str | None, overrides: tuple[str, ...]):
    """The run's ServoConfig: the defaults, the --config file, the --set values; a bad --set value is a usage error."""
    from magsuture.errors import InputError
    from magsuture.servo.config import read_servo_config

    if overrides:
        try:
            read_servo_config(None, overrides)  # each value checked on its own, so that the message names --set
        except InputError as exc:
            raise click.BadParameter(str(exc).removeprefix("--set: ").removeprefix("--set, "), param_hint="--set") from None
    return read_servo_config(config_file, overrides)


def _servo_path_check():
    """The servo's path check: the workspace stop's own margin (no planning clearance), the speed reachable at all."""
    from magsuture.control.planning import FeasibilityConfig

    return FeasibilityConfig(clearance_mm=0.0, speed_margin=1.0)


def _frames_and_coils(sim: bool, source: str | None, driver: str | None) -> tuple[str, str]:
    """``(source, driver)`` from ``--sim``, ``--source`` and ``--driver``; a missing or conflicting one is a usage error.

    Nothing is simulated unless asked: ``msx servo --path P --log L`` on a rig must not run a
    simulation with the true pose while the lab believes its coils were driven. ``--sim``
    means both are the simulated plant; a ``--source`` or ``--driver`` beside it that says
    otherwise would be silently ignored.
    """
    if sim:
        for name, value in (("source", source), ("driver", driver)):
            if value is not None and value != "sim":
                raise click.UsageError(f"--sim drives the simulated plant; it cannot go with --{name} {value}")
        return "sim", "sim"
    if source is None or driver is None:
        missing = " and ".join(f"--{n}" for n, v in (("source", source), ("driver", driver)) if v is None)
        raise click.UsageError(f"no {missing} given: --sim runs the simulation; on a rig give the camera and the coils, "
                               "e.g. --source camera:0 --driver serial:/dev/ttyUSB0 (or name them in the project file msx.yaml)")
    if (source == "sim") != (driver == "sim"):
        raise click.UsageError(f"--source {source} with --driver {driver}: the simulated plant moves only with --driver sim, "
                               "and --driver sim drives only --source sim")
    return source, driver


def _check_outputs(log_file: str, record_video: str | None, source: str, inputs: list) -> None:
    """Refuse a --log or --record-video that would replace an input or a file of another kind (formats.outputs)."""
    from magsuture.formats.outputs import check_output

    video_in = source.partition(":")[2] if source.startswith("video:") else None
    check_output(log_file, "servo_log", inputs=[*inputs, video_in], option="--log")
    if record_video is not None:
        check_output(record_video, "video", inputs=[*inputs, video_in, log_file], option="--record-video")
        from magsuture.sim.video import labels_path_for

        labels = labels_path_for(Path(record_video))
        if source == "sim":
            from magsuture.formats.labels import refuse_replacing_work

            check_output(labels, "labels", inputs=[*inputs, log_file], option="--record-video's labels")
            refuse_replacing_work(labels, option="--record-video's labels")


def _occluders(path, cam, source: str):
    """Where the needle may be hidden: the simulated scene's tissue (none in A and B), or on a rig the path's band."""
    if source == "sim":
        scene = getattr(getattr(cam, "renderer", None), "scene", None)
        return scene.tissue_polygons_mm() if scene is not None else None
    from magsuture.control.planning import tissue_band_polygon

    return [tissue_band_polygon(path.tissue)] if path.tissue is not None else None
