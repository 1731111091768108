"""``hybrid-vo reproduce``: train depth, flow and L-VO on a KITTI root's training sequences,
calibrate the streams' covariances on held-out frames and run ``compare`` on the test
sequences (:func:`reproduce`; stages and outputs: :mod:`hybrid_vo.reproduce.runner`)."""
from hybrid_vo.reproduce.plan import BUDGETS, Budget, Options
from hybrid_vo.reproduce.runner import STAGES, reproduce

__all__ = ["reproduce", "Options", "BUDGETS", "Budget", "STAGES"]
