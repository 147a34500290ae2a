"""Closed-loop tip tracking (paper Sec. IV): the reference, the controller and path planning.

Submodules are imported explicitly (``from magsuture.control.controller import TipController``):
:mod:`~magsuture.control.reference` turns a :class:`~magsuture.formats.path.SuturePath`
into ``r_des(t)`` and ``r_des_dot(t)``, :mod:`~magsuture.control.controller` maps a
measured pose and the reference to coil currents, and :mod:`~magsuture.control.planning`
builds running-suture paths and checks that a rig can follow them.
"""
