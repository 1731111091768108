"""Test-time adaptation of the depth network (hybrid_vo.frontend.depth_adapt)."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from hybrid_vo.datasets.factory import open_synthetic_sequence
from hybrid_vo.frontend import depth_adapt as da
from hybrid_vo.frontend import depth_adapt_run as dar
from hybrid_vo.frontend.depth import DEFAULT_WEIGHTS, load_depth_net
from hybrid_vo.frontend.depth_net import DepthNet
from hybrid_vo.frontend.losses import monocular_pose_loss
from hybrid_vo.road import DATASET_DEFAULTS, RoadConfig, normal_from_pitch, road_region
from hybrid_vo.geometry.se3 import invert

# the generated world the default-accuracy test renders too (its cache is shared)
WORLD, FRAMES = "07", (40, 60)


@pytest.fixture(scope="module")
def world():
    return open_synthetic_sequence(WORLD, frames=FRAMES, size=(320, 96), reason=None, progress=False)


def _images(seq, n=None) -> torch.Tensor:
    n = len(seq) if n is None else n
    return torch.from_numpy(np.stack([np.asarray(seq.image(i)) for i in range(n)]).transpose(0, 3, 1, 2)
                            .copy()).float() / 255.0


def _true_motions(seq, n, scale=1.0):
    P = seq.poses
    out = []
    for k in range(n - 1):
        m = da.motion_from_T_rel(invert(P[k]) @ P[k + 1])
        out.append(da.PairMotion(m.R, m.t_unit, m.length * scale))
    return out


def _road(seq):
    h, pitch = DATASET_DEFAULTS["synthetic"]
    normal = normal_from_pitch(pitch)
    fit = dataclasses.replace(RoadConfig(), camera_height_m=h, pitch_rad=pitch)
    return road_region(seq.intrinsics, fit, normal).mask, normal, h


def test_photometric_loss_of_a_synthetic_pair_is_lowest_at_the_exact_depth(world):
    imgs = _images(world, 3)
    mot = _true_motions(world, 3)
    R = torch.tensor(np.stack([m.R for m in mot]), dtype=torch.float32)
    t = torch.tensor(np.stack([m.t_unit for m in mot]), dtype=torch.float32)
    log_len = torch.tensor([np.log(m.length) for m in mot], dtype=torch.float32)
    k = torch.tensor([1])
    T_next, T_prev = da.source_transforms(R, t, log_len, k)
    gt = torch.from_numpy(np.asarray(world.depth(1), np.float32))[None, None]
    gt = torch.where(gt > 0, gt, torch.full_like(gt, 200.0))      # sky: far
    K = torch.tensor(world.intrinsics.K, dtype=torch.float32)[None]

    def loss(depth, transforms=(T_next, T_prev)):
        return float(monocular_pose_loss(imgs[1:2], [imgs[2:3], imgs[0:1]], depth, K, list(transforms),
                                         generator=torch.Generator().manual_seed(0)))

    exact = loss(gt)
    for f in (0.8, 0.9, 1.12, 1.25):
        assert exact < loss(gt * f), f
    # the transforms' convention matters: the sources swapped read worse
    assert exact < 0.9 * loss(gt, (T_prev, T_next))


def test_road_height_is_exact_on_a_road_plane_free_in_pitch_and_refuses_a_wall():
    from hybrid_vo.geometry.camera import Intrinsics

    intr = Intrinsics(240.0, 240.0, 160.0, 48.0, 320, 96)
    rays = da.pixel_rays(intr.K, 96, 320)
    prior = normal_from_pitch(-0.03)
    mask = torch.zeros(96, 320, dtype=torch.bool)
    mask[60:, 60:260] = True
    for pitch, h in ((-0.03, 1.65), (-0.06, 1.65), (0.0, 1.40)):   # 0.03 rad (1.7 deg) off the prior too
        n = torch.tensor(normal_from_pitch(pitch), dtype=torch.float32)
        depth = (h / (rays @ n)).clamp(min=0)[None, None]          # the plane n . X = h
        got = da.road_height(depth, rays, mask, prior)
        assert abs(float(got[0]) - h) < 1e-3 * h
        assert abs(float(da.road_height(1.3 * depth, rays, mask, prior)[0]) - 1.3 * h) < 1e-3 * h
    wall = torch.full((1, 1, 96, 320), 5.0)                        # a truck 5 m ahead: no road plane
    assert torch.isnan(da.road_height(wall, rays, mask, prior)).all()
    sparse = torch.zeros(96, 320, dtype=torch.bool)
    sparse[90, 100:140] = True                                     # 40 pixels: too few
    assert torch.isnan(da.road_height(depth, rays, sparse, prior)).all()


def _adapted_scale(seq, scale: float, steps: int) -> tuple[float, float, da.AdaptReport]:
    """(median predicted / true depth before, after, report) of the shipped network whose depth
    (and the lengths it is given) reads ``scale`` times the truth, adapted on ``seq``."""
    n = len(seq)
    net, _ = load_depth_net(DEFAULT_WEIGHTS)
    net = net.float()
    net.f0 = net.f0 / scale
    imgs = _images(seq)
    mask, normal, h = _road(seq)

    def median_ratio():
        with torch.no_grad():
            out = []
            for i in range(0, n, 3):
                d = (seq.intrinsics.fx / net.f0 / net(imgs[i:i + 1])[0][:, :1])[0, 0].numpy()
                gt = seq.depth(i)
                ok = (gt > 0) & (gt < 80)
                out.append(np.median(d[ok] / gt[ok]))
        return float(np.median(out))

    before = median_ratio()
    cfg = da.DepthAdaptConfig(enabled=True, steps=steps)
    rep = da.adapt_depth_net(net, imgs, seq.intrinsics.K, _true_motions(seq, n, scale), mask, normal, h, cfg)
    return before, median_ratio(), rep


def test_the_camera_height_anchor_brings_a_depth_scaled_by_1_3_back(world):
    before, after, rep = _adapted_scale(world, 1.3, 40)
    before1, after1, _ = _adapted_scale(world, 1.0, 40)
    assert before > 1.2 and rep.height_ratio_before > 1.2
    assert abs(rep.height_ratio_after - 1.0) < 0.03
    assert abs(after / after1 - 1.0) < 0.03      # whatever scale it starts from
    assert abs(after - 1.0) < 0.05               # and near the truth (the net's shape: 5 % off before)
    assert abs(np.nanmedian(rep.lengths) / np.nanmedian([m.length for m in _true_motions(world, len(world))])
               - after) < 0.05                   # the lengths follow the depth's scale


def _tiny_problem(seq, n=6):
    torch.manual_seed(0)
    net = DepthNet(enc=(8, 8, 16, 16, 16), dec=(8, 8, 8, 16, 16)).eval()
    imgs = torch.nn.functional.interpolate(_images(seq, n), size=(32, 96), mode="area")
    K = seq.intrinsics.scaled(96, 32).K
    mask = torch.zeros(32, 96, dtype=torch.bool)
    mask[22:, 20:76] = True
    return net, imgs, K, _true_motions(seq, n), mask.numpy(), normal_from_pitch(0.0), 1.65


def test_an_interrupted_adaptation_resumes_to_the_uninterrupted_result(world, tmp_path, monkeypatch):
    cfg = da.DepthAdaptConfig(enabled=True, steps=6, batch=2, checkpoint_every=2, seed=3)
    net, imgs, K, mot, mask, normal, h = _tiny_problem(world)
    whole = da.adapt_depth_net(net, imgs, K, mot, mask, normal, h, cfg, tmp_path / "a.pt", "t")

    net_b, *_ = _tiny_problem(world)
    real_loss, calls = da.adaptation_loss, {"n": 0}

    def failing_loss(*a, **kw):
        calls["n"] += 1
        if calls["n"] == 5:
            raise KeyboardInterrupt
        return real_loss(*a, **kw)

    monkeypatch.setattr(da, "adaptation_loss", failing_loss)
    with pytest.raises(KeyboardInterrupt):
        da.adapt_depth_net(net_b, imgs, K, mot, mask, normal, h, cfg, tmp_path / "b.pt", "t")
    monkeypatch.setattr(da, "adaptation_loss", real_loss)
    net_b, *_ = _tiny_problem(world)   # a fresh process: the network as loaded, the state on disk
    resumed = da.adapt_depth_net(net_b, imgs, K, mot, mask, normal, h, cfg, tmp_path / "b.pt", "t")
    assert resumed.resumed_at == 4
    for (name, a), b in zip(net.state_dict().items(), net_b.state_dict().values()):
        assert torch.equal(a, b), name
    assert net.f0 == net_b.f0 and resumed.lengths == whole.lengths and resumed.loss_last == whole.loss_last
    # a state of another run (tag) is not resumed
    net_c, *_ = _tiny_problem(world)
    assert da.adapt_depth_net(net_c, imgs, K, mot, mask, normal, h, cfg, tmp_path / "b.pt", "other").resumed_at == 0


class _LeftImagesOnly:
    """A sequence that lets adaptation read its left images and calibration (the intrinsics and
    the rig's pitch over the road), nothing else."""

    ALLOWED = {"name", "camera", "source", "size", "frame_ids", "intrinsics", "rig_pitch_rad", "image"}

    def __init__(self, seq):
        self._seq = seq

    def __len__(self):
        return len(self._seq)

    def __getattr__(self, name):
        if name not in self.ALLOWED:
            raise AssertionError(f"adaptation read seq.{name}")
        return getattr(self._seq, name)


def test_adapt_for_sequence_reads_only_left_images_and_writes_reusable_weights(world, tmp_path):
    from hybrid_vo.odometry.config import PipelineConfig

    cfg = PipelineConfig()
    cfg = dataclasses.replace(cfg, depth=dataclasses.replace(
        cfg.depth, adapt=da.DepthAdaptConfig(enabled=True, steps=3, batch=2)))
    cfg = dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, progress=False))
    seq = _LeftImagesOnly(world)
    notes: list = []
    adapted = dar.adapt_for_sequence(seq, cfg, tmp_path, notes)
    w = adapted.weights
    assert adapted.blocks == ((0, w),)
    rep = json.loads((tmp_path / "depth_adapt" / "report.json").read_text())
    assert w == tmp_path / "depth_adapt" / "weights.pt" and rep["steps"] == 3
    assert rep["pairs_with_motion"] >= len(world) - 3 and notes and "adapted" in notes[0]
    net, ck = load_depth_net(w)
    assert ck["extra"]["adapted"]["sequence"] == world.name
    assert net.f0 == pytest.approx(load_depth_net(DEFAULT_WEIGHTS)[0].f0 / rep["scale"])
    mtime = w.stat().st_mtime_ns
    assert dar.adapt_for_sequence(seq, cfg, tmp_path).weights == w and w.stat().st_mtime_ns == mtime   # reused

    # the pipeline's step: PnP and the road read the adapted network, L-VO the one it trained on
    from hybrid_vo.frontend.depth_source import DepthSource
    from hybrid_vo.odometry.step import Frame, OdometryStep

    def lvo_input(lvo_depth: str):
        c = dataclasses.replace(cfg, lvo=dataclasses.replace(cfg.lvo, depth=lvo_depth))
        step = OdometryStep(world, c, notes=[], adapted_depth=str(w))
        frames = [Frame(i, world.image(i), *step.depth.with_confidence(i, world.image(i))) for i in (0, 1)]
        return frames[0].depth, step.lvo_depths(*frames)[0]

    unadapted = DepthSource.from_config(world, cfg.depth)(0, world.image(0))
    adapted_depth, lvo_depth = lvo_input("unadapted")
    assert np.array_equal(lvo_depth, unadapted) and not np.allclose(adapted_depth, unadapted, rtol=1e-3)
    assert np.array_equal(lvo_input("adapted")[1], adapted_depth)


def test_online_blocks_never_look_further_than_the_window():
    assert dar.online_blocks(10, 0) == [(0, 10, 0)] and dar.online_blocks(10, 10) == [(0, 10, 0)]
    blocks = dar.online_blocks(10, 4)
    assert blocks == [(0, 4, 0), (4, 8, 0), (8, 10, 4)]
    for first, end, lo in blocks:       # frame k's weights trained on frames lo..end only
        assert all(end <= k + 4 for k in range(first, end)) and first - lo <= 4


def test_online_adaptation_is_causal_and_feeds_each_block_its_weights(tmp_path):
    """Blocks of 4 frames: the weights of frames 0-7 are bit-identical whether or not the
    sequence goes on past frame 8 (they never saw a later frame); the step's depth of a frame
    comes from its block's weights."""
    from hybrid_vo.frontend.depth_source import DepthSource
    from hybrid_vo.odometry.config import PipelineConfig
    from hybrid_vo.odometry.step import OdometryStep

    cfg = PipelineConfig()
    cfg = dataclasses.replace(cfg, depth=dataclasses.replace(
        cfg.depth, adapt=da.DepthAdaptConfig(enabled=True, steps=2, batch=2, window=4)),
        run=dataclasses.replace(cfg.run, progress=False))
    short, long = (open_synthetic_sequence(WORLD, frames=(40, 40 + n), size=(320, 96), reason=None,
                                           progress=False) for n in (11, 15))
    a = dar.adapt_for_sequence(short, cfg, tmp_path / "a")
    b = dar.adapt_for_sequence(long, cfg, tmp_path / "b")
    assert [f for f, _ in a.blocks] == [0, 4, 8] and [f for f, _ in b.blocks] == [0, 4, 8, 12]
    def same(wa, wb) -> bool:
        na, nb = load_depth_net(wa)[0], load_depth_net(wb)[0]
        sa, sb = na.state_dict(), nb.state_dict()
        return na.f0 == nb.f0 and all(torch.equal(sa[k], sb[k]) for k in sa)

    assert all(same(wa, wb) for (_, wa), (_, wb) in zip(a.blocks[:2], b.blocks[:2]))
    assert not same(a.blocks[2][1], b.blocks[2][1])       # block 2 of b saw frame 12
    assert not same(a.blocks[0][1], a.blocks[1][1]) and same(a.weights, a.blocks[-1][1])
    rep = json.loads((tmp_path / "a" / "depth_adapt" / "report.json").read_text())
    assert [blk["trained_on"] for blk in rep["blocks"]] == [[0, 4], [0, 8], [4, 10]]

    step = OdometryStep(short, cfg, streams=("pnp",), notes=[], adapted_depth=a.blocks)
    for i, blk in ((3, 0), (4, 1), (9, 2)):
        want = DepthSource.from_config(short, dataclasses.replace(cfg.depth, weights=str(a.blocks[blk][1])))
        np.testing.assert_array_equal(step.depth(i, short.image(i)), want(i, short.image(i)))
    assert not np.array_equal(step.depth(4, short.image(4)),
                              DepthSource.from_config(short, dataclasses.replace(
                                  cfg.depth, weights=str(a.blocks[0][1])))(4, short.image(4)))


def test_an_interrupted_online_adaptation_resumes_to_the_uninterrupted_weights(tmp_path, monkeypatch):
    from hybrid_vo.odometry.config import PipelineConfig

    cfg = PipelineConfig()
    cfg = dataclasses.replace(cfg, depth=dataclasses.replace(
        cfg.depth, adapt=da.DepthAdaptConfig(enabled=True, steps=2, batch=2, window=4, checkpoint_every=1)),
        run=dataclasses.replace(cfg.run, progress=False))
    seq = open_synthetic_sequence(WORLD, frames=(40, 49), size=(320, 96), reason=None, progress=False)
    whole = dar.adapt_for_sequence(seq, cfg, tmp_path / "whole")

    real_loss, calls = da.adaptation_loss, []

    def dying_loss(*args, **kwargs):
        calls.append(1)
        if len(calls) == 4:                 # block 1's second step
            raise KeyboardInterrupt
        return real_loss(*args, **kwargs)

    monkeypatch.setattr(da, "adaptation_loss", dying_loss)
    with pytest.raises(KeyboardInterrupt):
        dar.adapt_for_sequence(seq, cfg, tmp_path / "cut")
    monkeypatch.setattr(da, "adaptation_loss", real_loss)
    resumed = dar.adapt_for_sequence(seq, cfg, tmp_path / "cut")
    rep = json.loads((tmp_path / "cut" / "depth_adapt" / "report.json").read_text())
    assert [b["resumed_at"] for b in rep["blocks"]] == [0, 1, 0]
    for (_, wa), (_, wb) in zip(whole.blocks, resumed.blocks):
        sa, sb = load_depth_net(wa)[0].state_dict(), load_depth_net(wb)[0].state_dict()
        assert all(torch.equal(sa[k], sb[k]) for k in sa)
