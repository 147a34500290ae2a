# Tiny data set for the tests and the smoke run: one short, small video per category.
msx_format: recipe
msx_version: 1
name: tiny
seed: 1000
fps: 30
image_size: [320, 256]
seconds: 0.5
videos: {A: 1, B: 1, C: 1, D: 1}
