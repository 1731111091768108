"""End-to-end training runs of the front-end recipes on tiny configs (64x32, tiny nets)."""
import json
import socket

import pytest
import torch
import torch.multiprocessing as mp
from typer.testing import CliRunner

TINY_NET = ["net.enc=[4, 8, 8, 8, 8]", "net.dec=[4, 4, 8, 8, 8]"]


def _set_args(sets) -> list[str]:
    """["--set", s] for each s: config overrides on the train command line."""
    return [a for x in sets for a in ("--set", x)]


def _tiny_depth_sets(kitti_root, extra=()):
    return _set_args(["epochs=1", "batch_size=2", "threads=1", "w_synth=0", "w_sgbm=1.0", "w_mono=0.5",
                      f"data.kitti_root={kitti_root}", "data.size=[64, 32]", "data.stereo=['09/2']",
                      "data.raw_drives=[]", "data.mono=['09/2']", "data.val=['09/2']", *TINY_NET, *extra])


def _run(args):
    from hybrid_vo.cli import app

    return CliRunner().invoke(app, args)


def test_train_depth_cli_checkpoints_logs_resume(kitti_root, tmp_path):
    out = tmp_path / "run"
    r = _run(["train", "depth", "--out", str(out), *_tiny_depth_sets(kitti_root)])
    assert r.exit_code == 0, r.output
    hist = json.loads((out / "history.json").read_text())
    assert len(hist) == 1 and "val_absrel_sgbm" in hist[0] and hist[0]["train_st_appearance"] > 0
    assert (out / "last.pt").is_file() and (out / "losses.csv").is_file() and (out / "config.yaml").is_file()
    r = _run(["train", "depth", "--out", str(out), "--resume", *_tiny_depth_sets(kitti_root, ["epochs=2"])])
    assert r.exit_code == 0, r.output
    assert [h["epoch"] for h in json.loads((out / "history.json").read_text())] == [0, 1]
    # resuming with another architecture is refused with a clear message
    from hybrid_vo.errors import InputError

    r = _run(["train", "depth", "--out", str(out), "--resume",
              *_tiny_depth_sets(kitti_root, ["epochs=3", "net.dec=[8, 4, 8, 8, 8]"])])
    assert isinstance(r.exception, InputError) and "another architecture" in str(r.exception)


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ddp_worker(rank, port, kitti_root, out):
    import os

    os.environ.update(RANK=str(rank), WORLD_SIZE="2", LOCAL_RANK=str(rank), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port))
    from hybrid_vo.config import load_config
    from hybrid_vo.frontend.depth_train import DepthTrainConfig, train_depth

    args = _tiny_depth_sets(kitti_root, ["w_mono=0", "data.val=[]"])
    over = {}
    import yaml

    for k, v in (a.split("=", 1) for a in args[1::2]):
        over[k] = yaml.safe_load(v)
    cfg = load_config(DepthTrainConfig, None, over)
    res = train_depth(cfg, out, progress=False)
    assert res.steps_done == 2  # 10 pairs / 2 ranks / batch 2, drop_last -> 2 steps per rank


@pytest.mark.slow
def test_train_depth_ddp_two_gloo_processes(kitti_root, tmp_path):
    mp.spawn(_ddp_worker, args=(_free_port(), str(kitti_root), str(tmp_path)), nprocs=2, join=True)
    from hybrid_vo.training import load_checkpoint

    ck = load_checkpoint(tmp_path / "last.pt")
    assert ck["arch"]["name"] == "depthnet" and ck["extra"]["step"] == 2


def test_train_depth_synthetic_mode(tmp_path):
    pytest.importorskip("open3d")
    out = tmp_path / "syn"
    sets = ["epochs=1", "batch_size=2", "threads=1", "w_stereo=0", "w_mono=0", "w_sgbm=0", "w_synth=1",
            "data.size=[64, 32]", "data.stereo=[]", "data.raw_drives=[]", "data.mono=[]", "data.val=[]",
            "data.synth_seqs=['00']", "data.synth_frames=4", "data.synth_step=1",
            f"data.synth_cache={tmp_path / 'cache'}", *TINY_NET]
    r = _run(["train", "depth", "--out", str(out), *_set_args(sets)])
    assert r.exit_code == 0, r.output
    hist = json.loads((out / "history.json").read_text())
    assert hist[0]["train_synth"] > 0 and "val_absrel_synth" in hist[0]


def test_train_flow_cli_tiny(kitti_root, tmp_path):
    pytest.importorskip("open3d")
    out = tmp_path / "flow"
    sets = ["epochs=1", "batch_size=2", "threads=1", "size=[64, 32]", "synth_worlds=['00:0']",
            "synth_frames=4", "synth_val=''", f"synth_cache={tmp_path / 'cache'}", "w_photo=0.1",
            "real_pairs=['09/2']", f"kitti_root={kitti_root}", "net.feat=[4, 8, 8, 8]", "net.est=[8, 8, 8]",
            "net.radius=2", "synth_strides=[1, 2]"]
    shipped = tmp_path / "weights" / "flow.pt"
    r = _run(["train", "flow", "--out", str(out), *_set_args(sets), "--export", str(shipped)])
    assert r.exit_code == 0, r.output
    hist = json.loads((out / "history.json").read_text())
    assert hist[0]["train_photo"] > 0 and 0 <= hist[0]["train_epe"] < 1e3   # finite with composed flows
    from hybrid_vo.frontend.flow_net import load_flow_net

    net, ck = load_flow_net(out / "last.pt")
    assert ck["arch"]["radius"] == 2
    # --export wrote the run's last weights, in float16, with the same architecture
    exported, ck_exp = load_flow_net(shipped)
    assert ck_exp["arch"] == ck["arch"]
    for (name, a), (_, b) in zip(net.state_dict().items(), exported.state_dict().items()):
        assert torch.allclose(a.float(), b.float(), rtol=1e-3, atol=1e-4), name


@pytest.mark.parametrize("args, message", [
    (["--recipe", "flow_synth_320x96", "--config", "x.yaml"], "--config or --recipe"),
    (["--recipe", "no_such_recipe"], "no shipped recipe 'no_such_recipe'"),
    (["--export", "x.pt", "--ship"], "--export or --ship"),
])
def test_train_refuses_conflicting_or_unknown_recipe_options(args, message, capsys, tmp_path):
    """Checked before any training starts: exit 2 with one line naming the options."""
    from cli_helpers import run

    for net in ("depth", "flow"):
        code, _, err = run(["train", net, "--out", str(tmp_path / net), *args], capsys)
        assert code == 2 and message in err
        assert not (tmp_path / net).exists()


def test_train_lvo_takes_a_shipped_recipe_by_name(capsys, tmp_path):
    from cli_helpers import run

    code, _, err = run(["train", "lvo", "--recipe", "no_such_recipe", "--out", str(tmp_path / "l")], capsys)
    assert code == 2 and "no shipped recipe 'no_such_recipe'" in err and "lvo_scale_320x96" in err
