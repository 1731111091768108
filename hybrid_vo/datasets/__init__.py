"""Data sources behind one factory (:func:`hybrid_vo.datasets.factory.open_sequence`)."""
from hybrid_vo.datasets.base import Sequence, StereoRig

__all__ = ["Sequence", "StereoRig"]
