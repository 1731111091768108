# FlowTrainConfig for the hard cases of issue 35 (not shipped; a start for a longer or GPU run):
# the shipped flow recipe's generated worlds (seeds 0-5) plus worlds along the real trajectories
# of the paper's training sequences 00, 02, 08, 09 (seed 100, four 100-frame clips each, 30 moving
# cars per 1000 frames: the depth recipe's worlds), each as pairs k -> k+1, k+2 and k+3 (exact
# flow composed over the skips: the large displacements DIS gets wrong), with the photometric
# loss on real KITTI pairs. Held out: the test worlds of 'hybrid-vo eval flow' (05/2000,
# 07/2001), every seed 2000+, the test trajectories 03-07 and 10, KITTI 00 and 09.
#   hybrid-vo train flow --recipe flow_traj_320x96 --out runs/flow_traj      (--resume goes on)
time_limit_min: 60
epochs: 40
threads: 2
batch_size: 4
w_photo: 0.1
synth_cache: runs/synth_cache
synth_moving_cars: 30
synth_strides: [1, 2, 3]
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
