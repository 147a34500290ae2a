"""Frame sources for the loop: the simulated plant as a camera, and real video or cameras.

The loop calls ``source.read(t_s)`` once per tick. :class:`SimCamera` first
advances the plant to ``t_s`` holding the currents the
:class:`~magsuture.servo.drivers.SimDriver` applies (a zero-order hold, as a real
amplifier between commands), then renders the needle's true pose when it has a
renderer, and hands the truth along for the ground-truth sensor and the log.
:class:`VideoServoSource` adapts a :class:`magsuture.video.FrameSource`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from magsuture.video import FrameSource

__all__ = ["SimFrame", "SimCamera", "VideoServoSource", "simulated_rig"]

_MM = 1e-3


@dataclass(frozen=True)
class SimFrame:
    """A simulated frame with the truth behind it.

    Attributes
    ----------
    index : int
    time_s : float
    image : numpy.ndarray (H, W, 3) uint8 BGR, or None without a renderer
    true_center_mm : numpy.ndarray, shape (2,)
    true_theta : float
    """

    index: int
    time_s: float
    image: np.ndarray | None
    true_center_mm: np.ndarray
    true_theta: float


class SimCamera:
    """The plant seen through a (possibly absent) camera.

    Parameters
    ----------
    plant : magsuture.sim.plant.Plant
    driver : SimDriver
        Whose ``applied_A`` the plant feels between reads.
    renderer : object or None
        ``renderer.render(center_mm, theta, velocity_mm_s=, omega=, **render_kwargs)``
        returning an object with ``frame_bgr`` (as :class:`magsuture.sim.render.SceneRenderer`;
        the plant's velocities drive its motion blur); None gives frames without
        images (ground truth only).
    render_kwargs : dict or None
    """

    is_simulated = True
    name = "sim"

    def __init__(self, plant: Any, driver: Any, *, renderer: Any = None, render_kwargs: dict | None = None) -> None:
        self.plant = plant
        self.driver = driver
        self.renderer = renderer
        self.render_kwargs = dict(render_kwargs or {})
        self._index = 0

    def read(self, t_s: float) -> SimFrame:
        """Advance the plant to ``t_s`` (seconds of plant time) and return the frame there."""
        dt = float(t_s) - self.plant.state.time_s
        if dt > 1e-12:
            self.plant.step(np.asarray(self.driver.applied_A, dtype=float), dt)
        state = self.plant.state
        center_mm = state.centre_m / _MM
        image = None
        if self.renderer is not None:
            image = self.renderer.render(
                center_mm, state.theta, velocity_mm_s=state.velocity_m_s / _MM, omega=state.angular_velocity_rad_s, **self.render_kwargs
            ).frame_bgr
        frame = SimFrame(self._index, state.time_s, image, center_mm, float(state.theta))
        self._index += 1
        return frame

    def close(self) -> None:
        pass


class VideoServoSource:
    """A video file or camera as the loop's source: each read returns the next frame.

    Parameters
    ----------
    source : magsuture.video.FrameSource
    """

    is_simulated = False

    def __init__(self, source: FrameSource) -> None:
        self.source = source
        self.name = getattr(getattr(source, "info", None), "path", "video")

    def read(self, t_s: float) -> Any:
        """The next frame (``index``, ``time_s``, ``image``), or None at the end of the stream."""
        return self.source.read()

    def close(self) -> None:
        self.source.close()


def simulated_rig(
    path: Any,
    rig: Any,
    *,
    plant_config: Any = None,
    rng: np.random.Generator,
    renderer: Any = None,
    render_kwargs: dict | None = None,
    readback_noise_A: float = 0.0,
) -> tuple[SimCamera, Any, Any]:
    """A plant with its needle at the path's start pose, its simulated driver and camera.

    The needle starts with its tip on ``q_0`` and its axis along the first
    segment (:func:`magsuture.control.planning.start_pose`).

    Parameters
    ----------
    path : SuturePath
    rig : Rig
    plant_config : PlantConfig or None
        None: the honest default (finite coils, friction, mismatch).
    rng : numpy.random.Generator
        Draws the plant's mismatch and disturbances (and the read-back noise).
    renderer, render_kwargs : see :class:`SimCamera`
    readback_noise_A : float

    Returns
    -------
    camera : SimCamera
    driver : SimDriver
    plant : Plant
    """
    from magsuture.control.planning import start_pose
    from magsuture.servo.drivers import SimDriver
    from magsuture.sim.plant import Plant

    center_mm, theta = start_pose(path, rig.needle_length_m / _MM)
    plant = Plant(rig, plant_config, rng=rng, centre_m=center_mm * _MM, theta=theta)
    driver = SimDriver(rig.n_coils, current_limit_A=rig.current_limit_A, readback_noise_A=readback_noise_A, rng=rng)
    camera = SimCamera(plant, driver, renderer=renderer, render_kwargs=render_kwargs)
    return camera, driver, plant
