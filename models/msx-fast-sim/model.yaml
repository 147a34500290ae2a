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
weights: {file: weights.pt, dtype: float16, sha256: e74e3cc8b2329c794f19df7dbfb774136f6d82d4f426b27cc007dfb9487eb218,
  bytes: 3260405}
software: {torch: 2.13.0+cpu}
training:
  preset: fast
  encoder_width: null
  decoder_channels: null
  epochs: 8
  batch_size: 4
  lr: 0.001
  optimizer: adam
  max_steps: 5600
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
  steps: 5600
  epochs_done: 5
  images_per_s: 10.738774648941092
metrics:
  held_out:
    overall: {n_frames: 960, n_present: 960, iou: 0.3282615239169235, precision: 0.48415839726875387,
      recall: 0.5048180360146562, iou_frame_mean: 0.30981682228147184, angle_up_accuracy: 0.60625,
      angle_up_precision: 0.578544061302682, angle_up_recall: 0.6565217391304348,
      angle_left_accuracy: 0.5354166666666667, angle_left_precision: 0.5, angle_left_recall: 0.8340807174887892,
      tip_visible_accuracy: 0.7427083333333333, tip_visible_precision: 0.8111801242236025,
      tip_visible_recall: 0.8729946524064172, tail_visible_accuracy: 0.81875, tail_visible_precision: 0.81875,
      tail_visible_recall: 1.0}
    per_category:
      A: {n_frames: 180, n_present: 180, iou: 0.5498867240598097, precision: 0.647474337907339,
        recall: 0.7848716887417219, iou_frame_mean: 0.5526361848716806, angle_up_accuracy: 0.6333333333333333,
        angle_up_precision: 0.5657894736842105, angle_up_recall: 1.0, angle_left_accuracy: 0.5777777777777777,
        angle_left_precision: 0.6, angle_left_recall: 0.8490566037735849, tip_visible_accuracy: 1.0,
        tip_visible_precision: 1.0, tip_visible_recall: 1.0, tail_visible_accuracy: 1.0,
        tail_visible_precision: 1.0, tail_visible_recall: 1.0}
      B: {n_frames: 180, n_present: 180, iou: 0.1657432974080342, precision: 0.3386844308543555,
        recall: 0.24504846186262116, iou_frame_mean: 0.20254044182939165, angle_up_accuracy: 0.4222222222222222,
        angle_up_precision: 0.4714285714285714, angle_up_recall: 0.6875, angle_left_accuracy: 0.5555555555555556,
        angle_left_precision: 0.6030534351145038, angle_left_recall: 0.7383177570093458,
        tip_visible_accuracy: 1.0, tip_visible_precision: 1.0, tip_visible_recall: 1.0,
        tail_visible_accuracy: 1.0, tail_visible_precision: 1.0, tail_visible_recall: 1.0}
      C: {n_frames: 300, n_present: 300, iou: 0.3921537783930032, precision: 0.4960799140366936,
        recall: 0.6517987868646726, iou_frame_mean: 0.34197211205929146, angle_up_accuracy: 0.5033333333333333,
        angle_up_precision: 0.6974789915966386, angle_up_recall: 0.42346938775510207,
        angle_left_accuracy: 0.34, angle_left_precision: 0.33067729083665337, angle_left_recall: 0.7345132743362832,
        tip_visible_accuracy: 0.6833333333333333, tip_visible_precision: 0.8192090395480226,
        tip_visible_recall: 0.6971153846153846, tail_visible_accuracy: 0.62, tail_visible_precision: 0.62,
        tail_visible_recall: 1.0}
      D: {n_frames: 300, n_present: 300, iou: 0.21076446382608982, precision: 0.36374954022012845,
        recall: 0.33383536743702935, iou_frame_mean: 0.19633574322077496, angle_up_accuracy: 0.8033333333333333,
        angle_up_precision: 0.6036036036036037, angle_up_recall: 0.8170731707317073,
        angle_left_accuracy: 0.6933333333333334, angle_left_precision: 0.5660377358490566,
        angle_left_recall: 1.0, tip_visible_accuracy: 0.49333333333333335, tip_visible_precision: 0.5522388059701493,
        tip_visible_recall: 0.8222222222222222, tail_visible_accuracy: 0.8, tail_visible_precision: 0.8,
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
  2 --seed 0 --max-steps 5600; this run was stopped and resumed twice, see notes)
notes: 'Trained on CPU (2 cores) for about 40 minutes: 5,600 Adam steps (lr 1e-3)
  of batch 4, 5.8 epochs of 3,840 frames of 128 simulated trials (datasets/sim-train.yaml,
  1280x1024 at 10 FPS, categories A:B:C:D = 3:3:5:5), fold 0 of 5 held out by video
  (32 videos, 960 frames); stopped by SIGTERM at step 3,089 and resumed from its checkpoint.
  It finds the needle''s line well (across-needle error 0.06-0.13 mm in A-C on fresh
  clips) but is under-trained: held-out mask IoU 0.33, angle_up/angle_left accuracy
  0.61/0.54, so it often swaps tip and tail (flips in ~43% of frames) and misplaces
  the centre along the needle. The paper trained 20 epochs on 37,990 frames from ImageNet
  weights; give this recipe more steps (a GPU) before relying on it.'
