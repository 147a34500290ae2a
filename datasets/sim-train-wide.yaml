# Wider training data for an experiment (make model-wide): 800 one-second trials, each its own
# randomised scene (lighting, background, fluid, blood, tissue, distractors), five times the scenes
# of sim-train's 160 three-second trials, on which the shipped model was fine-tuned. Weighted toward
# the hard categories like sim-train. 10 FPS; build-masks keeps every frame. What it gave is in the
# README (Results): not shipped.
msx_format: recipe
msx_version: 1
name: simwide
seed: 200000
fps: 10
image_size: [1280, 1024]
seconds: 1.0
videos: {A: 150, B: 150, C: 250, D: 250}
