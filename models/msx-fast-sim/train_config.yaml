msx_format: train_config
msx_version: 1
msx_software_version: 0.1.0
msx_command: msx -v train data/sim-train-256.h5 --out models/msx-fast-sim --preset
  fast --folds 5 --fold 0 --epochs 40 --optimizer adam --lr 3e-4 --threads 2 --seed
  0 --name msx-fast-sim --resume --max-steps 15300 --amp --mask-bce-weight 1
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
test_videos: [simtrain_A_000.mp4, simtrain_A_002.mp4, simtrain_A_004.mp4, simtrain_A_007.mp4,
  simtrain_A_009.mp4, simtrain_A_018.mp4, simtrain_B_003.mp4, simtrain_B_005.mp4,
  simtrain_B_006.mp4, simtrain_B_007.mp4, simtrain_B_008.mp4, simtrain_B_018.mp4,
  simtrain_C_003.mp4, simtrain_C_006.mp4, simtrain_C_008.mp4, simtrain_C_011.mp4,
  simtrain_C_016.mp4, simtrain_C_023.mp4, simtrain_C_027.mp4, simtrain_C_028.mp4,
  simtrain_C_032.mp4, simtrain_C_034.mp4, simtrain_D_008.mp4, simtrain_D_012.mp4,
  simtrain_D_015.mp4, simtrain_D_030.mp4, simtrain_D_034.mp4, simtrain_D_036.mp4,
  simtrain_D_038.mp4, simtrain_D_040.mp4, simtrain_D_044.mp4, simtrain_D_045.mp4]
seed: 0
threads: 2
device: auto
amp: true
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
loss: {dice_weight: 1.0, bits_weight: 1.0, smooth: 1.0, mask_bce_weight: 1.0}
dataset: data/sim-train-256.h5
net:
  encoder_width: 0.5
  decoder_channels: [64, 32, 24, 16, 8]
  input_size: 256
  dropout: 0.2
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
