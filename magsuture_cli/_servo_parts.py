"""Option parsing for ``msx servo``: build its source, driver, sensor and plant from strings."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from magsuture.errors import InputError

__all__ = ["servo_plant", "make_source", "make_driver", "make_sensor", "parse_driver_options", "rig_file_text"]


def rig_file_text(name_or_path: str) -> str:
    """The text of the rig file ``--rig`` names (a shipped rig's name or a path), for the log."""
    from magsuture.rig import RIGS_DIR

    path = Path(name_or_path)
    if not path.is_file():
        path = RIGS_DIR / f"{name_or_path}.yaml"
    return path.read_text()


def servo_plant(preset: str, options, rig, *, source: str = "sim"):
    """The simulated plant's PlantConfig: the preset (``ideal``: the model of ``rig``), then ``options`` over it.

    The options are checked as ``msx simulate``'s plant options are
    (:func:`magsuture.sim.video.plant_config_from`), naming ``source``.
    """
    from dataclasses import replace

    from magsuture.errors import ConfigError
    from magsuture.sim.plant import PlantConfig
    from magsuture.sim.video import plant_config_from

    try:
        checked = plant_config_from(options)
    except ConfigError as exc:
        raise ConfigError(f"{source}, sim.plant_options: {exc}") from None
    if preset != "ideal":
        return checked
    return replace(PlantConfig.ideal(rig), **dict(options or {}))


def make_source(spec: str, path, rig, plant_config, rng, category: str, *, render: bool = False, image_size=(1280, 1024)):
    """``(source, driver or None, dish or None)`` for ``--source``; the simulated source brings its own driver.

    With ``render``, the simulated camera draws each frame of a randomised scene of
    ``category`` (:mod:`magsuture.sim.render`) from the plant's true state (in C and D
    the tissue plate is the path's band, when the path has one), and the dish is
    calibrated on the first frame as a lab would (``msx calibrate-dish``), not taken from
    the scene's ground truth.
    """
    if spec == "sim":
        from magsuture.servo.simcam import simulated_rig

        renderer = None
        dish = None
        if render:
            from magsuture.calib import detect_dish
            from magsuture.sim.render import SceneRenderer
            from magsuture.sim.scene import sample_scene

            scene = sample_scene(category, rng, image_size=image_size)
            if path.tissue is not None:
                # The tissue lies where the path sutures it (categories C and D), not at random.
                from magsuture.control.planning import tissue_band_polygon
                from magsuture.sim.scene import with_tissue

                scene = with_tissue(scene, [tissue_band_polygon(path.tissue)], rng)
            renderer = SceneRenderer(scene, rng)
            dish = detect_dish(renderer.static_frame).dish
        camera, driver, _plant = simulated_rig(path, rig, plant_config=plant_config, rng=rng, renderer=renderer)
        camera.name = f"sim (category {category}, {'rendered' if render else 'no renderer'})"
        return camera, driver, dish
    from magsuture.servo.simcam import VideoServoSource
    from magsuture.video import CameraSource, VideoFileSource

    kind, _, arg = spec.partition(":")
    if kind == "video" and arg:
        return VideoServoSource(VideoFileSource(arg)), None, None
    if kind == "camera" and arg:
        return VideoServoSource(CameraSource(int(arg) if arg.isdigit() else arg)), None, None
    raise InputError(f"--source {spec!r}: expected sim, video:FILE or camera:N")


def make_driver(spec: str, options: Mapping[str, Any], rig):
    """The coil driver for ``--driver`` (not ``sim``); ``options`` are a plugin driver's keyword arguments."""
    from magsuture.servo.drivers import DryRunDriver, SerialDriver, load_driver_plugin

    if spec == "dry-run":
        return DryRunDriver(rig.n_coils)
    if spec.startswith("serial:"):
        port = spec.split(":", 1)[1]
        if not port:
            raise InputError("--driver serial:PORT needs a port, e.g. serial:/dev/ttyUSB0")
        return SerialDriver(port, n_coils=rig.n_coils)
    return load_driver_plugin(spec, dict(options))


def parse_driver_options(pairs: tuple[str, ...]) -> dict[str, Any]:
    """``--driver-option KEY=VALUE`` pairs as keyword arguments, each value read as YAML."""
    from magsuture.formats.common import yaml_scalar

    parsed = {}
    for item in pairs:
        key, sep, value = item.partition("=")
        if not sep or not key.isidentifier():
            raise InputError(f"--driver-option {item!r}: expected KEY=VALUE")
        parsed[key] = yaml_scalar(value)
    return parsed


def make_sensor(kind: str, source: str, noise_mm: float, noise_deg: float, latency_s: float, dropout: float, rng, *,
                dish=None, model=None, backend: str = "auto", threads: int | None = None, settings: dict | None = None,
                settings_source: str | None = None):
    """The pose sensor for ``--localizer``: the simulation's truth, or the network pipeline.

    ``settings`` are localizer options (LocalizerConfig keys) for the network pipeline, read
    from ``settings_source`` (named in errors); the input size is the model's, and the video
    tracker stays off.
    """
    if kind == "truth":
        if source != "sim":
            raise InputError("--localizer truth needs --source sim (a rig has no ground truth)")
        from magsuture.servo.sensors import GroundTruthSensor

        return GroundTruthSensor(noise_mm=noise_mm, noise_deg=noise_deg, latency_s=latency_s, dropout=dropout, rng=rng)
    if kind != "network":
        raise InputError(f"--localizer {kind!r}: expected truth or network")
    if dish is None:
        raise InputError("--localizer network needs the dish calibration: give --dish dish.yaml (msx calibrate-dish)")
    from magsuture.localize.runtime import open_localizer
    from magsuture.servo.sensors import LocalizerSensor

    # The loop tracks on its own, with the dipole model and the currents (magsuture.servo.safety): the
    # video tracker's Kalman filter knows neither and drags the pose after a wrong frame, so each
    # frame's own pose (the raw estimate) is what the supervisor judges.
    options = {**(settings or {}), "tracking": False}
    opened = open_localizer(model, options, backend=backend, threads=threads, source=settings_source or "localizer options")
    # Warm the runtime up: its first call allocates and would look like a stale localization.
    opened.warm_up()
    localizer = opened.localizer(dish, rng=rng)
    return LocalizerSensor(localizer, estimate="raw", name=f"network ({opened.model_dir.name})")
