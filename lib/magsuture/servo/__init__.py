"""The closed loop on a rig or in simulation: frame source -> pose sensor -> controller -> coil driver.

Submodules are imported explicitly:

* :mod:`~magsuture.servo.drivers` -- :class:`~magsuture.servo.drivers.CoilDriver` and its
  simulated, serial, dry-run and plugin implementations;
* :mod:`~magsuture.servo.emulator` -- a coil amplifier speaking ``docs/coil-protocol.md``, for tests;
* :mod:`~magsuture.servo.sensors` -- :class:`~magsuture.servo.sensors.PoseSensor`: ground truth or a localizer;
* :mod:`~magsuture.servo.simcam` -- :class:`~magsuture.servo.simcam.SimCamera` (the plant as a camera) and
  the video/camera adapter;
* :mod:`~magsuture.servo.safety` -- :class:`~magsuture.servo.safety.SafetySupervisor` and the status codes;
* :mod:`~magsuture.servo.loop` -- :func:`~magsuture.servo.loop.run_servo`, the fixed-rate loop and its log.

The numbers of a finished run (tracking RMS, loop timing) are in :mod:`magsuture.metrics.servo`.
"""
