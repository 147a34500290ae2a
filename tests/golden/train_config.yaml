msx_format: train_config
msx_version: 1
msx_software_version: 0.1.0
msx_command: make_golden.py
preset: tiny
encoder_width: null
decoder_channels: null
epochs: 1
batch_size: 2
lr: 0.0001
max_steps: 1
folds: 0
fold: 0
test_videos: []
seed: 3
threads: 1
device: cpu
amp: false
encoder_weights: null
eval_every: 5
checkpoint_every_s: 120.0
augment:
  rotate_probability: 1.0
  max_rotation_deg: 180.0
  color_probability: 0.8
  hue_shift_deg: 10.0
  saturation_range: [0.7, 1.3]
  lightness_range: [0.8, 1.2]
loss: {dice_weight: 1.0, bits_weight: 1.0, smooth: 1.0}
dataset: dataset.h5
net:
  encoder_width: 0.25
  decoder_channels: [16, 16, 8, 8, 8]
  input_size: 32
  dropout: 0.2
train_videos: [golden.mp4]
