# preset "fast": PnP and the road stream fused, for real time on a small CPU. Drops the L-VO
# network (its inference is the largest stage beside depth), the stride-2 skip factors (a
# second flow pair and PnP per frame) and the patch-warp polish of PnP's flow targets.
skip_strides: []
pnp:
  klt_warp: false
lvo:
  enabled: false
fusion:
  streams: [pnp, road]
