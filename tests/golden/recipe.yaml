msx_format: recipe
msx_version: 1
msx_software_version: 0.1.0
msx_command: make_golden.py
name: golden
seed: 7
fps: 30.0
image_size: [320, 256]
seconds: 0.5
videos: {A: 1, B: 0, C: 2, D: 1}
plant: {friction: true}
