"""Simulation: the ground-truth needle plant, the finite-coil field, a joystick-like driver.

Import-light on purpose: the submodules are imported where they are used, so
``import magsuture.sim`` needs neither OpenCV nor anything else heavy. Render
modules (synthetic video) also live here and import ``cv2`` themselves.

* :mod:`magsuture.sim.plant` -- :class:`~magsuture.sim.plant.Plant`, :class:`~magsuture.sim.plant.PlantConfig`
* :mod:`magsuture.sim.finite_coil` -- current-loop and solenoid fields (elliptic integrals by AGM)
* :mod:`magsuture.sim.drive` -- :func:`~magsuture.sim.drive.random_drive`, :class:`~magsuture.sim.drive.JoystickDriver`
"""

__all__ = ["plant", "finite_coil", "drive"]
