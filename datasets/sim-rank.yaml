# The measuring stick for ranking two models (make rank): 40 short clips a category of the training
# look, fresh seeds never trained on. Categories are judged clip by clip (msx eval --compare gives each
# change a 95% interval over the clips), so many short scenes rank models better than a few long ones:
# on the 4 clips a category of sim-eval.yaml one clip turning around moves a category by a quarter.
msx_format: recipe
msx_version: 1
name: simrank
seed: 300000
fps: 60
image_size: [1280, 1024]
seconds: 0.5
videos: {A: 40, B: 40, C: 40, D: 40}
