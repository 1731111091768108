# DepthTrainConfig of the shipped depth weights hybrid_vo/weights/depth_kitti_320x96.pt
# (the recipe's wall limit: 80 minutes; --ship writes the weights file):
#   hybrid-vo train depth --recipe depth_kitti_320x96 --out runs/depth_v5 --ship
# Network: a ResNet-style encoder (half the widths of ResNet-18) with the skip decoder and a
# confidence channel. Data: the four modes of hybrid_vo/frontend/depth_train.py; synthetic exact
# depth on the generated drives of data.synth_seqs (seeds 0-7) and on worlds along the real
# trajectories of the paper's training sequences 00, 02, 08, 09 (seeds 100-102, four 100-frame
# clips each, moving cars); KITTI stereo 01/02/08 and the raw drive; validation on KITTI 09
# (against SGBM), generated world 00/seed 1000 and the 09 trajectory world of seed 1001.
# Held out: KITTI 00, every world of seeds 2000+ and the test trajectories 03-07, 10.
time_limit_min: 80
epochs: 6
lr_schedule: cosine
lr: 0.0004
threads: 2
batch_size: 4
crop_width: 192
w_stereo: 1.0
w_sgbm: 1.0
w_synth: 1.0
w_mono: 0.5
w_conf: 0.1
ckpt_every_steps: 250
net:
  encoder: resnet
  enc: [32, 32, 64, 128, 256]
  dec: [16, 32, 64, 96, 128]
  conf: true
data:
  synth_cache: runs/synth_cache
  synth_moving_cars: 30
  synth_trajectories:
  - '00:100:0:100'
  - '00:100:1100:1200'
  - '00:100:2200:2300'
  - '00:100:3300:3400'
  - '02:100:0:100'
  - '02:100:1150:1250'
  - '02:100:2300:2400'
  - '02:100:3450:3550'
  - '08:100:0:100'
  - '08:100:1000:1100'
  - '08:100:2000:2100'
  - '08:100:3000:3100'
  - '09:100:0:100'
  - '09:100:500:600'
  - '09:100:1000:1100'
  - '09:100:1400:1500'
  - '00:101:0:100'
  - '00:101:1100:1200'
  - '00:101:2200:2300'
  - '00:101:3300:3400'
  - '02:101:0:100'
  - '02:101:1150:1250'
  - '02:101:2300:2400'
  - '02:101:3450:3550'
  - '08:101:0:100'
  - '08:101:1000:1100'
  - '08:101:2000:2100'
  - '08:101:3000:3100'
  - '09:101:0:100'
  - '09:101:500:600'
  - '09:101:1000:1100'
  - '09:101:1400:1500'
  - '00:102:0:100'
  - '00:102:1100:1200'
  - '00:102:2200:2300'
  - '00:102:3300:3400'
  - '02:102:0:100'
  - '02:102:1150:1250'
  - '02:102:2300:2400'
  - '02:102:3450:3550'
  - '08:102:0:100'
  - '08:102:1000:1100'
  - '08:102:2000:2100'
  - '08:102:3000:3100'
  - '09:102:0:100'
  - '09:102:500:600'
  - '09:102:1000:1100'
  - '09:102:1400:1500'
  synth_val_trajectories:
  - '09:1001:200:320'
