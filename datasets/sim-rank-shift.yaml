# sim-rank.yaml's counts on the held-out look (appearance: shift, as sim-shift.yaml; other seeds). Never
# trained on, never used to choose a threshold.
msx_format: recipe
msx_version: 1
name: simrankshift
seed: 400000
fps: 60
image_size: [1280, 1024]
seconds: 0.5
videos: {A: 40, B: 40, C: 40, D: 40}
appearance: shift
