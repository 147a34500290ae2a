# Training data of the shipped default model (make data): 160 short driven trials over the four
# categories, weighted toward the hard ones as in the paper's data (C and D ~40% each there).
# 10 FPS keeps consecutive frames distinct; build-masks keeps every frame (--fps 0).
msx_format: recipe
msx_version: 1
name: simtrain
seed: 100000
fps: 10
image_size: [1280, 1024]
seconds: 3.0
videos: {A: 30, B: 30, C: 50, D: 50}
