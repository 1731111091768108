# A second stage after depth_kitti_320x96.yaml, measured and NOT shipped (docs/decisions.md,
# "A second depth stage"): the stage-1 recipe continued from its last checkpoint
# (--set init_weights=RUN/last.pt) for 4 more cosine epochs at half the learning rate, with
# eight more 100-frame worlds along the training trajectories (seed 103, other stretches of
# 00/02/08/09). Held out as in stage 1: KITTI 00, every world of seeds 2000+, the test
# trajectories 03-07, 10.
time_limit_min: 80
epochs: 4
lr_schedule: cosine
lr: 0.0002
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
  - '00:103:500:600'
  - '00:103:1600:1700'
  - '02:103:600:700'
  - '02:103:1800:1900'
  - '08:103:500:600'
  - '08:103:1500:1600'
  - '09:103:250:350'
  - '09:103:1200:1300'
  synth_val_trajectories:
  - '09:1001:200:320'
