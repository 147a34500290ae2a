msx_format: path
msx_version: 1
msx_software_version: 0.1.0
msx_command: make_golden.py
kind: running
speed_mm_s: 0.5
waypoints_mm:
- [-5.0, 0.0]
- [5.0, 0.0]
- [5.0, 4.0]
tissue:
  center_mm: [0.0, 0.0]
  angle_deg: 90.0
  thickness_mm: 5.0
  length_mm: 30.0
meta: {passes: 1, bite_mm: 2.5, spacing_mm: 4.0, turn: sharp}
