msx_format: sim_manifest
msx_version: 1
msx_software_version: 0.1.0
msx_command: make_golden.py
recipe: golden
videos:
- {name: golden_A_000, category: A, seed: 7, video: golden_A_000.mp4, labels: golden_A_000.labels.h5,
  frames: 15}
