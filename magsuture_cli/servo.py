"""``msx servo``: run the closed loop (simulated or on a rig) along a path; stream servo.h5."""

from __future__ import annotations

from pathlib import Path

import click

from magsuture_cli._common import Number

_MM = Number(0, 100)  # distances in the 85 mm dish, mm (0 where the help says it switches a rule off)
_SOURCE_HELP = "Frames: sim (the plant), video:FILE (replay) or camera:N (OpenCV camera N)."
_DRIVER_HELP = "Coils: sim (the plant), dry-run (log only), serial:PORT (docs/coil-protocol.md) or package.module:Class."


@click.command("servo")
@click.pass_context
@click.option("--path", "path_file", type=click.Path(exists=True, dir_okay=False), required=True, help="Reference path YAML (msx plan-path).")
@click.option("--log", "log_file", type=click.Path(dir_okay=False), required=True, help="servo.h5 to write as the loop runs.")
@click.option("--rig", "rig_name", default="default", help="Rig name or rig YAML (the controller's model).")
@click.option("--sim", is_flag=True, help="Shorthand for --source sim --driver sim.")
@click.option("--source", default="sim", help=_SOURCE_HELP)
@click.option("--driver", default="sim", help=_DRIVER_HELP)
@click.option("--driver-option", "driver_options", multiple=True, metavar="KEY=VALUE", help="Keyword argument for a plugin driver (repeatable).")
@click.option("--localizer", type=click.Choice(["truth", "network"]), default="truth", help="Pose sensor: the simulation's true pose, or the network pipeline.")
@click.option("--category", type=click.Choice(["A", "B", "C", "D"]), default="A", help="Environment (paper Sec. V-B) of the simulated scene.")
@click.option("--model", default=None, help="Network localizer: model directory or name [default: the shipped model].")
@click.option("--dish", "dish_file", type=click.Path(exists=True, dir_okay=False), default=None, help="Network localizer on a rig: dish.yaml (a simulation calibrates its own).")
@click.option("--backend", type=click.Choice(["auto", "torch", "onnx"]), default="auto", help="Network localizer's inference runtime.")
@click.option("--localizer-config", "localizer_config", type=click.Path(dir_okay=False, exists=True), default=None,
              help="Network localizer: YAML of localizer options (LocalizerConfig keys, as localize-video --config; the video tracker stays off in the loop), e.g. configs/heavy-blood.yaml.")
@click.option("--threads", type=Number(1, 256, integer=True), default=None, help="Network localizer's inference threads.")
@click.option("--rate", "rate_hz", type=Number(0, 1000, min_open=True), default=30.0, help="Control rate, Hz.")
@click.option("--seconds", "max_seconds", type=Number(0, 7 * 86400, min_open=True), default=None, help="Stop after this many seconds even if the path is not done.")
@click.option("--realtime", is_flag=True, help="Pace a simulation at the wall clock (a rig always is).")
@click.option("--seed", type=Number(0, 2**32 - 1, integer=True), default=0, help="Seed of the simulation's randomness (plant mismatch, noise).")
@click.option("--plant", "plant_preset", type=click.Choice(["finite", "ideal"]), default="finite", help="Simulated plant: finite coils with friction and mismatch, or the controller's own model (dipoles and the rig's friction).")
@click.option("--plant-config", type=click.Path(exists=True, dir_okay=False), default=None, help="YAML of PlantConfig fields overriding --plant (friction, mismatch_scale, substep_s ...).")
@click.option("--noise-mm", type=Number(0, 100), default=0.0, help="Ground-truth localizer: gaussian noise per centre coordinate, mm.")
@click.option("--noise-deg", type=Number(0, 180), default=0.0, help="Ground-truth localizer: gaussian heading noise, degrees.")
@click.option("--latency-ms", type=Number(0, 10000), default=0.0, help="Ground-truth localizer: age of each pose, ms.")
@click.option("--dropout", type=Number(0, 1, max_open=True), default=0.0, help="Ground-truth localizer: probability of a frame without a pose.")
@click.option("--gain", "gain_per_s", type=Number(0, 100, min_open=True), default=2.0, help="Tip-tracking gain k, 1/s.")
@click.option("--integral-gain", "integral_gain_per_s2", type=Number(0, 100), default=1.0, help="Integral gain k_i against friction's steady lag, 1/s^2 (0 with --gain 1: the paper's law).")
@click.option("--friction-compensation", type=Number(0, 2), default=1.0, show_default=True, help="Fraction of the rig's sliding friction fed forward into the currents (0 with --gain 1 --integral-gain 0: the paper's law).")
@click.option("--feedback-limit", "feedback_limit_mm_s", type=Number(0, 100, min_open=True), default=4.0, help="Saturation of the feedback term k e + k_i z, mm/s (above the friction's breakaway).")
@click.option("--speed-limit", "tip_speed_limit_mm_s", type=Number(0, 100, min_open=True), default=6.0, help="Cap on the commanded tip speed, mm/s.")
@click.option("--reverse", type=click.Choice(["allow", "turn"]), default="allow", help="When the tip must go backwards: back up tail first (paper) or turn toward the path.")
@click.option("--stale-timeout", "stale_timeout_s", type=Number(0, 60, min_open=True), default=2.0, help="Zero the coils after this long without a trusted localization, s.")
@click.option("--max-coast", "max_coast_mm", type=_MM, default=1.0,
              help="... or once the predicted tip has moved this far from the last trusted pose without one, mm (0: time only).")
@click.option("--max-carry", "max_carry_mm", type=_MM, default=3.0, show_default=True,
              help="How far the model may carry a partial view (the axis seen, not the place along it) along the axis, mm (0: as far as --max-coast).")
@click.option("--acquire-frames", type=Number(0, 1000, integer=True), default=5,
              help="Before the path starts, keep the coils off until this many consecutive localizations agree, near the path's start pose (0: trust the first one anywhere).")
@click.option("--acquire-timeout", "acquire_timeout_s", type=Number(0, 3600, min_open=True), default=3.0, help="Stop if the needle is not acquired at the start within this long, s.")
@click.option("--acquire-radius", "acquire_radius_mm", type=Number(0, 100, min_open=True), default=5.0, help="How far from the path's start pose the needle may lie (and be looked for), mm.")
@click.option("--search-radius", "search_radius_mm", type=_MM, default=5.0,
              help="While tracking, look for the needle only this close to the pose the dipole model predicts, mm (0: the whole dish).")
@click.option("--polarity-check/--no-polarity-check", default=True,
              help="Judge which end is the tip from the needle's response to the currents and reverse a swapped track; stop when the localized pose does not respond at all (the paper trusts the network).")
@click.option("--tissue-occludes/--no-tissue-occludes", default=True,
              help="An end of the view at the tissue (on a rig the path's band; in simulation the scene's plate, C and D) is where the tissue hides the rest: the needle is placed from its other end (a partial view when both ends are at tissue).")
@click.option("--end-match", "end_match_mm", type=_MM, default=1.0,
              help="A view shorter than the needle with an end within this of where the dipole model puts that end is placed from it (a tail seen while the tip fades under blood), mm (0: never).")
@click.option("--stuck-ends/--no-stuck-ends", default=True,
              help="A view placed from an end that stays put while the dipole model slides the needle 1 mm toward it (within 2 s) is placed from the prediction instead: that end is the edge of a film over the needle.")
@click.option("--wrong-way-ends/--no-wrong-way-ends", default=True, show_default=True,
              help="With --stuck-ends: a view placed from an end that goes the other way than the dipole model slides the needle (1 mm or more, within 2 s) is placed from the prediction instead (under heavy blood a view's tail may run on along something in line with the needle).")
@click.option("--recover", "recover_attempts", type=Number(0, 1000, integer=True), default=3, show_default=True,
              help="Instead of stopping for a lost localization (stale, or a pose that does not move with the currents), hold this many times a run: coils zeroed, the path's clock stopped, the needle acquired again near where it was lost, then the path goes on (0: stop at once).")
@click.option("--recover-timeout", "recover_timeout_s", type=Number(0, 3600, min_open=True), default=5.0, show_default=True,
              help="How long a hold looks for the needle before it is the stop it stood in for, s.")
@click.option("--recover-radius", "recover_radius_mm", type=Number(0, 100, min_open=True), default=8.0, show_default=True,
              help="How far from where the loop lost it a hold looks for the needle, mm.")
@click.option("--record-video", type=click.Path(dir_okay=False), default=None,
              help="Also write the frames the loop reads to this video (.mp4/.avi); in simulation their exact labels go beside it (FILE.labels.h5), ready for build-masks.")
@click.option("--record-every", type=Number(1, 100000, integer=True), default=1, show_default=True, help="With --record-video: keep one frame in this many.")
@click.option("--start-prior/--no-start-prior", default=True, help="At the first pose, call the end nearer the path's start the tip.")
def command(ctx, path_file, log_file, rig_name, sim, source, driver, driver_options, localizer, category, model, dish_file, backend, localizer_config, threads, rate_hz, max_seconds,
            realtime, seed, plant_preset, plant_config, noise_mm, noise_deg, latency_ms, dropout, gain_per_s,
            integral_gain_per_s2, friction_compensation, feedback_limit_mm_s, tip_speed_limit_mm_s, reverse, stale_timeout_s,
            max_coast_mm, max_carry_mm, acquire_frames, acquire_timeout_s, acquire_radius_mm, search_radius_mm, polarity_check, tissue_occludes,
            end_match_mm, stuck_ends, wrong_way_ends, recover_attempts, recover_timeout_s, recover_radius_mm, record_video, record_every,
            start_prior) -> None:
    """Steer the needle's tip along PATH, logging every tick to LOG.

    The coils stay off until the needle is found, steady, at the path's start
    pose (the acquisition); the path's clock starts then. Every stop (end of
    path, Ctrl-C, no needle at the start, stale localization, a pose outside the
    workspace, a driver fault) zeroes the coils and is recorded in the log's
    /events; the zeroing command is the log's last row. A lost localization
    first holds (--recover times a run): coils zeroed, the path's clock stopped,
    the needle found again near where it was lost, then the path goes on.
    Exits 1 on a safety stop.
    """
    import time

    import numpy as np

    from magsuture.control.controller import ControllerConfig, TipController
    from magsuture.control.planning import check_path, require_feasible
    from magsuture.errors import InputError, MsxError
    from magsuture.formats.path import read_path
    from magsuture.rig import load_rig
    from magsuture.servo.loop import LoopConfig, run_servo
    from magsuture.servo.polarity import PolarityConfig
    from magsuture.servo.safety import SafetyConfig
    from magsuture_cli._common import progress_interval_s, read_options_yaml, stderr_is_terminal
    from magsuture_cli._servo_parts import make_driver, make_sensor, make_source, plant_config_from, rig_file_text

    source, driver = _frames_and_coils(ctx, sim, source, driver)
    if localizer_config and localizer != "network":
        raise InputError(f"--localizer-config {localizer_config}: localizer options apply to --localizer network only")
    localizer_settings = read_options_yaml(localizer_config, "localizer options")
    if localizer_settings:
        from magsuture.localize.config import LocalizerConfig

        LocalizerConfig.from_mapping(localizer_settings, source=localizer_config)  # bad keys or values: refused before the scene is built
    path = read_path(path_file)
    rig = load_rig(rig_name)
    rng = np.random.default_rng(seed)
    _check_outputs(log_file, record_video, source, inputs=[path_file, rig_name if Path(rig_name).is_file() else None,
                                                           plant_config, localizer_config, dish_file])
    # Checked here, before any current can flow: a hand-written path may leave the workspace or ask
    # for more speed than the coils give (msx plan-path refuses such a path; a file can be edited).
    try:
        check = check_path(path, rig, _servo_path_check())
    except InputError as exc:  # a waypoint outside the dish
        raise InputError(f"--path {path_file}: the rig cannot follow this path: {exc}") from None
    require_feasible(check, source=f"--path {path_file}")
    cam, drv, dish = make_source(source, path, rig, plant_config_from(plant_preset, plant_config, rig), rng, category,
                                 render=localizer == "network" or record_video is not None)
    if record_video is not None:
        from magsuture.servo.record import RecordingSource

        scene = getattr(getattr(cam, "renderer", None), "scene", None) if source == "sim" else None
        cam = RecordingSource(cam, record_video, fps=rate_hz / max(record_every, 1), every=record_every, scene=scene,
                              category=category if source == "sim" else "")
    if dish_file:
        from magsuture.formats.dish import read_dish

        dish = read_dish(dish_file)
    if driver != "sim":
        drv = make_driver(driver, driver_options, rig)
    sensor = make_sensor(localizer, source, noise_mm, noise_deg, latency_ms / 1e3, dropout, rng, dish=dish, model=model,
                         backend=backend, threads=threads, settings=localizer_settings, settings_source=localizer_config)
    controller = TipController(rig, ControllerConfig(
        gain_per_s=gain_per_s, integral_gain_per_s2=integral_gain_per_s2, friction_compensation=friction_compensation,
        feedback_limit_mm_s=feedback_limit_mm_s, tip_speed_limit_mm_s=tip_speed_limit_mm_s, reverse=reverse,
    ))
    environment = category if source == "sim" else "rig"
    attrs = {"rig_yaml": rig_file_text(rig_name), "environment": environment, "source": source, "driver": driver, "localizer": localizer,
             "path_file": str(path_file), "plant": plant_preset if source == "sim" else "none", "seed": int(seed)}
    if localizer_settings:
        import json

        attrs["localizer_options"] = json.dumps(localizer_settings, sort_keys=True)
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
                           safety=SafetyConfig(stale_timeout_s=stale_timeout_s, max_coast_mm=max_coast_mm if max_coast_mm > 0 else None,
                                               max_carry_mm=max_carry_mm if max_carry_mm > 0 else None,
                                               acquire_frames=acquire_frames,
                                               acquire_timeout_s=acquire_timeout_s, acquire_radius_mm=acquire_radius_mm,
                                               search_radius_mm=search_radius_mm if search_radius_mm > 0 else None,
                                               end_match_mm=end_match_mm if end_match_mm > 0 else None,
                                               stuck_end_window_s=SafetyConfig.stuck_end_window_s if stuck_ends else None,
                                               stuck_end_wrong_way=wrong_way_ends,
                                               recover_attempts=recover_attempts if acquire_frames else 0,
                                               recover_timeout_s=recover_timeout_s, recover_radius_mm=recover_radius_mm),
                           polarity=PolarityConfig(enabled=polarity_check, start_prior=start_prior),
                           loop=LoopConfig(rate_hz=rate_hz, realtime=realtime or source != "sim", max_seconds=max_seconds),
                           attrs=attrs, progress=progress,
                           occluders_mm=_occluders(path, cam, source) if tissue_occludes else None)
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


def _servo_path_check():
    """The servo's path check: the workspace stop's own margin (no planning clearance), the speed reachable at all."""
    from magsuture.control.planning import FeasibilityConfig

    return FeasibilityConfig(clearance_mm=0.0, speed_margin=1.0)


def _frames_and_coils(ctx: click.Context, sim: bool, source: str, driver: str) -> tuple[str, str]:
    """``(source, driver)`` from ``--sim``, ``--source`` and ``--driver``; conflicting ones are a usage error.

    ``--sim`` means both are the simulated plant: a ``--driver`` or ``--source`` given beside it
    that says otherwise would be silently ignored, and a lab that typed ``--driver serial:...``
    must not believe its coils were driven.
    """
    from click.core import ParameterSource

    given = {name: ctx.get_parameter_source(name) not in (ParameterSource.DEFAULT, ParameterSource.DEFAULT_MAP, None)
             for name in ("source", "driver")}
    if sim:
        for name, value in (("source", source), ("driver", driver)):
            if given[name] and value != "sim":
                raise click.UsageError(f"--sim drives the simulated plant; it cannot go with --{name} {value}")
        return "sim", "sim"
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
