# Held-out videos of the servo fine-tuning experiment (make model-servo; keys of msx train --config).
# The shipped model held out fold 0 of 5 of sim-train (its first 32 names, as in finetune-wide.yaml): they
# stay held out. Of the servo recordings (make servo-rec: truth-localizer runs of the running suture in
# seeds 100-103, recorded at 2 frames/s), seed 103 of each category is held out too. The servo evaluation
# (make servo-eval) runs seeds 1-3: scenes no stage trained on.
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
  - servo_A_s103.mp4
  - servo_B_s103.mp4
  - servo_C_s103.mp4
  - servo_D_s103.mp4
