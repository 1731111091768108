"""hybrid-vo: learned monocular visual odometry (L-VO) fused with PnP/RANSAC, with dense mapping.

Heavy dependencies (torch, open3d, gtsam, cv2) are imported by the submodules that need
them, never here, so ``import hybrid_vo`` and ``hybrid-vo --help`` stay instant.
"""
from hybrid_vo.errors import InputError

__version__ = "0.1.0"
__all__ = ["InputError", "__version__"]
