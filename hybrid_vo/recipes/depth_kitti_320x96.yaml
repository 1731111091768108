# DepthTrainConfig of the shipped depth weights hybrid_vo/weights/depth_kitti_320x96.pt:
# all four modes (stereo self-supervision on KITTI odometry 01/02/08 + raw drive 0001, SGBM
# teacher, synthetic exact depth, monocular video with gt poses), validation on 09, KITTI 00
# held out for `hybrid-vo eval depth`. Wall-time limited: tools/train_depth.sh sets
# time_limit_min (30 for the shipped run) and data.synth_cache on top.
#   hybrid-vo train depth --config hybrid_vo/recipes/depth_kitti_320x96.yaml --out runs/depth_main
time_limit_min: 30
epochs: 100
threads: 2
batch_size: 3
crop_width: 192
w_stereo: 1.0
w_sgbm: 1.0
w_synth: 1.0
w_mono: 0.5
data:
  synth_cache: runs/synth_cache
