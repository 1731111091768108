"""The road as a metric scale cue: the camera's height over the road plane.

Per frame pair the caller gives road points of frame k in some unknown unit (the learned depth,
or two views with |t| = 1) or the two images themselves; the road plane's height h in that unit
makes it metric::

    scale = camera_height_m / h

- Depth input (:func:`~hybrid_vo.road.region.points_from_depth`, then a
  :class:`~hybrid_vo.road.tracking.RoadTracker`): ``scale`` is the factor by which to multiply
  the learned depth of frame k.
- The two images (:func:`~hybrid_vo.road.homography.fit_road_homography`: a photometric sweep
  and Gauss-Newton of the road's homography along a given normal): ``scale`` is the metric
  length of the pair's translation, independent of the learned depth's scale.

Modules, in the order a pair goes through them: :mod:`~hybrid_vo.road.config` (settings and
each data source's camera), :mod:`~hybrid_vo.road.normal` (the normal and its angles),
:mod:`~hybrid_vo.road.region` (where the road is), :mod:`~hybrid_vo.road.plane` (the plane
through 3D points), :mod:`~hybrid_vo.road.homography` (the plane from the images),
:mod:`~hybrid_vo.road.tracking` (the normal and height over the pairs),
:mod:`~hybrid_vo.road.stream` (both cues of a sequence, :class:`RoadStream`) and
:mod:`~hybrid_vo.road.measurement` (the road stream's relative pose and covariance for the
pose graph). Pure maths (numpy and OpenCV): no files, no plots. How it behaves and what it
measures: docs/road.md.
"""
from hybrid_vo.road.config import DATASET_DEFAULTS, RoadConfig, RoadStreamConfig, road_camera
from hybrid_vo.road.homography import fit_road_homography, plane_homography
from hybrid_vo.road.measurement import RoadMeasurement, length_covariance, length_nees, road_measurement
from hybrid_vo.road.normal import angle_deg, normal_from_pitch, pitch_of, tangent_basis, tilt_of
from hybrid_vo.road.plane import RoadPlane, fit_road_plane, height_mode, robust_height
from hybrid_vo.road.region import (RoadRegion, dense_road_matches, points_from_depth, points_from_two_view,
                                   road_region, select_road_points)
from hybrid_vo.road.stream import RoadStream, essential_motion, make_road_stream, road_depth_factors
from hybrid_vo.road.tracking import RoadNormalFilter, RoadScale, RoadTracker, two_view_tracker

__all__ = ["DATASET_DEFAULTS", "RoadConfig", "RoadStreamConfig", "road_camera",
           "fit_road_homography", "plane_homography",
           "RoadMeasurement", "length_covariance", "length_nees", "road_measurement",
           "angle_deg", "normal_from_pitch", "pitch_of", "tangent_basis", "tilt_of",
           "RoadPlane", "fit_road_plane", "height_mode", "robust_height",
           "RoadRegion", "dense_road_matches", "points_from_depth", "points_from_two_view", "road_region",
           "select_road_points",
           "RoadStream", "essential_motion", "make_road_stream", "road_depth_factors",
           "RoadNormalFilter", "RoadScale", "RoadTracker", "two_view_tracker"]
