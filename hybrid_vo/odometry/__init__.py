"""The odometry core: config groups (:mod:`~hybrid_vo.odometry.config`), the per-pair step
(:mod:`~hybrid_vo.odometry.step`) and its results (:mod:`~hybrid_vo.odometry.results`). The
runner over them is :mod:`hybrid_vo.pipeline`; the fusion of the streams is
:mod:`hybrid_vo.fusion.streams`."""
