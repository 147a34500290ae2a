"""The electromagnet rig and the controller's model of it (paper Sec. II, IV-A).

* :mod:`~magsuture.rig.hardware`: the rig's constants (coils, needle, drag, friction,
  limits) and its ``rig.yaml`` file.
* :mod:`~magsuture.rig.dipole`: the dipole model the controller inverts: fields,
  gradients, force, torque, the motion matrix ``g`` and the minimum-norm currents.

The simulated plant (:mod:`magsuture.sim.plant`) uses the same rig but not this model.
"""

from __future__ import annotations

from magsuture.rig.hardware import RIGS_DIR, Rig, load_rig, read_rig, rig_names, save_rig, write_rig

__all__ = ["RIGS_DIR", "Rig", "load_rig", "read_rig", "rig_names", "save_rig", "write_rig"]
