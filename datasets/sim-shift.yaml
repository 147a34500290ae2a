# A held-out scene family (make eval-shift): the categories, counts and camera of sim-eval.yaml, other
# seeds, and appearance: shift, every appearance parameter drawn from outside its training range (blood
# hue and opacity, curved and thin streaks, streaks across a bright reflected arc of the ring light,
# light colour and direction, a dark meniscus, wall, background, tissue, thread and needle finish,
# noise, blur and JPEG; magsuture.sim.scene.SHIFT_RANGES). Never trained on, never used to choose a
# threshold: a measure of how far the trained look carries, not a model's development set.
msx_format: recipe
msx_version: 1
name: simshift
seed: 700000
fps: 60
image_size: [1280, 1024]
seconds: 5.0
videos: {A: 4, B: 4, C: 4, D: 4}
appearance: shift
