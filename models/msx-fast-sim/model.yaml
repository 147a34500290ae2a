msx_format: model
msx_version: 1
msx_software_version: 0.1.0
msx_command: '-'
name: msx-fast-sim
architecture: {name: unet_mobilenet_v2, encoder: mobilenet_v2 (width_mult 0.5), encoder_depth: 5,
  decoder_interpolation: nearest, decoder_block: '2 x (conv3x3, batch norm, ReLU)',
  smp_equivalent: null}
config:
  encoder_width: 0.5
  decoder_channels: [64, 32, 24, 16, 8]
  input_size: 256
  dropout: 0.2
parameters: 1551693
input:
  size_px: [256, 256]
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
weights: {file: weights.pt, dtype: float16, sha256: 11ddb6d8596ee97e1fc157d6fc66806372959ce0f92c779cd17ab17231048f4f,
  bytes: 3260405}
software: {torch: 2.13.0+cpu}
training:
  preset: fast
  encoder_width: null
  decoder_channels: null
  epochs: 5
  batch_size: 4
  lr: 0.001
  optimizer: adam
  max_steps: 3089
  folds: 5
  fold: 0
  test_videos: []
  seed: 0
  threads: 2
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
  steps: 3089
  epochs_done: 3
  images_per_s: 6.241592516363602
metrics:
  held_out:
    overall: {n_frames: 960, n_present: 960, iou: 0.2248292064669696, precision: 0.3556609655610842,
      recall: 0.37934047019858913, iou_frame_mean: 0.20983973843990042, angle_up_accuracy: 0.4635416666666667,
      angle_up_precision: 0.4692737430167598, angle_up_recall: 0.9130434782608695,
      angle_left_accuracy: 0.46770833333333334, angle_left_precision: 0.4660397074190178,
      angle_left_recall: 1.0, tip_visible_accuracy: 0.7854166666666667, tip_visible_precision: 0.8210900473933649,
      tip_visible_recall: 0.9264705882352942, tail_visible_accuracy: 0.81875, tail_visible_precision: 0.81875,
      tail_visible_recall: 1.0}
    per_category:
      A: {n_frames: 180, n_present: 180, iou: 0.43158437822457085, precision: 0.521725161119616,
        recall: 0.7141194122516556, iou_frame_mean: 0.44447141421088676, angle_up_accuracy: 0.4777777777777778,
        angle_up_precision: 0.4777777777777778, angle_up_recall: 1.0, angle_left_accuracy: 0.5888888888888889,
        angle_left_precision: 0.5888888888888889, angle_left_recall: 1.0, tip_visible_accuracy: 1.0,
        tip_visible_precision: 1.0, tip_visible_recall: 1.0, tail_visible_accuracy: 1.0,
        tail_visible_precision: 1.0, tail_visible_recall: 1.0}
      B: {n_frames: 180, n_present: 180, iou: 0.10981948496201632, precision: 0.20055710306406685,
        recall: 0.19532237673830594, iou_frame_mean: 0.14688277309547018, angle_up_accuracy: 0.5333333333333333,
        angle_up_precision: 0.5333333333333333, angle_up_recall: 1.0, angle_left_accuracy: 0.5944444444444444,
        angle_left_precision: 0.5944444444444444, angle_left_recall: 1.0, tip_visible_accuracy: 1.0,
        tip_visible_precision: 1.0, tip_visible_recall: 1.0, tail_visible_accuracy: 1.0,
        tail_visible_precision: 1.0, tail_visible_recall: 1.0}
      C: {n_frames: 300, n_present: 300, iou: 0.2519672264135637, precision: 0.39905439782100366,
        recall: 0.4060343024471868, iou_frame_mean: 0.21964200275915555, angle_up_accuracy: 0.5733333333333334,
        angle_up_precision: 0.6287878787878788, angle_up_recall: 0.8469387755102041,
        angle_left_accuracy: 0.37666666666666665, angle_left_precision: 0.37666666666666665,
        angle_left_recall: 1.0, tip_visible_accuracy: 0.69, tip_visible_precision: 0.7405857740585774,
        tip_visible_recall: 0.8509615384615384, tail_visible_accuracy: 0.62, tail_visible_precision: 0.62,
        tail_visible_recall: 1.0}
      D: {n_frames: 300, n_present: 300, iou: 0.11623975877927695, precision: 0.21940843370030758,
        recall: 0.19820825759542976, iou_frame_mean: 0.09703264786471162, angle_up_accuracy: 0.30333333333333334,
        angle_up_precision: 0.2656826568265683, angle_up_recall: 0.8780487804878049,
        angle_left_accuracy: 0.41, angle_left_precision: 0.40404040404040403, angle_left_recall: 1.0,
        tip_visible_accuracy: 0.6233333333333333, tip_visible_precision: 0.636734693877551,
        tip_visible_recall: 0.8666666666666667, tail_visible_accuracy: 0.8, tail_visible_precision: 0.8,
        tail_visible_recall: 1.0}
data:
  dataset: data/sim-train-256.h5
  dataset_attrs:
    fps: 0.0
    label_files: [data/sim-train/simtrain_A_000.labels.h5, data/sim-train/simtrain_A_001.labels.h5,
      data/sim-train/simtrain_A_002.labels.h5, data/sim-train/simtrain_A_003.labels.h5,
      data/sim-train/simtrain_A_004.labels.h5, data/sim-train/simtrain_A_005.labels.h5,
      data/sim-train/simtrain_A_006.labels.h5, data/sim-train/simtrain_A_007.labels.h5,
      data/sim-train/simtrain_A_008.labels.h5, data/sim-train/simtrain_A_009.labels.h5,
      data/sim-train/simtrain_A_010.labels.h5, data/sim-train/simtrain_A_011.labels.h5,
      data/sim-train/simtrain_A_012.labels.h5, data/sim-train/simtrain_A_013.labels.h5,
      data/sim-train/simtrain_A_014.labels.h5, data/sim-train/simtrain_A_015.labels.h5,
      data/sim-train/simtrain_A_016.labels.h5, data/sim-train/simtrain_A_017.labels.h5,
      data/sim-train/simtrain_A_018.labels.h5, data/sim-train/simtrain_A_019.labels.h5,
      data/sim-train/simtrain_A_020.labels.h5, data/sim-train/simtrain_A_021.labels.h5,
      data/sim-train/simtrain_A_022.labels.h5, data/sim-train/simtrain_A_023.labels.h5,
      data/sim-train/simtrain_A_024.labels.h5, data/sim-train/simtrain_A_025.labels.h5,
      data/sim-train/simtrain_A_026.labels.h5, data/sim-train/simtrain_A_027.labels.h5,
      data/sim-train/simtrain_A_028.labels.h5, data/sim-train/simtrain_A_029.labels.h5,
      data/sim-train/simtrain_B_000.labels.h5, data/sim-train/simtrain_B_001.labels.h5,
      data/sim-train/simtrain_B_002.labels.h5, data/sim-train/simtrain_B_003.labels.h5,
      data/sim-train/simtrain_B_004.labels.h5, data/sim-train/simtrain_B_005.labels.h5,
      data/sim-train/simtrain_B_006.labels.h5, data/sim-train/simtrain_B_007.labels.h5,
      data/sim-train/simtrain_B_008.labels.h5, data/sim-train/simtrain_B_009.labels.h5,
      data/sim-train/simtrain_B_010.labels.h5, data/sim-train/simtrain_B_011.labels.h5,
      data/sim-train/simtrain_B_012.labels.h5, data/sim-train/simtrain_B_013.labels.h5,
      data/sim-train/simtrain_B_014.labels.h5, data/sim-train/simtrain_B_015.labels.h5,
      data/sim-train/simtrain_B_016.labels.h5, data/sim-train/simtrain_B_017.labels.h5,
      data/sim-train/simtrain_B_018.labels.h5, data/sim-train/simtrain_B_019.labels.h5,
      data/sim-train/simtrain_B_020.labels.h5, data/sim-train/simtrain_B_021.labels.h5,
      data/sim-train/simtrain_B_022.labels.h5, data/sim-train/simtrain_B_023.labels.h5,
      data/sim-train/simtrain_B_024.labels.h5, data/sim-train/simtrain_B_025.labels.h5,
      data/sim-train/simtrain_B_026.labels.h5, data/sim-train/simtrain_B_027.labels.h5,
      data/sim-train/simtrain_B_028.labels.h5, data/sim-train/simtrain_B_029.labels.h5,
      data/sim-train/simtrain_C_000.labels.h5, data/sim-train/simtrain_C_001.labels.h5,
      data/sim-train/simtrain_C_002.labels.h5, data/sim-train/simtrain_C_003.labels.h5,
      data/sim-train/simtrain_C_004.labels.h5, data/sim-train/simtrain_C_005.labels.h5,
      data/sim-train/simtrain_C_006.labels.h5, data/sim-train/simtrain_C_007.labels.h5,
      data/sim-train/simtrain_C_008.labels.h5, data/sim-train/simtrain_C_009.labels.h5,
      data/sim-train/simtrain_C_010.labels.h5, data/sim-train/simtrain_C_011.labels.h5,
      data/sim-train/simtrain_C_012.labels.h5, data/sim-train/simtrain_C_013.labels.h5,
      data/sim-train/simtrain_C_014.labels.h5, data/sim-train/simtrain_C_015.labels.h5,
      data/sim-train/simtrain_C_016.labels.h5, data/sim-train/simtrain_C_017.labels.h5,
      data/sim-train/simtrain_C_018.labels.h5, data/sim-train/simtrain_C_019.labels.h5,
      data/sim-train/simtrain_C_020.labels.h5, data/sim-train/simtrain_C_021.labels.h5,
      data/sim-train/simtrain_C_022.labels.h5, data/sim-train/simtrain_C_023.labels.h5,
      data/sim-train/simtrain_C_024.labels.h5, data/sim-train/simtrain_C_025.labels.h5,
      data/sim-train/simtrain_C_026.labels.h5, data/sim-train/simtrain_C_027.labels.h5,
      data/sim-train/simtrain_C_028.labels.h5, data/sim-train/simtrain_C_029.labels.h5,
      data/sim-train/simtrain_C_030.labels.h5, data/sim-train/simtrain_C_031.labels.h5,
      data/sim-train/simtrain_C_032.labels.h5, data/sim-train/simtrain_C_033.labels.h5,
      data/sim-train/simtrain_C_034.labels.h5, data/sim-train/simtrain_C_035.labels.h5,
      data/sim-train/simtrain_C_036.labels.h5, data/sim-train/simtrain_C_037.labels.h5,
      data/sim-train/simtrain_C_038.labels.h5, data/sim-train/simtrain_C_039.labels.h5,
      data/sim-train/simtrain_C_040.labels.h5, data/sim-train/simtrain_C_041.labels.h5,
      data/sim-train/simtrain_C_042.labels.h5, data/sim-train/simtrain_C_043.labels.h5,
      data/sim-train/simtrain_C_044.labels.h5, data/sim-train/simtrain_C_045.labels.h5,
      data/sim-train/simtrain_C_046.labels.h5, data/sim-train/simtrain_C_047.labels.h5,
      data/sim-train/simtrain_C_048.labels.h5, data/sim-train/simtrain_C_049.labels.h5,
      data/sim-train/simtrain_D_000.labels.h5, data/sim-train/simtrain_D_001.labels.h5,
      data/sim-train/simtrain_D_002.labels.h5, data/sim-train/simtrain_D_003.labels.h5,
      data/sim-train/simtrain_D_004.labels.h5, data/sim-train/simtrain_D_005.labels.h5,
      data/sim-train/simtrain_D_006.labels.h5, data/sim-train/simtrain_D_007.labels.h5,
      data/sim-train/simtrain_D_008.labels.h5, data/sim-train/simtrain_D_009.labels.h5,
      data/sim-train/simtrain_D_010.labels.h5, data/sim-train/simtrain_D_011.labels.h5,
      data/sim-train/simtrain_D_012.labels.h5, data/sim-train/simtrain_D_013.labels.h5,
      data/sim-train/simtrain_D_014.labels.h5, data/sim-train/simtrain_D_015.labels.h5,
      data/sim-train/simtrain_D_016.labels.h5, data/sim-train/simtrain_D_017.labels.h5,
      data/sim-train/simtrain_D_018.labels.h5, data/sim-train/simtrain_D_019.labels.h5,
      data/sim-train/simtrain_D_020.labels.h5, data/sim-train/simtrain_D_021.labels.h5,
      data/sim-train/simtrain_D_022.labels.h5, data/sim-train/simtrain_D_023.labels.h5,
      data/sim-train/simtrain_D_024.labels.h5, data/sim-train/simtrain_D_025.labels.h5,
      data/sim-train/simtrain_D_026.labels.h5, data/sim-train/simtrain_D_027.labels.h5,
      data/sim-train/simtrain_D_028.labels.h5, data/sim-train/simtrain_D_029.labels.h5,
      data/sim-train/simtrain_D_030.labels.h5, data/sim-train/simtrain_D_031.labels.h5,
      data/sim-train/simtrain_D_032.labels.h5, data/sim-train/simtrain_D_033.labels.h5,
      data/sim-train/simtrain_D_034.labels.h5, data/sim-train/simtrain_D_035.labels.h5,
      data/sim-train/simtrain_D_036.labels.h5, data/sim-train/simtrain_D_037.labels.h5,
      data/sim-train/simtrain_D_038.labels.h5, data/sim-train/simtrain_D_039.labels.h5,
      data/sim-train/simtrain_D_040.labels.h5, data/sim-train/simtrain_D_041.labels.h5,
      data/sim-train/simtrain_D_042.labels.h5, data/sim-train/simtrain_D_043.labels.h5,
      data/sim-train/simtrain_D_044.labels.h5, data/sim-train/simtrain_D_045.labels.h5,
      data/sim-train/simtrain_D_046.labels.h5, data/sim-train/simtrain_D_047.labels.h5,
      data/sim-train/simtrain_D_048.labels.h5, data/sim-train/simtrain_D_049.labels.h5]
    msx_command: msx build-masks data/sim-train/simtrain_A_000.labels.h5 data/sim-train/simtrain_A_001.labels.h5
      data/sim-train/simtrain_A_002.labels.h5 data/sim-train/simtrain_A_003.labels.h5
      data/sim-train/simtrain_A_004.labels.h5 data/sim-train/simtrain_A_005.labels.h5
      data/sim-train/simtrain_A_006.labels.h5 data/sim-train/simtrain_A_007.labels.h5
      data/sim-train/simtrain_A_008.labels.h5 data/sim-train/simtrain_A_009.labels.h5
      data/sim-train/simtrain_A_010.labels.h5 data/sim-train/simtrain_A_011.labels.h5
      data/sim-train/simtrain_A_012.labels.h5 data/sim-train/simtrain_A_013.labels.h5
      data/sim-train/simtrain_A_014.labels.h5 data/sim-train/simtrain_A_015.labels.h5
      data/sim-train/simtrain_A_016.labels.h5 data/sim-train/simtrain_A_017.labels.h5
      data/sim-train/simtrain_A_018.labels.h5 data/sim-train/simtrain_A_019.labels.h5
      data/sim-train/simtrain_A_020.labels.h5 data/sim-train/simtrain_A_021.labels.h5
      data/sim-train/simtrain_A_022.labels.h5 data/sim-train/simtrain_A_023.labels.h5
      data/sim-train/simtrain_A_024.labels.h5 data/sim-train/simtrain_A_025.labels.h5
      data/sim-train/simtrain_A_026.labels.h5 data/sim-train/simtrain_A_027.labels.h5
      data/sim-train/simtrain_A_028.labels.h5 data/sim-train/simtrain_A_029.labels.h5
      data/sim-train/simtrain_B_000.labels.h5 data/sim-train/simtrain_B_001.labels.h5
      data/sim-train/simtrain_B_002.labels.h5 data/sim-train/simtrain_B_003.labels.h5
      data/sim-train/simtrain_B_004.labels.h5 data/sim-train/simtrain_B_005.labels.h5
      data/sim-train/simtrain_B_006.labels.h5 data/sim-train/simtrain_B_007.labels.h5
      data/sim-train/simtrain_B_008.labels.h5 data/sim-train/simtrain_B_009.labels.h5
      data/sim-train/simtrain_B_010.labels.h5 data/sim-train/simtrain_B_011.labels.h5
      data/sim-train/simtrain_B_012.labels.h5 data/sim-train/simtrain_B_013.labels.h5
      data/sim-train/simtrain_B_014.labels.h5 data/sim-train/simtrain_B_015.labels.h5
      data/sim-train/simtrain_B_016.labels.h5 data/sim-train/simtrain_B_017.labels.h5
      data/sim-train/simtrain_B_018.labels.h5 data/sim-train/simtrain_B_019.labels.h5
      data/sim-train/simtrain_B_020.labels.h5 data/sim-train/simtrain_B_021.labels.h5
      data/sim-train/simtrain_B_022.labels.h5 data/sim-train/simtrain_B_023.labels.h5
      data/sim-train/simtrain_B_024.labels.h5 data/sim-train/simtrain_B_025.labels.h5
      data/sim-train/simtrain_B_026.labels.h5 data/sim-train/simtrain_B_027.labels.h5
      data/sim-train/simtrain_B_028.labels.h5 data/sim-train/simtrain_B_029.labels.h5
      data/sim-train/simtrain_C_000.labels.h5 data/sim-train/simtrain_C_001.labels.h5
      data/sim-train/simtrain_C_002.labels.h5 data/sim-train/simtrain_C_003.labels.h5
      data/sim-train/simtrain_C_004.labels.h5 data/sim-train/simtrain_C_005.labels.h5
      data/sim-train/simtrain_C_006.labels.h5 data/sim-train/simtrain_C_007.labels.h5
      data/sim-train/simtrain_C_008.labels.h5 data/sim-train/simtrain_C_009.labels.h5
      data/sim-train/simtrain_C_010.labels.h5 data/sim-train/simtrain_C_011.labels.h5
      data/sim-train/simtrain_C_012.labels.h5 data/sim-train/simtrain_C_013.labels.h5
      data/sim-train/simtrain_C_014.labels.h5 data/sim-train/simtrain_C_015.labels.h5
      data/sim-train/simtrain_C_016.labels.h5 data/sim-train/simtrain_C_017.labels.h5
      data/sim-train/simtrain_C_018.labels.h5 data/sim-train/simtrain_C_019.labels.h5
      data/sim-train/simtrain_C_020.labels.h5 data/sim-train/simtrain_C_021.labels.h5
      data/sim-train/simtrain_C_022.labels.h5 data/sim-train/simtrain_C_023.labels.h5
      data/sim-train/simtrain_C_024.labels.h5 data/sim-train/simtrain_C_025.labels.h5
      data/sim-train/simtrain_C_026.labels.h5 data/sim-train/simtrain_C_027.labels.h5
      data/sim-train/simtrain_C_028.labels.h5 data/sim-train/simtrain_C_029.labels.h5
      data/sim-train/simtrain_C_030.labels.h5 data/sim-train/simtrain_C_031.labels.h5
      data/sim-train/simtrain_C_032.labels.h5 data/sim-train/simtrain_C_033.labels.h5
      data/sim-train/simtrain_C_034.labels.h5 data/sim-train/simtrain_C_035.labels.h5
      data/sim-train/simtrain_C_036.labels.h5 data/sim-train/simtrain_C_037.labels.h5
      data/sim-train/simtrain_C_038.labels.h5 data/sim-train/simtrain_C_039.labels.h5
      data/sim-train/simtrain_C_040.labels.h5 data/sim-train/simtrain_C_041.labels.h5
      data/sim-train/simtrain_C_042.labels.h5 data/sim-train/simtrain_C_043.labels.h5
      data/sim-train/simtrain_C_044.labels.h5 data/sim-train/simtrain_C_045.labels.h5
      data/sim-train/simtrain_C_046.labels.h5 data/sim-train/simtrain_C_047.labels.h5
      data/sim-train/simtrain_C_048.labels.h5 data/sim-train/simtrain_C_049.labels.h5
      data/sim-train/simtrain_D_000.labels.h5 data/sim-train/simtrain_D_001.labels.h5
      data/sim-train/simtrain_D_002.labels.h5 data/sim-train/simtrain_D_003.labels.h5
      data/sim-train/simtrain_D_004.labels.h5 data/sim-train/simtrain_D_005.labels.h5
      data/sim-train/simtrain_D_006.labels.h5 data/sim-train/simtrain_D_007.labels.h5
      data/sim-train/simtrain_D_008.labels.h5 data/sim-train/simtrain_D_009.labels.h5
      data/sim-train/simtrain_D_010.labels.h5 data/sim-train/simtrain_D_011.labels.h5
      data/sim-train/simtrain_D_012.labels.h5 data/sim-train/simtrain_D_013.labels.h5
      data/sim-train/simtrain_D_014.labels.h5 data/sim-train/simtrain_D_015.labels.h5
      data/sim-train/simtrain_D_016.labels.h5 data/sim-train/simtrain_D_017.labels.h5
      data/sim-train/simtrain_D_018.labels.h5 data/sim-train/simtrain_D_019.labels.h5
      data/sim-train/simtrain_D_020.labels.h5 data/sim-train/simtrain_D_021.labels.h5
      data/sim-train/simtrain_D_022.labels.h5 data/sim-train/simtrain_D_023.labels.h5
      data/sim-train/simtrain_D_024.labels.h5 data/sim-train/simtrain_D_025.labels.h5
      data/sim-train/simtrain_D_026.labels.h5 data/sim-train/simtrain_D_027.labels.h5
      data/sim-train/simtrain_D_028.labels.h5 data/sim-train/simtrain_D_029.labels.h5
      data/sim-train/simtrain_D_030.labels.h5 data/sim-train/simtrain_D_031.labels.h5
      data/sim-train/simtrain_D_032.labels.h5 data/sim-train/simtrain_D_033.labels.h5
      data/sim-train/simtrain_D_034.labels.h5 data/sim-train/simtrain_D_035.labels.h5
      data/sim-train/simtrain_D_036.labels.h5 data/sim-train/simtrain_D_037.labels.h5
      data/sim-train/simtrain_D_038.labels.h5 data/sim-train/simtrain_D_039.labels.h5
      data/sim-train/simtrain_D_040.labels.h5 data/sim-train/simtrain_D_041.labels.h5
      data/sim-train/simtrain_D_042.labels.h5 data/sim-train/simtrain_D_043.labels.h5
      data/sim-train/simtrain_D_044.labels.h5 data/sim-train/simtrain_D_045.labels.h5
      data/sim-train/simtrain_D_046.labels.h5 data/sim-train/simtrain_D_047.labels.h5
      data/sim-train/simtrain_D_048.labels.h5 data/sim-train/simtrain_D_049.labels.h5
      --out data/sim-train-256.h5 --size 256 --fps 0 --preview 8
    size: 256
  train_videos: [simtrain_A_001.mp4, simtrain_A_003.mp4, simtrain_A_005.mp4, simtrain_A_006.mp4,
    simtrain_A_008.mp4, simtrain_A_010.mp4, simtrain_A_011.mp4, simtrain_A_012.mp4,
    simtrain_A_013.mp4, simtrain_A_014.mp4, simtrain_A_015.mp4, simtrain_A_016.mp4,
    simtrain_A_017.mp4, simtrain_A_019.mp4, simtrain_A_020.mp4, simtrain_A_021.mp4,
    simtrain_A_022.mp4, simtrain_A_023.mp4, simtrain_A_024.mp4, simtrain_A_025.mp4,
    simtrain_A_026.mp4, simtrain_A_027.mp4, simtrain_A_028.mp4, simtrain_A_029.mp4,
    simtrain_B_000.mp4, simtrain_B_001.mp4, simtrain_B_002.mp4, simtrain_B_004.mp4,
    simtrain_B_009.mp4, simtrain_B_010.mp4, simtrain_B_011.mp4, simtrain_B_012.mp4,
    simtrain_B_013.mp4, simtrain_B_014.mp4, simtrain_B_015.mp4, simtrain_B_016.mp4,
    simtrain_B_017.mp4, simtrain_B_019.mp4, simtrain_B_020.mp4, simtrain_B_021.mp4,
    simtrain_B_022.mp4, simtrain_B_023.mp4, simtrain_B_024.mp4, simtrain_B_025.mp4,
    simtrain_B_026.mp4, simtrain_B_027.mp4, simtrain_B_028.mp4, simtrain_B_029.mp4,
    simtrain_C_000.mp4, simtrain_C_001.mp4, simtrain_C_002.mp4, simtrain_C_004.mp4,
    simtrain_C_005.mp4, simtrain_C_007.mp4, simtrain_C_009.mp4, simtrain_C_010.mp4,
    simtrain_C_012.mp4, simtrain_C_013.mp4, simtrain_C_014.mp4, simtrain_C_015.mp4,
    simtrain_C_017.mp4, simtrain_C_018.mp4, simtrain_C_019.mp4, simtrain_C_020.mp4,
    simtrain_C_021.mp4, simtrain_C_022.mp4, simtrain_C_024.mp4, simtrain_C_025.mp4,
    simtrain_C_026.mp4, simtrain_C_029.mp4, simtrain_C_030.mp4, simtrain_C_031.mp4,
    simtrain_C_033.mp4, simtrain_C_035.mp4, simtrain_C_036.mp4, simtrain_C_037.mp4,
    simtrain_C_038.mp4, simtrain_C_039.mp4, simtrain_C_040.mp4, simtrain_C_041.mp4,
    simtrain_C_042.mp4, simtrain_C_043.mp4, simtrain_C_044.mp4, simtrain_C_045.mp4,
    simtrain_C_046.mp4, simtrain_C_047.mp4, simtrain_C_048.mp4, simtrain_C_049.mp4,
    simtrain_D_000.mp4, simtrain_D_001.mp4, simtrain_D_002.mp4, simtrain_D_003.mp4,
    simtrain_D_004.mp4, simtrain_D_005.mp4, simtrain_D_006.mp4, simtrain_D_007.mp4,
    simtrain_D_009.mp4, simtrain_D_010.mp4, simtrain_D_011.mp4, simtrain_D_013.mp4,
    simtrain_D_014.mp4, simtrain_D_016.mp4, simtrain_D_017.mp4, simtrain_D_018.mp4,
    simtrain_D_019.mp4, simtrain_D_020.mp4, simtrain_D_021.mp4, simtrain_D_022.mp4,
    simtrain_D_023.mp4, simtrain_D_024.mp4, simtrain_D_025.mp4, simtrain_D_026.mp4,
    simtrain_D_027.mp4, simtrain_D_028.mp4, simtrain_D_029.mp4, simtrain_D_031.mp4,
    simtrain_D_032.mp4, simtrain_D_033.mp4, simtrain_D_035.mp4, simtrain_D_037.mp4,
    simtrain_D_039.mp4, simtrain_D_041.mp4, simtrain_D_042.mp4, simtrain_D_043.mp4,
    simtrain_D_046.mp4, simtrain_D_047.mp4, simtrain_D_048.mp4, simtrain_D_049.mp4]
  test_videos: [simtrain_A_000.mp4, simtrain_A_002.mp4, simtrain_A_004.mp4, simtrain_A_007.mp4,
    simtrain_A_009.mp4, simtrain_A_018.mp4, simtrain_B_003.mp4, simtrain_B_005.mp4,
    simtrain_B_006.mp4, simtrain_B_007.mp4, simtrain_B_008.mp4, simtrain_B_018.mp4,
    simtrain_C_003.mp4, simtrain_C_006.mp4, simtrain_C_008.mp4, simtrain_C_011.mp4,
    simtrain_C_016.mp4, simtrain_C_023.mp4, simtrain_C_027.mp4, simtrain_C_028.mp4,
    simtrain_C_032.mp4, simtrain_C_034.mp4, simtrain_D_008.mp4, simtrain_D_012.mp4,
    simtrain_D_015.mp4, simtrain_D_030.mp4, simtrain_D_034.mp4, simtrain_D_036.mp4,
    simtrain_D_038.mp4, simtrain_D_040.mp4, simtrain_D_044.mp4, simtrain_D_045.mp4]
  samples_train: 3840
  samples_test: 960
reproduce: make data masks model  (msx train data/sim-train-256.h5 --out models/msx-fast-sim
  --preset fast --folds 5 --fold 0 --epochs 5 --optimizer adam --lr 1e-3 --threads
  2 --seed 0; this run was stopped after 3,089 steps, 3.2 epochs, by the session's
  time)
notes: 'Trained on CPU (2 cores) for 21 minutes: 3,089 Adam steps of batch 4 on 3,840
  frames of 128 simulated trials (datasets/sim-train.yaml, 1280x1024 at 10 FPS, categories
  A:B:C:D = 3:3:5:5), fold 0 of 5 held out by video (32 videos, 960 frames). It finds
  the needle''s LINE well (across-needle error 0.1-0.25 mm, heading 0.5-2 deg on fresh
  clips) but is under-trained: held-out mask IoU 0.22, and its angle_up/angle_left
  bits are at chance, so it cannot yet tell the tip from the tail (flips in ~60% of
  frames) nor place the centre along the needle well (along-needle RMS 1.7-4 mm).
  The paper trained 20 epochs on 37,990 frames with ImageNet weights; give this recipe
  more steps (a GPU) before relying on it.'
