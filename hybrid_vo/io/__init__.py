"""Files other tools read and where files live, knowing nothing of datasets or the pipeline:
KITTI / TUM pose files (:mod:`~hybrid_vo.io.poses`), KITTI depth PNGs and flow files
(:mod:`~hybrid_vo.io.depth_flow`), atomic writes (:mod:`~hybrid_vo.io.atomic`) and the data and
cache folders (:mod:`~hybrid_vo.io.paths`)."""
