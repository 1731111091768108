# preset "accurate": the default's streams plus skip factors over 3 frames beside those over 2
# (longer baselines for the rotation), with DIS flow at its medium preset; for offline runs.
skip_strides: [2, 3]
flow:
  preset: medium
