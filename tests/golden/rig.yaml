msx_format: rig
msx_version: 1
msx_software_version: 0.1.0
msx_command: make_golden.py
name: default
coil_positions_mm:
- [70.0, 0.0]
- [0.0, 70.0]
- [-70.0, 0.0]
- [0.0, -70.0]
coil_axes:
- [1.0, 0.0]
- [0.0, 1.0]
- [-1.0, 0.0]
- [0.0, -1.0]
coil_moments_T_m3_per_A: [1.0e-07, 1.0e-07, 1.0e-07, 1.0e-07]
coil_radius_mm: 20.0
coil_length_mm: 40.0
coil_turns: 796.0
coil_face_distance_mm: 50.0
needle_moment_A_m2: 0.001535625
needle_length_mm: 23.5
magnet_column_length_mm: 21.0
drag_translation_N_s_per_m: 0.044586561293398254
drag_rotation_N_m_s_per_rad: 4.760545877802369e-06
current_limit_A: 10.0
slew_limit_A_per_s: 10.0
dish_diameter_mm: 85.0
workspace_margin_mm: 2.0
