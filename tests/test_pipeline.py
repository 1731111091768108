"""The frame loop on a small analytic street world: accuracy, stationary frames, failures,
resume after interruption, iSAM2 vs batch, GNC fusion, and bad input."""
from __future__ import annotations

import json
import sys
import types

import numpy as np
import pytest

from hybrid_vo.errors import InputError
from hybrid_vo.eval.trajectory_metrics import per_frame_errors
from hybrid_vo.odometry.config import DepthConfig, LVOConfig, PipelineConfig
from hybrid_vo.odometry.results import StreamResults
from hybrid_vo.pipeline import run_pipeline
from test_pipeline_scene import StreetSequence


def _cfg(**depth) -> PipelineConfig:
    cfg = PipelineConfig(depth=DepthConfig(**({"source": "gt"} | depth)), lvo=LVOConfig(enabled=False))
    cfg.run.progress = False
    cfg.skip_strides = ()  # stride-2 factors have their own test; keep the rest fast
    return cfg


@pytest.fixture(scope="module")
def street():
    return StreetSequence(24, stop=(8, 12))


def test_pipeline_tracks_the_street_and_detects_the_stop(street):
    r = run_pipeline(street, _cfg())
    P = r.trajectories["fused"]
    assert P.shape == (24, 4, 4) and set(r.trajectories) == {"pnp", "road", "fused"}
    e = per_frame_errors(street.poses, P)
    assert e["scale_err_pct"] < 3.0 and e["rot_err_deg"] < 0.3 and e["drift_t_pct"] < 3.0
    st = r.streams.status["pnp"]
    assert all(st[k] == "stationary" for k in range(8, 11))
    assert st[3] == "ok" and st[20] == "ok"
    assert np.allclose(P[8, :3, 3], P[11, :3, 3], atol=5e-3)  # the stop stays put
    assert set(r.stage_ms) >= {"flow", "depth", "pnp", "fusion"} and r.fps["fused"] > 0
    assert r.marginals is not None and r.marginals.shape == (24, 6, 6)


def test_sgbm_depth_works_without_ground_truth(street):
    r = run_pipeline(street, _cfg(source="sgbm"))
    e = per_frame_errors(street.poses, r.trajectories["pnp"])
    assert e["scale_err_pct"] < 5.0 and e["drift_t_pct"] < 5.0


class _Interrupting(StreetSequence):
    def __init__(self, *a, stop_at=None, **kw):
        super().__init__(*a, **kw)
        self.stop_at = stop_at

    def image(self, i):
        if self.stop_at is not None and i == self.stop_at:
            raise KeyboardInterrupt
        return super().image(i)


def test_interrupted_run_resumes_and_matches(tmp_path, caplog):
    caplog.set_level("INFO", logger="hybrid_vo")
    cfg = _cfg()
    cfg.run.checkpoint_every = 5
    ref = run_pipeline(StreetSequence(20), cfg)
    seq = _Interrupting(20, stop_at=13)
    with pytest.raises(KeyboardInterrupt):
        run_pipeline(seq, cfg, out_dir=tmp_path)
    saved = np.load(tmp_path / "streams.npz")
    assert int(saved["done"]) == 12  # every finished pair, not only the last checkpoint's 10
    assert "interrupted with 12 of 19 pairs done" in caplog.text
    seq.stop_at = None
    res = run_pipeline(seq, cfg, out_dir=tmp_path)
    assert "resuming" in caplog.text
    np.testing.assert_allclose(res.trajectories["fused"], ref.trajectories["fused"], atol=1e-6)
    assert res.streams.done == 19
    # another front-end setting: the checkpoint is refused, not mixed
    cfg2 = _cfg()
    cfg2.pnp.ransac_px = 2.0
    with pytest.raises(InputError, match="another run"):
        run_pipeline(seq, cfg2, out_dir=tmp_path)


def test_isam2_matches_batch(street):
    cfg = _cfg()
    cfg.fusion.mode = "isam2"
    a = run_pipeline(street, cfg).trajectories["fused"]
    batch = _cfg()
    batch.fusion.robust = "huber"  # what isam2 runs (GNC is batch only)
    b = run_pipeline(street, batch).trajectories["fused"]
    np.testing.assert_allclose(a, b, atol=3e-3)  # iSAM2 relinearises lazily: mm-level


def test_gnc_fusion_runs_end_to_end(street):
    cfg = _cfg()
    cfg.fusion.robust = "gnc"
    r = run_pipeline(street, cfg)
    e = per_frame_errors(street.poses, r.trajectories["fused"])
    assert e["scale_err_pct"] < 3.0 and e["rot_err_deg"] < 0.3
    assert r.marginals is not None and np.all(np.isfinite(r.marginals))
    # online, the graph takes a Huber kernel instead, with a note in the log
    cfg.fusion.mode = "isam2"
    a = run_pipeline(street, cfg).trajectories["fused"]
    np.testing.assert_allclose(a, r.trajectories["fused"], atol=3e-3)


class _HoleInDepth(StreetSequence):
    def depth(self, i):
        d = super().depth(i)
        return np.zeros_like(d) if i == 5 else d


def test_failed_pair_falls_back_explicitly():
    r = run_pipeline(_HoleInDepth(12), _cfg())
    assert not r.streams.ok["pnp"][5] and r.streams.status["pnp"][5] == "too_few_points"
    assert r.fused_fallbacks == 1 and any("constant-velocity" in n for n in r.notes)
    P = r.trajectories["fused"]
    assert np.all(np.isfinite(P))
    e = per_frame_errors(StreetSequence(12).poses, P)
    assert e["drift_t_pct"] < 5.0  # constant velocity bridges one pair


def test_missing_learned_depth_falls_back_to_sgbm_or_errors(monkeypatch, street):
    fake = types.ModuleType("hybrid_vo.frontend.depth")

    def load_depth_predictor(path=None, **options):   # backend=..., as the pipeline calls it
        raise InputError("shipped depth weights not found", "weights/depth.pt")

    fake.load_depth_predictor = load_depth_predictor
    monkeypatch.setitem(sys.modules, "hybrid_vo.frontend.depth", fake)
    r = run_pipeline(StreetSequence(4), _cfg(source="learned"))
    assert r.depth_source == "sgbm" and any("SGBM" in n for n in r.notes)
    with pytest.raises(InputError, match="no right images|SGBM"):
        run_pipeline(StreetSequence(4), _cfg(source="learned", fallback="none"))


class _Broken(StreetSequence):
    def __init__(self, *a, black=None, dup=None, **kw):
        super().__init__(*a, **kw)
        self.black, self.dup = black, dup

    def image(self, i):
        if i == self.black:
            return np.zeros_like(super().image(0))
        if self.dup is not None and i == self.dup:
            return super().image(i - 1)
        return super().image(i)


@pytest.mark.parametrize("kind,match", [("one", "at least 2"), ("black", "blank"),
                                        ("intr", "intrinsics")])
def test_bad_input_is_refused(kind, match):
    if kind == "one":
        seq = StreetSequence(1)
    elif kind == "black":
        seq = _Broken(6, black=3)
    else:
        seq = StreetSequence(4)
        from dataclasses import replace

        seq.intrinsics = replace(seq.intrinsics, cx=600.0)  # full-resolution calib on 320 px
    with pytest.raises(InputError, match=match):
        run_pipeline(seq, _cfg())


def test_synthetic_standstill_duplicates_are_accepted():
    seq = StreetSequence(8, stop=(3, 5))  # renders bit-identical frames while standing
    assert np.array_equal(seq.image(3), seq.image(4))
    r = run_pipeline(seq, _cfg())
    assert r.streams.status["pnp"][3] == "stationary"


@pytest.mark.parametrize("parallel", [False, True])
def test_a_duplicated_frame_is_a_standstill_with_a_note(parallel, caplog):
    """A frame a dataset repeated (real source, the truth moves) is no error: the pair is a
    standstill (identity, tight covariance), said once on stderr, and the scale of the pairs
    around it is not blown up."""
    caplog.set_level("INFO", logger="hybrid_vo")
    cfg = _cfg()
    cfg.run.parallel = parallel
    seq = _Broken(8, dup=4, source="kitti")
    r = run_pipeline(seq, cfg)
    assert "frame 4 is a duplicate of frame 3" in caplog.text
    assert any("duplicate" in n for n in r.notes)
    st = r.streams
    assert st.status["pnp"][3] == "stationary" and st.ok["pnp"][3]
    np.testing.assert_allclose(st.T["pnp"][3], np.eye(4), atol=1e-12)
    assert np.sqrt(st.cov["pnp"][3][5, 5]) < 0.05  # tight: a standstill, not a missing pair
    gt_step = np.linalg.norm(np.diff(StreetSequence(8).poses[:, :3, 3], axis=0), axis=1)
    est_step = np.linalg.norm(np.diff(r.trajectories["fused"][:, :3, 3], axis=0), axis=1)
    for k in (2, 5, 6):  # the pairs around the repeat keep their scale
        assert abs(est_step[k] / gt_step[k] - 1) < 0.1


def test_skip_factors_enter_the_graph(street):
    cfg = _cfg()
    cfg.skip_strides = (2,)
    r = run_pipeline(street, cfg)
    ok2 = r.streams.ok["pnp_s2"]
    assert ok2[:20].sum() >= 15 and not ok2[-1]  # the last entry has no frame i + 2
    e = per_frame_errors(street.poses, r.trajectories["fused"])
    assert e["scale_err_pct"] < 3.0 and e["drift_t_pct"] < 3.0
    # the stride-2 estimates agree with the composition of consecutive ones
    from hybrid_vo.geometry.se3 import invert

    P = street.poses
    T2 = invert(P[3]) @ P[5]
    assert np.linalg.norm(r.streams.T["pnp_s2"][3][:3, 3] - T2[:3, 3]) < 0.1


def _tiny_lvo(path, seed: int = 0):
    """An untrained tiny L-VO checkpoint at ``path`` (skips without torch)."""
    torch = pytest.importorskip("torch")
    from hybrid_vo.lvo.network import LVOArch, LVONet
    from hybrid_vo.lvo.predictor import save_lvo_checkpoint

    torch.manual_seed(seed)
    save_lvo_checkpoint(path, LVONet(LVOArch(width=0.25)))
    return path


def test_lvo_stream_runs_and_is_fused(tmp_path):
    """Plumbing with an untrained tiny L-VO checkpoint: the stream runs, its covariance comes
    back in the frame of camera k, and it enters the graph."""
    ck = _tiny_lvo(tmp_path / "lvo_tiny.pt")
    cfg = _cfg()
    cfg.lvo = LVOConfig(enabled=True, weights=str(ck))
    cfg.skip_strides = ()
    seq = StreetSequence(6)
    r = run_pipeline(seq, cfg)
    assert set(r.trajectories) == {"pnp", "lvo", "road", "fused"}
    assert r.streams.ok["lvo"].all()
    C = r.streams.cov["lvo"]
    assert np.all(np.linalg.eigvalsh(C) > 0)
    assert r.stage_ms["lvo"] > 0 and "fused" in r.fps
    assert np.all(np.isfinite(r.trajectories["fused"]))


def test_retrained_weights_at_the_same_path_do_not_resume(tmp_path):
    """The resume checkpoint records the weights' digest: new weights under the same file
    name (a retrained shipped model) start over instead of mixing in the old results."""
    ck = _tiny_lvo(tmp_path / "lvo_tiny.pt")
    cfg = _cfg()
    cfg.lvo = LVOConfig(enabled=True, weights=str(ck))
    seq = StreetSequence(5)
    run_pipeline(seq, cfg, out_dir=tmp_path / "run")
    run_pipeline(seq, cfg, out_dir=tmp_path / "run")          # same weights: resumes
    _tiny_lvo(ck, seed=1)                                     # retrained, same path
    with pytest.raises(InputError, match="another run"):
        run_pipeline(seq, cfg, out_dir=tmp_path / "run")


def test_parallel_geometry_gives_the_serial_results(tmp_path):
    """run.parallel runs PnP and the skip factors on a worker thread beside the networks:
    every stream's numbers are the serial ones, and the wall time per pair is recorded."""
    ck = _tiny_lvo(tmp_path / "lvo_tiny.pt")
    seq = StreetSequence(10)
    out = {}
    for parallel in (False, True):
        cfg = _cfg()
        cfg.lvo = LVOConfig(enabled=True, weights=str(ck))
        cfg.skip_strides = (2,)
        cfg.run.parallel = parallel
        out[parallel] = run_pipeline(seq, cfg)
    a, b = out[False].streams, out[True].streams
    assert set(a.T) == set(b.T) == {"pnp", "lvo", "road", "pnp_s2"}
    for s in a.T:
        np.testing.assert_array_equal(a.T[s], b.T[s])
        np.testing.assert_array_equal(a.cov[s], b.cov[s])
        assert list(a.status[s]) == list(b.status[s])
    np.testing.assert_array_equal(out[False].trajectories["fused"], out[True].trajectories["fused"])
    assert np.all(b.wall > 0) and out[True].fps["fused"] == pytest.approx(1.0 / np.median(b.wall))


class _BadDepthAt(StreetSequence):
    def depth(self, i):
        d = super().depth(i)
        return d[:-1] if i == 4 else d


def test_an_error_on_the_geometry_thread_reaches_the_caller(tmp_path, caplog):
    cfg = _cfg()
    cfg.run.parallel = True
    with pytest.raises(ValueError, match="does not match"):  # the road region or the intrinsics
        run_pipeline(_BadDepthAt(8), cfg, out_dir=tmp_path)
    assert int(np.load(tmp_path / "streams.npz")["done"]) == 4  # pairs 0-3 kept
    assert "stopped (ValueError) with 4 of 7 pairs done" in caplog.text


def test_parallel_run_resumes_and_matches(tmp_path):
    cfg = _cfg()
    cfg.skip_strides = (2,)
    cfg.run.checkpoint_every = 4
    ref = run_pipeline(StreetSequence(14), cfg)
    seq = _Interrupting(14, stop_at=9)
    with pytest.raises(KeyboardInterrupt):
        run_pipeline(seq, cfg, out_dir=tmp_path)
    seq.stop_at = None
    res = run_pipeline(seq, cfg, out_dir=tmp_path)
    np.testing.assert_allclose(res.trajectories["fused"], ref.trajectories["fused"], atol=1e-6)
    assert np.isfinite(res.streams.wall).all()


def test_fallback_motion_is_the_tightest_measurement_in_batch_and_online():
    from hybrid_vo.fusion.streams import StreamFusion, tightest_motion
    from hybrid_vo.odometry.config import FusionConfig

    def last_measured_motion(res, streams, n):  # where a resumed online run picks up
        f = StreamFusion(FusionConfig(streams=streams, lvo_align="none"), {}, res.n_pairs)
        f.add_pairs(res, n)
        return f.last

    A, B = np.eye(4), np.eye(4)
    A[2, 3], B[2, 3] = 1.0, 2.0
    loose, tight = np.eye(6), np.eye(6) * 0.01
    assert tightest_motion([(A, loose), (B, tight)]) is B
    assert tightest_motion([(B, loose), (A, tight)]) is A  # not the last one added
    r = StreamResults.empty(4)
    r.T["pnp"][1], r.cov["pnp"][1], r.ok["pnp"][1] = A, tight, True
    r.T["lvo"][1], r.cov["lvo"][1], r.ok["lvo"][1] = B, loose, True
    assert np.array_equal(last_measured_motion(r, ("pnp", "lvo"), 4), A)  # pairs 2, 3 unmeasured
    assert np.array_equal(last_measured_motion(r, ("lvo",), 4), B)
    assert np.array_equal(last_measured_motion(r, ("pnp", "lvo"), 1), np.eye(4))  # none before pair 1


class _SlowReads(StreetSequence):
    def image(self, i):
        import time

        time.sleep(0.02)
        return super().image(i)


def test_read_ahead_still_books_the_decode_time_as_read():
    cfg = _cfg()
    cfg.run.parallel = True
    r = run_pipeline(_SlowReads(6), cfg)
    assert r.stage_ms["read"] >= 19.0  # the reader thread's 20 ms per frame, not the wait


def test_road_stream_reads_the_street_and_skips_the_stop(street):
    """The camera height over the street's road plane gives each moving pair's length to 2 %;
    the standstill pairs are flagged, never a scale."""
    from hybrid_vo.geometry.se3 import relative_poses

    cfg = _cfg()
    cfg.fusion.streams = ("pnp", "road")
    r = run_pipeline(street, cfg)
    st = r.streams
    ng = np.linalg.norm(relative_poses(street.poses)[:, :3, 3], axis=1)
    moving = ng > 0.2
    assert st.ok["road"][moving].mean() > 0.7
    n = np.linalg.norm(st.T["road"][:, :3, 3], axis=1)
    ok = st.ok["road"] & moving
    assert np.max(np.abs(n[ok] / ng[ok] - 1)) < 0.02
    assert set(st.status["road"][~moving]) <= {"standstill", "too_short"} and not st.ok["road"][~moving].any()
    assert "road" in r.trajectories and r.fps["road"] > 0
    assert per_frame_errors(street.poses, r.trajectories["fused"])["scale_err_pct"] < 3.0


@pytest.mark.parametrize("normal_from", ["depth", "homography"])
def test_road_stream_resumes_exactly(tmp_path, normal_from):
    """The road trackers' state (and the homography's normal filter) travels with the
    checkpoint: a resumed run's road stream and depth factors are the uninterrupted run's."""
    cfg = _cfg()
    cfg.road.fit.normal_from = normal_from
    cfg.run.checkpoint_every = 4
    ref = run_pipeline(StreetSequence(16), cfg)
    seq = _Interrupting(16, stop_at=10)
    with pytest.raises(KeyboardInterrupt):
        run_pipeline(seq, cfg, out_dir=tmp_path)
    seq.stop_at = None
    res = run_pipeline(seq, cfg, out_dir=tmp_path)
    for f in ("T", "cov", "ok"):
        np.testing.assert_array_equal(getattr(res.streams, f)["road"], getattr(ref.streams, f)["road"])
    np.testing.assert_array_equal(res.streams.aux["road_depth_factor"], ref.streams.aux["road_depth_factor"])
    assert ref.streams.ok["road"][10:].any()  # the resumed part measured something


def test_an_interrupt_while_the_skip_factors_finish_resumes_exactly(tmp_path, monkeypatch):
    """Ctrl-C lands while pair 9 waits for its skip factors on the worker, after its road
    measurement: the checkpoint holds pairs 0-8 and the road trackers as of pair 8, so the
    resumed run's road stream is the uninterrupted run's (the rig's pitch samples included)."""
    from hybrid_vo.odometry.step import OdometryStep

    cfg = _cfg()
    cfg.skip_strides = (2,)
    cfg.run.parallel = True
    cfg.run.checkpoint_every = 4
    ref = run_pipeline(StreetSequence(14), cfg)
    skips = OdometryStep.skips
    armed = {"on": True}

    def interrupted(self, fk1, past):
        if fk1.index == 10 and armed["on"]:   # pair 9
            raise KeyboardInterrupt
        return skips(self, fk1, past)

    monkeypatch.setattr(OdometryStep, "skips", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_pipeline(StreetSequence(14), cfg, out_dir=tmp_path)
    z = np.load(tmp_path / "streams.npz")
    assert int(z["done"]) == 9
    # the trackers as of pair 8: frames 0-8 seen, not frame 9's road depth of the pair cut short
    assert len(json.loads(str(z["state"]))["road"]["rig_tilts"]) == 9
    armed["on"] = False
    res = run_pipeline(StreetSequence(14), cfg, out_dir=tmp_path)
    for f in ("T", "cov", "ok"):
        np.testing.assert_array_equal(getattr(res.streams, f)["road"], getattr(ref.streams, f)["road"])
    np.testing.assert_array_equal(res.streams.aux["road_depth_factor"], ref.streams.aux["road_depth_factor"])
    np.testing.assert_allclose(res.trajectories["fused"], ref.trajectories["fused"], atol=1e-6)


def test_an_error_inside_the_pnp_worker_reaches_the_caller(tmp_path, caplog):
    """Without the road stream the bad depth of frame 4 first reaches PnP, on the worker."""
    cfg = _cfg()
    cfg.run.parallel = True
    with pytest.raises(ValueError, match="does not match intrinsics"):
        run_pipeline(_BadDepthAt(8), cfg, out_dir=tmp_path, streams=("pnp",))
    assert int(np.load(tmp_path / "streams.npz")["done"]) == 4
    assert "stopped (ValueError) with 4 of 7 pairs done" in caplog.text

def test_lvo_is_fed_the_depth_it_was_trained_on():
    """A checkpoint trained on road-rescaled depth gets both depths of pair k times frame k's
    road factor; one trained on raw depth gets the depth source's."""
    from hybrid_vo.odometry.step import Frame, OdometryStep

    d0, d1 = np.full((4, 6), 10.0, np.float32), np.full((4, 6), 12.0, np.float32)
    fk, fk1 = Frame(0, None, d0, road_factor=0.8), Frame(1, None, d1)
    step = types.SimpleNamespace(lvo=types.SimpleNamespace(depth_input="road"), lvo_depth=None)
    a, b = OdometryStep.lvo_depths(step, fk, fk1)
    np.testing.assert_allclose(a, 8.0)
    np.testing.assert_allclose(b, 9.6)
    step.lvo.depth_input = "raw"
    a, b = OdometryStep.lvo_depths(step, fk, fk1)
    assert a is d0 and b is d1


def test_warp_polished_lk_runs_in_the_pipeline(street):
    """pnp.klt_warp (default) polishes the LK targets with each patch's rigid deformation and
    solves again: the PnP stream differs from the plain LK one and is as accurate on the street."""
    r = run_pipeline(street, _cfg())
    cfg = _cfg()
    cfg.pnp.klt_warp = False
    ref = run_pipeline(street, cfg)
    e = per_frame_errors(street.poses, r.trajectories["pnp"])
    e_ref = per_frame_errors(street.poses, ref.trajectories["pnp"])
    assert not np.allclose(r.trajectories["pnp"], ref.trajectories["pnp"])
    assert e["scale_err_pct"] < max(3.0, 1.2 * e_ref["scale_err_pct"])
    assert e["rot_err_deg"] < max(0.3, 1.2 * e_ref["rot_err_deg"])


def test_warp_polish_can_leave_the_skip_factors_alone(street):
    cfg = _cfg()
    cfg.skip_strides = (2,)
    cfg.pnp.klt_warp, cfg.pnp.klt_warp_skips = True, False
    r = run_pipeline(street, cfg)
    plain = _cfg()
    plain.skip_strides = (2,)
    plain.pnp.klt_warp = False
    ref = run_pipeline(street, plain)
    np.testing.assert_array_equal(r.streams.T["pnp_s2"], ref.streams.T["pnp_s2"])
    assert not np.allclose(r.streams.T["pnp"], ref.streams.T["pnp"])
