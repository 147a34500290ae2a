msx_format: model
msx_version: 1
msx_software_version: 0.1.0
msx_command: make_golden.py
name: golden
architecture: {name: unet_mobilenet_v2, encoder: mobilenet_v2 (width_mult 0.25), encoder_depth: 5,
  decoder_interpolation: nearest, decoder_block: '2 x (conv3x3, batch norm, ReLU)',
  smp_equivalent: null}
config:
  encoder_width: 0.25
  decoder_channels: [16, 16, 8, 8, 8]
  input_size: 32
  dropout: 0.2
parameters: 444557
input:
  size_px: [32, 32]
  color: RGB
  layout: NCHW
  scale: 1/255
  mean: [0.485, 0.456, 0.406]
  std: [0.229, 0.224, 0.225]
  multiple_of: 32
outputs:
  mask: logits, shape (N, 1, H, W); sigmoid gives the needle probability
  bits:
    names: [angle_up, angle_left, tip_visible, tail_visible]
    activation: sigmoid
    shape: (N, 4)
weights: {file: weights.pt, dtype: float16, sha256: 41aeb7e0b7490b4e2434edb47f9bb431aa866886aa8002248761263181b0926d,
  bytes: 1026037}
software: {torch: 2.13.0+cpu}
description: tiny network for the golden-file tests (weights not kept)
training: {preset: tiny, epochs: 1, batch_size: 2, lr: 0.0001}
metrics:
  held_out:
    overall: {iou: 0.5, precision: 0.625}
data:
  dataset: dataset.h5
  train_videos: [golden.mp4]
  test_videos: []
reproduce: msx train dataset.h5 --out models/golden --preset tiny --epochs 1
license: CC0-1.0
authors: [msx tests]
notes: golden
