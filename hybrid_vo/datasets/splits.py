"""The sequence splits, defined once: the paper's KITTI protocol (train 00, 02, 08, 09; test
03-07 and 10) and the synthetic training worlds the fusion settings were chosen on. The same
ids name the synthetic worlds, so the test split's worlds are never trained or tuned on."""
from __future__ import annotations

from hybrid_vo.errors import InputError

PAPER_TRAIN = ("00", "02", "08", "09")
PAPER_TEST = ("03", "04", "05", "06", "07", "10")
FULL_TRAIN = tuple(f"{i:02d}" for i in range(11))          # KITTI odometry 00-10 (with poses)
# synthetic worlds `hybrid-vo tune fusion` chose the fusion's variance multipliers on
FUSION_TUNING = ("00", "01", "02", "08", "09", "11", "12", "13")
# the world seed covariances and fusion settings are chosen on: with seed 0 the training
# sequences' worlds include one the depth network was trained on (00; it trained on 00, 01,
# 02, 08, 09, 11, 12, 13 with seeds 0-7 in that order, the first 160 frames); seed 50 makes
# worlds that no shipped network saw (L-VO: seeds 0-5 and 20-23, its calibration windows
# 40-41), as the test split's are to all of them. The PnP stream's covariance calibrated on
# 00 and 02 needs multipliers 1.25 / 2.78 there against 1.07 / 2.03 with seed 0.
TUNING_SEED = 50


def refuse_test_split(seqs, what: str = "tuning") -> None:
    """InputError when any of ``seqs`` belongs to the paper's test split (which reports the
    results and so must never choose a setting or train a model)."""
    leaked = sorted(set(seqs) & set(PAPER_TEST))
    if leaked:
        raise InputError(f"{', '.join(leaked)} belong to the test split ({','.join(PAPER_TEST)}), "
                         f"which reports the results and must not be used for {what}")
