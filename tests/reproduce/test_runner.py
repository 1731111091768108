"""hybrid-vo reproduce on a tiny KITTI layout (64x32, tiny networks, smoke budget): the whole
protocol, its outputs, and that an interrupt loses no finished work."""
import json

import pytest

from tests.datasets.kitti_layout import make_kitti

# tiny networks at 64x32, from scratch (the shipped ones are 320x96)
RECIPE = {"depth": {"net": {"enc": [4, 8, 8, 8, 8], "dec": [4, 4, 8, 8, 8]}, "threads": 1},
          "lvo": {"net": {"width": 0.125}, "threads": 1, "sigma_warmup_steps": 0}}


@pytest.fixture
def root(tmp_path):
    r = tmp_path / "kitti"
    for s in ("02", "08", "09"):
        make_kitti(r, seq=s, n=10, present=range(10), size=(80, 48), extras=False)
    return r


def _opt(root, **kw):
    from hybrid_vo.reproduce import Options

    base = dict(root=str(root), train=["02", "08"], test=["09"], camera="2", budget="smoke", init="scratch",
                size=[64, 32], methods=["pnp", "lvo", "fused"], recipe=RECIPE)
    base.update(kw)
    return Options(**base)


def test_reproduce_smoke_interrupt_resume(root, tmp_path, monkeypatch):
    from hybrid_vo.config import load_config
    from hybrid_vo.errors import InputError
    from hybrid_vo.odometry.config import PipelineConfig
    from hybrid_vo.reproduce import reproduce, runner

    out = tmp_path / "out"
    real_lvo = runner.stage_lvo

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "stage_lvo", interrupted)
    with pytest.raises(KeyboardInterrupt):
        reproduce(_opt(root), out)
    st = json.loads((out / "state.json").read_text())
    assert st["stages"]["depth"]["done"] and st["stages"]["flow"]["done"]
    assert not st["stages"]["lvo"]["done"] and st["stages"]["lvo"]["partial_seconds"] >= 0
    assert st["estimate"]["depth"] > 0                      # printed before the stages ran
    depth_s = st["stages"]["depth"]["seconds"]
    w_depth = (out / "weights" / "depth.pt").read_bytes()
    with pytest.raises(InputError, match="--resume"):       # never overwrites a run silently
        reproduce(_opt(root), out)
    with pytest.raises(InputError, match="budget"):         # nor resumes with other options
        reproduce(_opt(root, budget="cpu"), out, resume=True)

    monkeypatch.setattr(runner, "stage_lvo", real_lvo)
    import hybrid_vo.frontend.depth_train as dt

    monkeypatch.setattr(dt, "train_depth", lambda *a, **k: pytest.fail("finished depth stage ran again"))
    summary = reproduce(_opt(root), out, resume=True)
    st = json.loads((out / "state.json").read_text())
    assert all(st["stages"][s]["done"] for s in runner.STAGES)
    assert st["stages"]["depth"]["seconds"] == depth_s
    assert (out / "weights" / "depth.pt").read_bytes() == w_depth
    # outputs: summary.json as the issue gives it, compare's summary per test sequence
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["train"] == ["02", "08"] and on_disk["budget"] == "smoke"
    assert set(on_disk["seconds"]) == set(runner.STAGES)
    assert on_disk["test"]["09"] == json.loads((out / "test" / "09" / "summary.json").read_text())
    assert summary["test"]["09"]["methods"]["fused"]["n_frames"] == 10
    # the L-VO stage trained on the held-out split's fit frames only, validated on the tails
    assert st["stages"]["lvo"]["result"]["train_pairs"] == 2 * 6 and st["stages"]["lvo"]["result"]["val_pairs"] == 2 * 2
    # config.yaml runs compare with the new weights and the calibrated multipliers
    cfg = load_config(PipelineConfig, out / "config.yaml")
    assert cfg.depth.weights == str((out / "weights" / "depth.pt").resolve())
    assert cfg.lvo.weights == str((out / "weights" / "lvo_3d.pt").resolve())
    cal = json.loads((out / "calibrate" / "calibration.json").read_text())
    assert list(cfg.fusion.lvo_cov_scale) == cal["lvo"]["scale"]
    assert list(cfg.fusion.road_cov_scale) == cal["road"]["scale"]      # the road stream too
    # the road stream ran in the calibration; on the layout's random-noise images it measures
    # no pair, so it says so and keeps the default multipliers (which config.yaml carries)
    assert cal["road"]["pairs"] == 0 and "fewer than 2" in cal["road"]["note"]
    assert cal["road"]["scale"] == list(PipelineConfig().fusion.road_cov_scale)
    assert [cfg.pnp.essential_cov_scale_rot, cfg.pnp.essential_cov_scale_trans] == cal["pnp"]["scale"]
    table = (out / "table1.md").read_text()
    assert "paper L-VO(3D)" in table and "| 09 " in table and "2.73 / 1.62" in table
    assert (out / "weights" / "lvo_3d.md").read_text().startswith("# L-VO(3D)")


def test_depth_stage_interrupted_mid_training_keeps_finished_epochs(root, tmp_path, monkeypatch):
    """An interrupt after epoch 0's checkpoint: the resumed stage continues at epoch 1 and
    keeps epoch 0 as it was trained."""
    import hybrid_vo.frontend.depth_train as dt
    from hybrid_vo.reproduce import BUDGETS, runner

    opt = _opt(root, recipe={**RECIPE, "depth": {**RECIPE["depth"], "epochs": 2, "max_steps": 0}})
    plan = runner.make_plan(opt, BUDGETS["smoke"])
    real = dt.make_val_fn
    calls = {"n": 0}

    def val_fn_factory(val, cfg):
        f = real(val, cfg)

        def g(model):
            calls["n"] += 1
            if calls["n"] == 2:
                raise KeyboardInterrupt
            return f(model)

        return g

    monkeypatch.setattr(dt, "make_val_fn", val_fn_factory)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        runner.stage_depth(opt, BUDGETS["smoke"], plan, out, "cpu", 0)
    first = json.loads((out / "depth" / "history.json").read_text())
    assert [h["epoch"] for h in first] == [0]
    monkeypatch.setattr(dt, "make_val_fn", real)
    res = runner.stage_depth(opt, BUDGETS["smoke"], plan, out, "cpu", 0)
    hist = json.loads((out / "depth" / "history.json").read_text())
    assert [h["epoch"] for h in hist] == [0, 1] and hist[0] == first[0]
    assert res["epochs"] == 2 and (out / "weights" / "depth.pt").is_file()


@pytest.mark.slow
def test_reproduce_trains_under_torchrun_with_several_devices(root, tmp_path, monkeypatch):
    """With more than one device the training stages run under torchrun (here two gloo CPU
    processes stand in for two GPUs) and the run completes with the same outputs."""
    from hybrid_vo.reproduce import reproduce, runner

    monkeypatch.setattr(runner, "_device", lambda: ("cpu", 2))
    calls = []
    real_run = runner.subprocess.run

    def run(cmd, *a, **k):
        calls.append(cmd)
        return real_run(cmd, *a, **k)

    monkeypatch.setattr(runner.subprocess, "run", run)
    out = tmp_path / "out"
    summary = reproduce(_opt(root), out)
    launched = [c for c in calls if "torch.distributed.run" in c]
    assert [c[c.index("train") + 1] for c in launched] == ["depth", "lvo"]
    assert all("--nproc_per_node=2" in c for c in launched)
    assert (out / "weights" / "depth.pt").is_file() and (out / "weights" / "lvo_3d.pt").is_file()
    assert summary["test"]["09"]["methods"]["fused"]["n_frames"] == 10


def test_plan_says_what_a_root_cannot_train(tmp_path):
    """A sequence without a right camera skips stereo depth training; one without poses
    cannot be trained on for L-VO; a test sequence in the training set is refused."""
    from hybrid_vo.errors import InputError
    from hybrid_vo.reproduce import BUDGETS, runner

    r = tmp_path / "kitti"
    make_kitti(r, seq="02", n=10, present=range(10), cameras=(2,), extras=False)
    make_kitti(r, seq="08", n=10, present=range(10), extras=False)
    (r / "poses" / "08.txt").unlink()
    make_kitti(r, seq="09", n=10, present=range(10), extras=False)
    plan = runner.make_plan(_opt(r), BUDGETS["smoke"])
    text = "\n".join(plan["notes"])
    assert "02: camera 2 has no right camera: skipped for stereo depth training" in text
    assert "08: no ground-truth poses" in text and "cannot be trained on for L-VO" in text
    assert plan["depth_fit"] == ["08/2/0:7"] and plan["lvo_fit"] == ["02/2/0:7"]
    assert plan["calib"][0]["entry"] == "02/2/7:10"
    with pytest.raises(InputError, match="no camera 3"):
        runner.make_plan(_opt(r, camera="3"), BUDGETS["smoke"])
    with pytest.raises(InputError, match="share 09"):
        runner.make_plan(_opt(r, train=["02", "09"]), BUDGETS["smoke"])
