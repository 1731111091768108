"""What ``hybrid-vo reproduce`` is asked for (:class:`Options`) and what a KITTI root allows:
per sequence the camera, the frames present, stereo, poses; the split of each training sequence
into frames that fit the networks and a held-out tail that calibrates the streams' covariances;
and the budgets (how long each stage may train)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hybrid_vo.datasets.kitti import KittiOdometry
from hybrid_vo.errors import InputError

DEFAULT_METHODS = ("baseline", "pnp", "lvo", "fused")


@dataclass
class Options:
    """What ``hybrid-vo reproduce`` was asked for (recorded in state.json: a resumed run must
    ask for the same)."""

    root: str
    train: list
    test: list
    camera: str = "2"
    budget: str = "smoke"
    init: str = "shipped"            # shipped (fine-tune) or scratch
    flow: str = "dis"                # dis or learned (fine-tuned)
    sgbm_teacher: bool = False
    synthetic: bool = False
    size: list = field(default_factory=lambda: [320, 96])
    methods: list = field(default_factory=lambda: list(DEFAULT_METHODS))
    recipe: dict = field(default_factory=dict)   # per-stage config overrides


@dataclass
class Budget:
    """Training schedule of one budget. Steps: epochs over the data, capped by max_steps and
    time_min (0 = no cap). test_frames: frames run per test sequence (0 = all present)."""

    name: str
    depth_epochs: int
    depth_batch: int
    depth_max_steps: int
    depth_time_min: float
    flow_epochs: int
    flow_batch: int
    flow_max_steps: int
    flow_time_min: float
    lvo_epochs: int
    lvo_batch: int
    lvo_max_steps: int
    lvo_time_min: float
    test_frames: int
    calib_fraction: float = 0.2


BUDGETS = {
    # minutes on a few clips (CI runs it on a tiny layout)
    "smoke": Budget("smoke", depth_epochs=1, depth_batch=2, depth_max_steps=4, depth_time_min=0,
                    flow_epochs=1, flow_batch=2, flow_max_steps=4, flow_time_min=0,
                    lvo_epochs=1, lvo_batch=4, lvo_max_steps=4, lvo_time_min=0, test_frames=20,
                    calib_fraction=0.3),
    # a 2-core machine overnight (~8 h): epochs capped by wall time per stage
    "cpu": Budget("cpu", depth_epochs=20, depth_batch=4, depth_max_steps=0, depth_time_min=180,
                  flow_epochs=5, flow_batch=4, flow_max_steps=0, flow_time_min=60,
                  lvo_epochs=100, lvo_batch=32, lvo_max_steps=0, lvo_time_min=180, test_frames=0),
    # the paper's schedule (L-VO: 100 epochs, batch 100, lr 1e-4 x 0.95 per epoch) for a GPU;
    # depth as Godard et al. (50 epochs, batch 8)
    "paper": Budget("paper", depth_epochs=50, depth_batch=8, depth_max_steps=0, depth_time_min=0,
                    flow_epochs=20, flow_batch=8, flow_max_steps=0, flow_time_min=0,
                    lvo_epochs=100, lvo_batch=100, lvo_max_steps=0, lvo_time_min=0, test_frames=0),
}


@dataclass
class SeqInfo:
    """One sequence of the root as it will be used: ``camera``, source frames ``a..b-1``,
    ``stereo`` (its right camera has the same frames), ``poses`` (ground truth present)."""

    seq: str
    camera: int
    a: int
    b: int
    stereo: bool
    poses: bool
    notes: list = field(default_factory=list)

    @property
    def n(self) -> int:
        return self.b - self.a

    def entry(self, a: int | None = None, b: int | None = None) -> str:
        """A training-config entry "SEQ/CAMERA/A:B" (see hybrid_vo.frontend.depth_train)."""
        return f"{self.seq}/{self.camera}/{self.a if a is None else a}:{self.b if b is None else b}"


def _frames(folder: Path) -> list[int]:
    return sorted(int(p.stem) for p in folder.glob("*.png") if p.stem.isdigit())


def _longest_run(ids: list[int]) -> tuple[int, int]:
    """(a, b) of the longest run of consecutive frame ids a..b-1."""
    best, start = (ids[0], ids[0] + 1), ids[0]
    for prev, cur in zip(ids, ids[1:] + [None]):
        if cur != prev + 1:
            if prev + 1 - start > best[1] - best[0]:
                best = (start, prev + 1)
            start = cur if cur is not None else start
    return best


def survey(root: Path, seq: str, camera: int | str) -> SeqInfo:
    """The camera and frames of ``seq`` under ``root``: ``camera`` "auto" takes the camera
    with the most frames (colour 2 on a tie); a clip is its longest run of consecutive frames.
    InputError when the sequence or the camera is missing."""
    d = root / "sequences" / seq
    if not d.is_dir():
        have = sorted(p.name for p in (root / "sequences").glob("*") if p.is_dir()) \
            if (root / "sequences").is_dir() else []
        raise InputError(f"sequence {seq} not found (sequences here: {', '.join(have) or 'none'})", d)
    counts = {c: len(_frames(d / f"image_{c}")) for c in (0, 1, 2, 3)}
    if camera == "auto":
        cam = max((2, 0, 3, 1), key=lambda c: counts[c])
        if counts[cam] == 0:
            raise InputError(f"sequence {seq}: no images in image_0..image_3", d)
    else:
        cam = int(camera)
        if counts.get(cam, 0) == 0:
            others = [f"{c} ({n} frames)" for c, n in counts.items() if n]
            raise InputError(f"sequence {seq} has no camera {cam} images (cameras here: "
                             f"{', '.join(others) or 'none'}; try --camera auto)", d / f"image_{cam}")
    ids = _frames(d / f"image_{cam}")
    a, b = _longest_run(ids)
    notes = []
    if (a, b) != (ids[0], ids[-1] + 1):
        notes.append(f"{seq}: camera {cam} frames are not consecutive; using frames {a}-{b - 1}")
    s = KittiOdometry(root, seq, camera=cam, frames=(a, b), size=None)
    return SeqInfo(seq, cam, a, b, stereo=s.stereo is not None, poses=s.poses is not None, notes=notes)


def split_calibration(info: SeqInfo, fraction: float) -> tuple[tuple[int, int], tuple[int, int] | None]:
    """(fit frames, calibration frames or None): the last ``fraction`` of the frames (at least
    3, i.e. 2 pairs) are held out of all fitting and calibrate the covariances; sequences of
    fewer than 6 frames are all fitted on."""
    if fraction <= 0 or info.n < 6:
        return (info.a, info.b), None
    k = max(3, int(round(fraction * info.n)))
    cut = info.b - k
    return (info.a, cut), (cut, info.b)
