# L-VO at scale (issue 17): the paper's regressor on ~20k+ pairs of 50 synthetic worlds.
#   hybrid-vo train lvo --config hybrid_vo/recipes/lvo_scale_320x96.yaml --variant 3d --out out/train_lvo_scale_3d
# Worlds: 6 windows x 420 frames of the real KITTI trajectories of 00, 01, 02, 08, 09 (seeds
# 0-5) and 4 worlds on the generator's own drive of each (seeds 20-23), 5 moving cars per 1000
# frames, stride-1 and stride-2 pairs; inputs as deployed (DIS flow, the shipped depth
# network, road-rescaled). The test split's worlds (03-07, 10) are never used.
epochs: 100
batch_size: 16
lr: 3.0e-4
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
