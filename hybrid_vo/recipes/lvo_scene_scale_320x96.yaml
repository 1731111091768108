# EXPERIMENT, NOT SHIPPED (docs/lvo.md, "What sets L-VO's step length"): on the test split it
# reads 12.09 % / 3.06 against the shipped 6.27 / 2.64, because the learned depth it now
# follows is itself 10-18 % long on the road there; on the real clips 20.7 % per pair pooled
# against 21.7 (01 and 02 read 0.6-0.8 of the length with either model: not the depth's scale).
# L-VO fine-tuned to read its metric scale from the depth (issue 17): the shipped L-VO(3D)
# (the 36 000-step run of lvo_scale_320x96.yaml) trained on for 3 000 steps with the scene-scale
# augmentation on: every pair's scene and motion scaled by one factor in [0.74, 1.35] (depths
# and translation label times k, flow unchanged). Without it the network reads the step length
# from the flow and a speed prior and follows the depth's scale by only ~12 %
# (hybrid-vo eval lvo, depth-scale elasticity). Same worlds and inputs as the scale recipe.
#   hybrid-vo train lvo --config hybrid_vo/recipes/lvo_scene_scale_320x96.yaml --variant 3d --out out/train_lvo_scene_3d
init_weights: out/train_lvo_scale_3d/lvo_3d.pt   # STEPS=36000 VARIANTS=3d tools/train_lvo scale
max_steps: 3000
epochs: 100
batch_size: 16
lr: 1.0e-4
lr_decay: 0.9
bf16: true
threads: 1
lambda_mean: 100.0
data:
  split: paper
  real_kitti: false      # the real clips stay unseen: they measure L-VO on real streets
  synth_seqs: ["00", "01", "02", "08", "09"]
  synth_windows: 6
  synth_frames: 420
  generated_seeds: [20, 21, 22, 23]
  moving_cars: 5
  pair_strides: [1, 2]
  flow: dis
  depth: predicted
  depth_input: road      # learned depth x road depth factor of frame k, as the pipeline feeds L-VO
  val_fraction: 0.1
  # the covariance is calibrated on 10 whole worlds of their own (per sequence, two windows of
  # its trajectory halfway between the training windows, seeds 40 and 41), not on the
  # validation tail of the training worlds
  calib_windows: 2
  calib_seed: 40
# depth noise from hybrid-vo eval depth-noise (learned depth against ground truth, after the
# road factor): synthetic training worlds 00 / 08 frame log-scale spread 0.047 / 0.026, frame
# to frame 0.013 / 0.011, smooth shape error 0.22 / 0.24; real KITTI 00 (velodyne, 10 frames)
# 0.018, 0.022, 0.46. The cached synthetic inputs carry their own ~0.23 shape error; the
# shared field (0.3) brings it to ~0.38 of the real 0.46 (part of that is velodyne edges).
aug:
  flow_noise_px: 0.1
  depth_scale_noise: 0.05
  depth_common_field: 0.3
  depth_pixel_noise: 0.05
  depth_frame_scale_noise: 0.02
  scene_scale: 0.3
