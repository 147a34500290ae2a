# The default rig of docs/design.md, derived from the paper's hardware (Sec. II, IV).
# Lengths in mm; everything else SI. Read with magsuture.rig.load_rig("default").
msx_format: rig
msx_version: 1
msx_software_version: 0.1.0
msx_command: hand-written from docs/design.md (physics/test_vectors.json parameters)
name: default
# Four coils 70 mm from the centre on +x, +y, -x, -y; axes a_k = p_k / |p_k|.
coil_positions_mm: [[70.0, 0.0], [0.0, 70.0], [-70.0, 0.0], [0.0, -70.0]]
coil_axes: [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]
# m_k = mu0 N A_eff / (4 pi); 1e-7 T m^3/A gives 5.8 mT at the centre for 10 A.
coil_moments_T_m3_per_A: [1.0e-07, 1.0e-07, 1.0e-07, 1.0e-07]
# Finite-coil geometry for the simulated plant only: a 40 mm long solenoid of
# 20 mm radius whose face is 50 mm from the centre (winding centred on p_k);
# 796 turns make 1e-7 N pi R^2 = 1.0003e-7 T m^3/A, the dipole constant above.
coil_radius_mm: 20.0
coil_length_mm: 40.0
coil_turns: 796.0
coil_face_distance_mm: 50.0
# M = Br V / mu0 for 42 NdFeB magnets of 0.3 x 0.5 mm, Br = 1.3 T.
needle_moment_A_m2: 0.001535625
needle_length_mm: 23.5
magnet_column_length_mm: 21.0
# Slender-cylinder drag in a 1 Pa s medium; effective constants to calibrate.
drag_translation_N_s_per_m: 0.044586561293398254
drag_rotation_N_m_s_per_rad: 4.760545877802369e-06
current_limit_A: 10.0
slew_limit_A_per_s: 10.0
dish_diameter_mm: 85.0
workspace_margin_mm: 2.0
# Sliding friction of the needle on the dish floor, and static over sliding: the
# simulated plant's (magsuture.sim.plant). On a rig, calibrate them: the smallest
# force (torque) that keeps a needle moving, and the ratio of the one that starts it.
friction_force_N: 6.7e-05
friction_torque_N_m: 3.93625e-07
breakaway_ratio: 1.5
