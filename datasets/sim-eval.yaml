# Fresh clips for the localization benchmark (make eval): seeds far from the training recipe's,
# the paper's camera (1280x1024 at 60 FPS); no frame of these was ever trained on.
msx_format: recipe
msx_version: 1
name: simeval
seed: 500000
fps: 60
image_size: [1280, 1024]
seconds: 5.0
videos: {A: 4, B: 4, C: 4, D: 4}
