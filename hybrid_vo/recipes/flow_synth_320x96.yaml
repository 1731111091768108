# FlowTrainConfig of the shipped learned flow hybrid_vo/weights/flow_synth_320x96.pt: exact
# flow of 6 synthetic worlds (seeds 0-5) + photometric loss on real KITTI pairs (01 grey,
# 02, 08 colour); validation EPE on synth_val (the default, world 03 seed 1001). Wall-time limited
# (24 minutes; --time-limit overrides it; --ship writes the weights file):
#   hybrid-vo train flow --recipe flow_synth_320x96 --out runs/flow_main --ship
time_limit_min: 24
epochs: 40
threads: 1
batch_size: 4
w_photo: 0.1
synth_cache: runs/synth_cache
