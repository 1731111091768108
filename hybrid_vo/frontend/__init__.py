"""Learned front end: optical flow and monocular depth.

- :mod:`.flow`: ``FlowEstimator`` interface, ``DISFlow`` (OpenCV DIS, the default),
  ``LearnedFlow`` (:mod:`.flow_net`), ``forward_backward_mask``, ``make_flow_estimator``.
- :mod:`.depth`: ``DepthPredictor`` (metric depth, focal-normalised network output),
  ``load_depth_predictor`` (shipped weights by default); network in :mod:`.depth_net`.
- :mod:`.stereo`: ``sgbm_depth`` (OpenCV SGBM reference / teacher).
- :mod:`.losses`: photometric, smoothness, stereo, reprojection and flow losses.
- :mod:`.depth_train`, :mod:`.flow_train`: training recipes (``hybrid-vo train depth|flow``).
Heavy modules are imported by their users; importing this package is cheap.
"""
