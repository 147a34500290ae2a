msx_format: model
msx_version: 1
msx_software_version: 0.1.0
msx_command: msx -v train data/sim-train-256.h5 --out models/msx-fast-sim --preset fast --folds 5 --fold 0 --epochs
  40 --optimizer adam --lr 3e-4 --threads 2 --seed 0 --name msx-fast-sim --resume --max-steps 15300 --amp --mask-bce-weight
  1
name: msx-fast-sim
architecture:
  name: unet_mobilenet_v2
  encoder: mobilenet_v2 (width_mult 0.5)
  encoder_depth: 5
  decoder_interpolation: nearest
  decoder_block: 2 x (conv3x3, batch norm, ReLU)
  smp_equivalent: null
config:
  encoder_width: 0.5
  decoder_channels:
  - 64
  - 32
  - 24
  - 16
  - 8
  input_size: 256
  dropout: 0.2
parameters: 1551693
input:
  size_px:
  - 256
  - 256
  color: RGB
  layout: NCHW
  scale: 1/255
  mean:
  - 0.485
  - 0.456
  - 0.406
  std:
  - 0.229
  - 0.224
  - 0.225
  multiple_of: 32
outputs:
  mask: logits, shape (N, 1, H, W); sigmoid gives the needle probability
  bits:
    names:
    - angle_up
    - angle_left
    - tip_visible
    - tail_visible
    activation: sigmoid
    shape: (N, 4)
weights:
  file: weights.pt
  dtype: float16
  sha256: a58dd46a797cf224d5fc8592fb44823f2f2e16112e9d5de422c4e12464217a4b
  bytes: 3260405
software:
  torch: 2.13.0+cpu
training:
  preset: fast
  encoder_width: null
  decoder_channels: null
  epochs: 40
  batch_size: 4
  lr: 0.0003
  optimizer: adam
  max_steps: 15300
  folds: 5
  fold: 0
  test_videos: []
  seed: 0
  threads: 2
  device: cpu
  amp: true
  encoder_weights: null
  eval_every: 5
  checkpoint_every_s: 120.0
  augment:
    rotate_probability: 1.0
    max_rotation_deg: 180.0
    color_probability: 0.8
    hue_shift_deg: 10.0
    saturation_range:
    - 0.7
    - 1.3
    lightness_range:
    - 0.8
    - 1.2
  loss:
    dice_weight: 1.0
    bits_weight: 1.0
    smooth: 1.0
    mask_bce_weight: 1.0
  steps: 15300
  epochs_done: 15
  images_per_s: 12.233046105349821
metrics:
  held_out:
    overall:
      n_frames: 960
      n_present: 960
      iou: 0.5118638866992207
      precision: 0.7308160043508146
      recall: 0.6307910967388611
      iou_frame_mean: 0.4702997764024365
      angle_up_accuracy: 0.6322916666666667
      angle_up_precision: 0.6155507559395248
      angle_up_recall: 0.6195652173913043
      angle_left_accuracy: 0.5739583333333333
      angle_left_precision: 0.5341959334565619
      angle_left_recall: 0.647982062780269
      tip_visible_accuracy: 0.7229166666666667
      tip_visible_precision: 0.9016666666666666
      tip_visible_recall: 0.7232620320855615
      tail_visible_accuracy: 0.759375
      tail_visible_precision: 0.8073089700996677
      tail_visible_recall: 0.9274809160305344
    per_category:
      A:
        n_frames: 180
        n_present: 180
        iou: 0.7407152529580217
        precision: 0.8392524774888073
        recall: 0.863177773178808
        iou_frame_mean: 0.7417979177219151
        angle_up_accuracy: 0.5388888888888889
        angle_up_precision: 0.5176470588235295
        angle_up_recall: 0.5116279069767442
        angle_left_accuracy: 0.6166666666666667
        angle_left_precision: 0.6907216494845361
        angle_left_recall: 0.6320754716981132
        tip_visible_accuracy: 1.0
        tip_visible_precision: 1.0
        tip_visible_recall: 1.0
        tail_visible_accuracy: 1.0
        tail_visible_precision: 1.0
        tail_visible_recall: 1.0
      B:
        n_frames: 180
        n_present: 180
        iou: 0.3928366879397807
        precision: 0.6375103734439834
        recall: 0.5058206911083017
        iou_frame_mean: 0.42849030595369736
        angle_up_accuracy: 0.6888888888888889
        angle_up_precision: 0.6428571428571429
        angle_up_recall: 0.9375
        angle_left_accuracy: 0.7055555555555556
        angle_left_precision: 0.68
        angle_left_recall: 0.9532710280373832
        tip_visible_accuracy: 1.0
        tip_visible_precision: 1.0
        tip_visible_recall: 1.0
        tail_visible_accuracy: 1.0
        tail_visible_precision: 1.0
        tail_visible_recall: 1.0
      C:
        n_frames: 300
        n_present: 300
        iou: 0.5658971096164334
        precision: 0.7133000661948165
        recall: 0.7325088893536917
        iou_frame_mean: 0.4511152404558249
        angle_up_accuracy: 0.6533333333333333
        angle_up_precision: 0.9035087719298246
        angle_up_recall: 0.5255102040816326
        angle_left_accuracy: 0.6433333333333333
        angle_left_precision: 0.5263157894736842
        angle_left_recall: 0.5309734513274337
        tip_visible_accuracy: 0.5166666666666667
        tip_visible_precision: 0.7787610619469026
        tip_visible_recall: 0.4230769230769231
        tail_visible_accuracy: 0.62
        tail_visible_precision: 0.62
        tail_visible_recall: 1.0
      D:
        n_frames: 300
        n_present: 300
        iou: 0.35464618760285244
        precision: 0.6958412261064233
        recall: 0.4197091664502727
        iou_frame_mean: 0.35103162529505066
        angle_up_accuracy: 0.6333333333333333
        angle_up_precision: 0.3870967741935484
        angle_up_recall: 0.5853658536585366
        angle_left_accuracy: 0.4
        angle_left_precision: 0.3333333333333333
        angle_left_recall: 0.5
        tip_visible_accuracy: 0.5966666666666667
        tip_visible_precision: 0.7322834645669292
        tip_visible_recall: 0.5166666666666667
        tail_visible_accuracy: 0.61
        tail_visible_precision: 0.7530864197530864
        tail_visible_recall: 0.7625
data:
  dataset: data/sim-train-256.h5
  dataset_attrs:
    fps: 0.0
    label_files:
    - data/sim-train/simtrain_A_000.labels.h5
    - data/sim-train/simtrain_A_001.labels.h5
    - data/sim-train/simtrain_A_002.labels.h5
    - data/sim-train/simtrain_A_003.labels.h5
    - data/sim-train/simtrain_A_004.labels.h5
    - data/sim-train/simtrain_A_005.labels.h5
    - data/sim-train/simtrain_A_006.labels.h5
    - data/sim-train/simtrain_A_007.labels.h5
    - data/sim-train/simtrain_A_008.labels.h5
    - data/sim-train/simtrain_A_009.labels.h5
    - data/sim-train/simtrain_A_010.labels.h5
    - data/sim-train/simtrain_A_011.labels.h5
    - data/sim-train/simtrain_A_012.labels.h5
    - data/sim-train/simtrain_A_013.labels.h5
    - data/sim-train/simtrain_A_014.labels.h5
    - data/sim-train/simtrain_A_015.labels.h5
    - data/sim-train/simtrain_A_016.labels.h5
    - data/sim-train/simtrain_A_017.labels.h5
    - data/sim-train/simtrain_A_018.labels.h5
    - data/sim-train/simtrain_A_019.labels.h5
    - data/sim-train/simtrain_A_020.labels.h5
    - data/sim-train/simtrain_A_021.labels.h5
    - data/sim-train/simtrain_A_022.labels.h5
    - data/sim-train/simtrain_A_023.labels.h5
    - data/sim-train/simtrain_A_024.labels.h5
    - data/sim-train/simtrain_A_025.labels.h5
    - data/sim-train/simtrain_A_026.labels.h5
    - data/sim-train/simtrain_A_027.labels.h5
    - data/sim-train/simtrain_A_028.labels.h5
    - data/sim-train/simtrain_A_029.labels.h5
    - data/sim-train/simtrain_B_000.labels.h5
    - data/sim-train/simtrain_B_001.labels.h5
    - data/sim-train/simtrain_B_002.labels.h5
    - data/sim-train/simtrain_B_003.labels.h5
    - data/sim-train/simtrain_B_004.labels.h5
    - data/sim-train/simtrain_B_005.labels.h5
    - data/sim-train/simtrain_B_006.labels.h5
    - data/sim-train/simtrain_B_007.labels.h5
    - data/sim-train/simtrain_B_008.labels.h5
    - data/sim-train/simtrain_B_009.labels.h5
    - data/sim-train/simtrain_B_010.labels.h5
    - data/sim-train/simtrain_B_011.labels.h5
    - data/sim-train/simtrain_B_012.labels.h5
    - data/sim-train/simtrain_B_013.labels.h5
    - data/sim-train/simtrain_B_014.labels.h5
    - data/sim-train/simtrain_B_015.labels.h5
    - data/sim-train/simtrain_B_016.labels.h5
    - data/sim-train/simtrain_B_017.labels.h5
    - data/sim-train/simtrain_B_018.labels.h5
    - data/sim-train/simtrain_B_019.labels.h5
    - data/sim-train/simtrain_B_020.labels.h5
    - data/sim-train/simtrain_B_021.labels.h5
    - data/sim-train/simtrain_B_022.labels.h5
    - data/sim-train/simtrain_B_023.labels.h5
    - data/sim-train/simtrain_B_024.labels.h5
    - data/sim-train/simtrain_B_025.labels.h5
    - data/sim-train/simtrain_B_026.labels.h5
    - data/sim-train/simtrain_B_027.labels.h5
    - data/sim-train/simtrain_B_028.labels.h5
    - data/sim-train/simtrain_B_029.labels.h5
    - data/sim-train/simtrain_C_000.labels.h5
    - data/sim-train/simtrain_C_001.labels.h5
    - data/sim-train/simtrain_C_002.labels.h5
    - data/sim-train/simtrain_C_003.labels.h5
    - data/sim-train/simtrain_C_004.labels.h5
    - data/sim-train/simtrain_C_005.labels.h5
    - data/sim-train/simtrain_C_006.labels.h5
    - data/sim-train/simtrain_C_007.labels.h5
    - data/sim-train/simtrain_C_008.labels.h5
    - data/sim-train/simtrain_C_009.labels.h5
    - data/sim-train/simtrain_C_010.labels.h5
    - data/sim-train/simtrain_C_011.labels.h5
    - data/sim-train/simtrain_C_012.labels.h5
    - data/sim-train/simtrain_C_013.labels.h5
    - data/sim-train/simtrain_C_014.labels.h5
    - data/sim-train/simtrain_C_015.labels.h5
    - data/sim-train/simtrain_C_016.labels.h5
    - data/sim-train/simtrain_C_017.labels.h5
    - data/sim-train/simtrain_C_018.labels.h5
    - data/sim-train/simtrain_C_019.labels.h5
    - data/sim-train/simtrain_C_020.labels.h5
    - data/sim-train/simtrain_C_021.labels.h5
    - data/sim-train/simtrain_C_022.labels.h5
    - data/sim-train/simtrain_C_023.labels.h5
    - data/sim-train/simtrain_C_024.labels.h5
    - data/sim-train/simtrain_C_025.labels.h5
    - data/sim-train/simtrain_C_026.labels.h5
    - data/sim-train/simtrain_C_027.labels.h5
    - data/sim-train/simtrain_C_028.labels.h5
    - data/sim-train/simtrain_C_029.labels.h5
    - data/sim-train/simtrain_C_030.labels.h5
    - data/sim-train/simtrain_C_031.labels.h5
    - data/sim-train/simtrain_C_032.labels.h5
    - data/sim-train/simtrain_C_033.labels.h5
    - data/sim-train/simtrain_C_034.labels.h5
    - data/sim-train/simtrain_C_035.labels.h5
    - data/sim-train/simtrain_C_036.labels.h5
    - data/sim-train/simtrain_C_037.labels.h5
    - data/sim-train/simtrain_C_038.labels.h5
    - data/sim-train/simtrain_C_039.labels.h5
    - data/sim-train/simtrain_C_040.labels.h5
    - data/sim-train/simtrain_C_041.labels.h5
    - data/sim-train/simtrain_C_042.labels.h5
    - data/sim-train/simtrain_C_043.labels.h5
    - data/sim-train/simtrain_C_044.labels.h5
    - data/sim-train/simtrain_C_045.labels.h5
    - data/sim-train/simtrain_C_046.labels.h5
    - data/sim-train/simtrain_C_047.labels.h5
    - data/sim-train/simtrain_C_048.labels.h5
    - data/sim-train/simtrain_C_049.labels.h5
    - data/sim-train/simtrain_D_000.labels.h5
    - data/sim-train/simtrain_D_001.labels.h5
    - data/sim-train/simtrain_D_002.labels.h5
    - data/sim-train/simtrain_D_003.labels.h5
    - data/sim-train/simtrain_D_004.labels.h5
    - data/sim-train/simtrain_D_005.labels.h5
    - data/sim-train/simtrain_D_006.labels.h5
    - data/sim-train/simtrain_D_007.labels.h5
    - data/sim-train/simtrain_D_008.labels.h5
    - data/sim-train/simtrain_D_009.labels.h5
    - data/sim-train/simtrain_D_010.labels.h5
    - data/sim-train/simtrain_D_011.labels.h5
    - data/sim-train/simtrain_D_012.labels.h5
    - data/sim-train/simtrain_D_013.labels.h5
    - data/sim-train/simtrain_D_014.labels.h5
    - data/sim-train/simtrain_D_015.labels.h5
    - data/sim-train/simtrain_D_016.labels.h5
    - data/sim-train/simtrain_D_017.labels.h5
    - data/sim-train/simtrain_D_018.labels.h5
    - data/sim-train/simtrain_D_019.labels.h5
    - data/sim-train/simtrain_D_020.labels.h5
    - data/sim-train/simtrain_D_021.labels.h5
    - data/sim-train/simtrain_D_022.labels.h5
    - data/sim-train/simtrain_D_023.labels.h5
    - data/sim-train/simtrain_D_024.labels.h5
    - data/sim-train/simtrain_D_025.labels.h5
    - data/sim-train/simtrain_D_026.labels.h5
    - data/sim-train/simtrain_D_027.labels.h5
    - data/sim-train/simtrain_D_028.labels.h5
    - data/sim-train/simtrain_D_029.labels.h5
    - data/sim-train/simtrain_D_030.labels.h5
    - data/sim-train/simtrain_D_031.labels.h5
    - data/sim-train/simtrain_D_032.labels.h5
    - data/sim-train/simtrain_D_033.labels.h5
    - data/sim-train/simtrain_D_034.labels.h5
    - data/sim-train/simtrain_D_035.labels.h5
    - data/sim-train/simtrain_D_036.labels.h5
    - data/sim-train/simtrain_D_037.labels.h5
    - data/sim-train/simtrain_D_038.labels.h5
    - data/sim-train/simtrain_D_039.labels.h5
    - data/sim-train/simtrain_D_040.labels.h5
    - data/sim-train/simtrain_D_041.labels.h5
    - data/sim-train/simtrain_D_042.labels.h5
    - data/sim-train/simtrain_D_043.labels.h5
    - data/sim-train/simtrain_D_044.labels.h5
    - data/sim-train/simtrain_D_045.labels.h5
    - data/sim-train/simtrain_D_046.labels.h5
    - data/sim-train/simtrain_D_047.labels.h5
    - data/sim-train/simtrain_D_048.labels.h5
    - data/sim-train/simtrain_D_049.labels.h5
    msx_command: msx build-masks data/sim-train/simtrain_A_000.labels.h5 data/sim-train/simtrain_A_001.labels.h5
      data/sim-train/simtrain_A_002.labels.h5 data/sim-train/simtrain_A_003.labels.h5 data/sim-train/simtrain_A_004.labels.h5
      data/sim-train/simtrain_A_005.labels.h5 data/sim-train/simtrain_A_006.labels.h5 data/sim-train/simtrain_A_007.labels.h5
      data/sim-train/simtrain_A_008.labels.h5 data/sim-train/simtrain_A_009.labels.h5 data/sim-train/simtrain_A_010.labels.h5
      data/sim-train/simtrain_A_011.labels.h5 data/sim-train/simtrain_A_012.labels.h5 data/sim-train/simtrain_A_013.labels.h5
      data/sim-train/simtrain_A_014.labels.h5 data/sim-train/simtrain_A_015.labels.h5 data/sim-train/simtrain_A_016.labels.h5
      data/sim-train/simtrain_A_017.labels.h5 data/sim-train/simtrain_A_018.labels.h5 data/sim-train/simtrain_A_019.labels.h5
      data/sim-train/simtrain_A_020.labels.h5 data/sim-train/simtrain_A_021.labels.h5 data/sim-train/simtrain_A_022.labels.h5
      data/sim-train/simtrain_A_023.labels.h5 data/sim-train/simtrain_A_024.labels.h5 data/sim-train/simtrain_A_025.labels.h5
      data/sim-train/simtrain_A_026.labels.h5 data/sim-train/simtrain_A_027.labels.h5 data/sim-train/simtrain_A_028.labels.h5
      data/sim-train/simtrain_A_029.labels.h5 data/sim-train/simtrain_B_000.labels.h5 data/sim-train/simtrain_B_001.labels.h5
      data/sim-train/simtrain_B_002.labels.h5 data/sim-train/simtrain_B_003.labels.h5 data/sim-train/simtrain_B_004.labels.h5
      data/sim-train/simtrain_B_005.labels.h5 data/sim-train/simtrain_B_006.labels.h5 data/sim-train/simtrain_B_007.labels.h5
      data/sim-train/simtrain_B_008.labels.h5 data/sim-train/simtrain_B_009.labels.h5 data/sim-train/simtrain_B_010.labels.h5
      data/sim-train/simtrain_B_011.labels.h5 data/sim-train/simtrain_B_012.labels.h5 data/sim-train/simtrain_B_013.labels.h5
      data/sim-train/simtrain_B_014.labels.h5 data/sim-train/simtrain_B_015.labels.h5 data/sim-train/simtrain_B_016.labels.h5
      data/sim-train/simtrain_B_017.labels.h5 data/sim-train/simtrain_B_018.labels.h5 data/sim-train/simtrain_B_019.labels.h5
      data/sim-train/simtrain_B_020.labels.h5 data/sim-train/simtrain_B_021.labels.h5 data/sim-train/simtrain_B_022.labels.h5
      data/sim-train/simtrain_B_023.labels.h5 data/sim-train/simtrain_B_024.labels.h5 data/sim-train/simtrain_B_025.labels.h5
      data/sim-train/simtrain_B_026.labels.h5 data/sim-train/simtrain_B_027.labels.h5 data/sim-train/simtrain_B_028.labels.h5
      data/sim-train/simtrain_B_029.labels.h5 data/sim-train/simtrain_C_000.labels.h5 data/sim-train/simtrain_C_001.labels.h5
      data/sim-train/simtrain_C_002.labels.h5 data/sim-train/simtrain_C_003.labels.h5 data/sim-train/simtrain_C_004.labels.h5
      data/sim-train/simtrain_C_005.labels.h5 data/sim-train/simtrain_C_006.labels.h5 data/sim-train/simtrain_C_007.labels.h5
      data/sim-train/simtrain_C_008.labels.h5 data/sim-train/simtrain_C_009.labels.h5 data/sim-train/simtrain_C_010.labels.h5
      data/sim-train/simtrain_C_011.labels.h5 data/sim-train/simtrain_C_012.labels.h5 data/sim-train/simtrain_C_013.labels.h5
      data/sim-train/simtrain_C_014.labels.h5 data/sim-train/simtrain_C_015.labels.h5 data/sim-train/simtrain_C_016.labels.h5
      data/sim-train/simtrain_C_017.labels.h5 data/sim-train/simtrain_C_018.labels.h5 data/sim-train/simtrain_C_019.labels.h5
      data/sim-train/simtrain_C_020.labels.h5 data/sim-train/simtrain_C_021.labels.h5 data/sim-train/simtrain_C_022.labels.h5
      data/sim-train/simtrain_C_023.labels.h5 data/sim-train/simtrain_C_024.labels.h5 data/sim-train/simtrain_C_025.labels.h5
      data/sim-train/simtrain_C_026.labels.h5 data/sim-train/simtrain_C_027.labels.h5 data/sim-train/simtrain_C_028.labels.h5
      data/sim-train/simtrain_C_029.labels.h5 data/sim-train/simtrain_C_030.labels.h5 data/sim-train/simtrain_C_031.labels.h5
      data/sim-train/simtrain_C_032.labels.h5 data/sim-train/simtrain_C_033.labels.h5 data/sim-train/simtrain_C_034.labels.h5
      data/sim-train/simtrain_C_035.labels.h5 data/sim-train/simtrain_C_036.labels.h5 data/sim-train/simtrain_C_037.labels.h5
      data/sim-train/simtrain_C_038.labels.h5 data/sim-train/simtrain_C_039.labels.h5 data/sim-train/simtrain_C_040.labels.h5
      data/sim-train/simtrain_C_041.labels.h5 data/sim-train/simtrain_C_042.labels.h5 data/sim-train/simtrain_C_043.labels.h5
      data/sim-train/simtrain_C_044.labels.h5 data/sim-train/simtrain_C_045.labels.h5 data/sim-train/simtrain_C_046.labels.h5
      data/sim-train/simtrain_C_047.labels.h5 data/sim-train/simtrain_C_048.labels.h5 data/sim-train/simtrain_C_049.labels.h5
      data/sim-train/simtrain_D_000.labels.h5 data/sim-train/simtrain_D_001.labels.h5 data/sim-train/simtrain_D_002.labels.h5
      data/sim-train/simtrain_D_003.labels.h5 data/sim-train/simtrain_D_004.labels.h5 data/sim-train/simtrain_D_005.labels.h5
      data/sim-train/simtrain_D_006.labels.h5 data/sim-train/simtrain_D_007.labels.h5 data/sim-train/simtrain_D_008.labels.h5
      data/sim-train/simtrain_D_009.labels.h5 data/sim-train/simtrain_D_010.labels.h5 data/sim-train/simtrain_D_011.labels.h5
      data/sim-train/simtrain_D_012.labels.h5 data/sim-train/simtrain_D_013.labels.h5 data/sim-train/simtrain_D_014.labels.h5
      data/sim-train/simtrain_D_015.labels.h5 data/sim-train/simtrain_D_016.labels.h5 data/sim-train/simtrain_D_017.labels.h5
      data/sim-train/simtrain_D_018.labels.h5 data/sim-train/simtrain_D_019.labels.h5 data/sim-train/simtrain_D_020.labels.h5
      data/sim-train/simtrain_D_021.labels.h5 data/sim-train/simtrain_D_022.labels.h5 data/sim-train/simtrain_D_023.labels.h5
      data/sim-train/simtrain_D_024.labels.h5 data/sim-train/simtrain_D_025.labels.h5 data/sim-train/simtrain_D_026.labels.h5
      data/sim-train/simtrain_D_027.labels.h5 data/sim-train/simtrain_D_028.labels.h5 data/sim-train/simtrain_D_029.labels.h5
      data/sim-train/simtrain_D_030.labels.h5 data/sim-train/simtrain_D_031.labels.h5 data/sim-train/simtrain_D_032.labels.h5
      data/sim-train/simtrain_D_033.labels.h5 data/sim-train/simtrain_D_034.labels.h5 data/sim-train/simtrain_D_035.labels.h5
      data/sim-train/simtrain_D_036.labels.h5 data/sim-train/simtrain_D_037.labels.h5 data/sim-train/simtrain_D_038.labels.h5
      data/sim-train/simtrain_D_039.labels.h5 data/sim-train/simtrain_D_040.labels.h5 data/sim-train/simtrain_D_041.labels.h5
      data/sim-train/simtrain_D_042.labels.h5 data/sim-train/simtrain_D_043.labels.h5 data/sim-train/simtrain_D_044.labels.h5
      data/sim-train/simtrain_D_045.labels.h5 data/sim-train/simtrain_D_046.labels.h5 data/sim-train/simtrain_D_047.labels.h5
      data/sim-train/simtrain_D_048.labels.h5 data/sim-train/simtrain_D_049.labels.h5 --out data/sim-train-256.h5
      --size 256 --fps 0 --preview 8
    size: 256
  train_videos:
  - simtrain_A_001.mp4
  - simtrain_A_003.mp4
  - simtrain_A_005.mp4
  - simtrain_A_006.mp4
  - simtrain_A_008.mp4
  - simtrain_A_010.mp4
  - simtrain_A_011.mp4
  - simtrain_A_012.mp4
  - simtrain_A_013.mp4
  - simtrain_A_014.mp4
  - simtrain_A_015.mp4
  - simtrain_A_016.mp4
  - simtrain_A_017.mp4
  - simtrain_A_019.mp4
  - simtrain_A_020.mp4
  - simtrain_A_021.mp4
  - simtrain_A_022.mp4
  - simtrain_A_023.mp4
  - simtrain_A_024.mp4
  - simtrain_A_025.mp4
  - simtrain_A_026.mp4
  - simtrain_A_027.mp4
  - simtrain_A_028.mp4
  - simtrain_A_029.mp4
  - simtrain_B_000.mp4
  - simtrain_B_001.mp4
  - simtrain_B_002.mp4
  - simtrain_B_004.mp4
  - simtrain_B_009.mp4
  - simtrain_B_010.mp4
  - simtrain_B_011.mp4
  - simtrain_B_012.mp4
  - simtrain_B_013.mp4
  - simtrain_B_014.mp4
  - simtrain_B_015.mp4
  - simtrain_B_016.mp4
  - simtrain_B_017.mp4
  - simtrain_B_019.mp4
  - simtrain_B_020.mp4
  - simtrain_B_021.mp4
  - simtrain_B_022.mp4
  - simtrain_B_023.mp4
  - simtrain_B_024.mp4
  - simtrain_B_025.mp4
  - simtrain_B_026.mp4
  - simtrain_B_027.mp4
  - simtrain_B_028.mp4
  - simtrain_B_029.mp4
  - simtrain_C_000.mp4
  - simtrain_C_001.mp4
  - simtrain_C_002.mp4
  - simtrain_C_004.mp4
  - simtrain_C_005.mp4
  - simtrain_C_007.mp4
  - simtrain_C_009.mp4
  - simtrain_C_010.mp4
  - simtrain_C_012.mp4
  - simtrain_C_013.mp4
  - simtrain_C_014.mp4
  - simtrain_C_015.mp4
  - simtrain_C_017.mp4
  - simtrain_C_018.mp4
  - simtrain_C_019.mp4
  - simtrain_C_020.mp4
  - simtrain_C_021.mp4
  - simtrain_C_022.mp4
  - simtrain_C_024.mp4
  - simtrain_C_025.mp4
  - simtrain_C_026.mp4
  - simtrain_C_029.mp4
  - simtrain_C_030.mp4
  - simtrain_C_031.mp4
  - simtrain_C_033.mp4
  - simtrain_C_035.mp4
  - simtrain_C_036.mp4
  - simtrain_C_037.mp4
  - simtrain_C_038.mp4
  - simtrain_C_039.mp4
  - simtrain_C_040.mp4
  - simtrain_C_041.mp4
  - simtrain_C_042.mp4
  - simtrain_C_043.mp4
  - simtrain_C_044.mp4
  - simtrain_C_045.mp4
  - simtrain_C_046.mp4
  - simtrain_C_047.mp4
  - simtrain_C_048.mp4
  - simtrain_C_049.mp4
  - simtrain_D_000.mp4
  - simtrain_D_001.mp4
  - simtrain_D_002.mp4
  - simtrain_D_003.mp4
  - simtrain_D_004.mp4
  - simtrain_D_005.mp4
  - simtrain_D_006.mp4
  - simtrain_D_007.mp4
  - simtrain_D_009.mp4
  - simtrain_D_010.mp4
  - simtrain_D_011.mp4
  - simtrain_D_013.mp4
  - simtrain_D_014.mp4
  - simtrain_D_016.mp4
  - simtrain_D_017.mp4
  - simtrain_D_018.mp4
  - simtrain_D_019.mp4
  - simtrain_D_020.mp4
  - simtrain_D_021.mp4
  - simtrain_D_022.mp4
  - simtrain_D_023.mp4
  - simtrain_D_024.mp4
  - simtrain_D_025.mp4
  - simtrain_D_026.mp4
  - simtrain_D_027.mp4
  - simtrain_D_028.mp4
  - simtrain_D_029.mp4
  - simtrain_D_031.mp4
  - simtrain_D_032.mp4
  - simtrain_D_033.mp4
  - simtrain_D_035.mp4
  - simtrain_D_037.mp4
  - simtrain_D_039.mp4
  - simtrain_D_041.mp4
  - simtrain_D_042.mp4
  - simtrain_D_043.mp4
  - simtrain_D_046.mp4
  - simtrain_D_047.mp4
  - simtrain_D_048.mp4
  - simtrain_D_049.mp4
  test_videos:
  - simtrain_A_000.mp4
  - simtrain_A_002.mp4
  - simtrain_A_004.mp4
  - simtrain_A_007.mp4
  - simtrain_A_009.mp4
  - simtrain_A_018.mp4
  - simtrain_B_003.mp4
  - simtrain_B_005.mp4
  - simtrain_B_006.mp4
  - simtrain_B_007.mp4
  - simtrain_B_008.mp4
  - simtrain_B_018.mp4
  - simtrain_C_003.mp4
  - simtrain_C_006.mp4
  - simtrain_C_008.mp4
  - simtrain_C_011.mp4
  - simtrain_C_016.mp4
  - simtrain_C_023.mp4
  - simtrain_C_027.mp4
  - simtrain_C_028.mp4
  - simtrain_C_032.mp4
  - simtrain_C_034.mp4
  - simtrain_D_008.mp4
  - simtrain_D_012.mp4
  - simtrain_D_015.mp4
  - simtrain_D_030.mp4
  - simtrain_D_034.mp4
  - simtrain_D_036.mp4
  - simtrain_D_038.mp4
  - simtrain_D_040.mp4
  - simtrain_D_044.mp4
  - simtrain_D_045.mp4
  samples_train: 3840
  samples_test: 960
reproduce: 'make data masks model  (three stages of one run, each resuming the last checkpoint: msx train data/sim-train-256.h5
  --out models/msx-fast-sim --preset fast --folds 5 --fold 0 --epochs 40 --optimizer adam --threads 2 --seed 0 with
  (1) --lr 1e-3 --max-steps 5600; (2) --lr 1e-3 --max-steps 13827 --resume --amp --mask-bce-weight 1; (3) --lr 3e-4
  --max-steps 15300 --resume --amp --mask-bce-weight 1; the stages were themselves interrupted and resumed, so a
  rerun repeats the recipe, not the exact bits)'
notes: 'Trained on CPU (2 cores) for about 2 hours in three stages: 5,600 Adam steps at lr 1e-3 with the paper''s
  loss (dice + bits BCE), then to step 13,827 with a per-pixel mask BCE added and bf16 autocast, then to 15,300
  at lr 3e-4; batch 4, 15.9 epochs of 3,840 frames of 128 simulated trials (datasets/sim-train.yaml, 1280x1024 at
  10 FPS, categories A:B:C:D = 3:3:5:5), fold 0 of 5 held out by video (32 videos, 960 frames). Held-out mask IoU
  0.51 (A 0.74, B 0.39, C 0.57, D 0.35; 0.33 at step 5,600), precision 0.73, recall 0.63. The direction bits are
  still weak (angle_up/angle_left accuracy 0.63/0.57), so polarity from this model alone is unreliable: msx servo
  judges it from the needle''s response to the currents instead. The paper trained 20 epochs on 37,990 real frames
  from ImageNet weights; more steps (a GPU) are the next lever.'
