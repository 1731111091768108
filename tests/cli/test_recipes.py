"""The shipped training recipes (hybrid_vo/recipes/*.yaml) load as checked configs with the
values of the runs that produced the shipped weights; a recipe with a misspelt key is refused
by ``hybrid-vo train`` with exit 2 naming the key."""
from __future__ import annotations

import pytest

from hybrid_vo.config import load_config
from hybrid_vo.errors import InputError
from hybrid_vo.recipes import recipe_names, recipe_path


def test_depth_recipe_is_the_shipped_run():
    """The recipe builds the network of the shipped weights and trains on the paper's training
    side only: no world along a test trajectory (03-07, 10), no held-out seed (2000+)."""
    import dataclasses

    from hybrid_vo.datasets.factory import parse_trajectory_world
    from hybrid_vo.frontend.depth import DEFAULT_WEIGHTS
    from hybrid_vo.frontend.depth_net import DepthNet
    from hybrid_vo.frontend.depth_train import DepthTrainConfig
    from hybrid_vo.training.checkpoint import load_checkpoint

    cfg = load_config(DepthTrainConfig, recipe_path("depth_kitti_320x96"))
    shipped = load_checkpoint(DEFAULT_WEIGHTS)
    assert DepthNet(**dataclasses.asdict(cfg.net)).arch() == shipped["arch"]
    assert (cfg.w_stereo, cfg.w_sgbm, cfg.w_synth, cfg.w_mono) == (1.0, 1.0, 1.0, 0.5)
    assert cfg.data.synth_cache == "runs/synth_cache"
    assert cfg.seed == DepthTrainConfig().seed  # untouched keys keep their defaults
    worlds = [parse_trajectory_world(e) for e in cfg.data.synth_trajectories + cfg.data.synth_val_trajectories]
    assert worlds and {w[0] for w in worlds} <= {"00", "02", "08", "09"}
    assert max(w[1] for w in worlds) < 2000


def test_flow_recipe_is_the_shipped_run():
    from hybrid_vo.frontend.flow_train import FlowTrainConfig

    cfg = load_config(FlowTrainConfig, recipe_path("flow_synth_320x96.yaml"),
                      {"time_limit_min": 5})  # the script's --set on top
    assert (cfg.epochs, cfg.batch_size, cfg.threads, cfg.w_photo, cfg.time_limit_min) == (40, 4, 1, 0.1, 5)


def test_lvo_scale_recipe_loads_checked():
    from hybrid_vo.lvo.train_config import LVOTrainConfig
    from hybrid_vo.lvo.train_data import synthetic_worlds

    cfg = load_config(LVOTrainConfig, recipe_path("lvo_scale_320x96"))
    assert (cfg.batch_size, cfg.bf16, cfg.threads, cfg.data.depth_input, cfg.data.real_kitti) == (16, True, 1, "road", False)
    worlds = synthetic_worlds(cfg.data, [])
    assert len({(w["seq"], w["seed"], w["generated"]) for w in worlds}) == 50  # 50 worlds, two strides each
    assert not {w["seq"] for w in worlds} & {"03", "04", "05", "06", "07", "10"}  # never the test split
    assert cfg.aug.depth_common_field == 0.3


def test_lvo_scene_scale_recipe_is_the_scale_recipe_fine_tuned():
    """The experiment's recipe (not shipped): the scale recipe's data and noise, from its run's
    weights, with the scene-scale augmentation on."""
    from hybrid_vo.lvo.train_config import LVOTrainConfig

    base = load_config(LVOTrainConfig, recipe_path("lvo_scale_320x96"))
    cfg = load_config(LVOTrainConfig, recipe_path("lvo_scene_scale_320x96"))
    assert cfg.data == base.data and cfg.aug.depth_common_field == base.aug.depth_common_field
    assert (cfg.aug.scene_scale, base.aug.scene_scale) == (0.3, 0.0)
    assert cfg.init_weights == "out/train_lvo_scale_3d/lvo_3d.pt" and cfg.max_steps == 3000


def test_recipe_names_and_unknown_name():
    assert recipe_names() == ["depth_kitti_320x96", "depth_kitti_320x96_stage2", "flow_synth_320x96", "flow_traj_320x96",
                              "lvo_scale_320x96",
                              "lvo_scene_scale_320x96"]
    with pytest.raises(InputError, match="depth_kitti_320x96"):
        recipe_path("depth_v9")


def test_train_refuses_a_recipe_with_a_misspelt_key(tmp_path, capsys):
    from hybrid_vo.cli import main

    bad = tmp_path / "r.yaml"
    bad.write_text(recipe_path("depth_kitti_320x96").read_text().replace("crop_width", "crop_widht"))
    with pytest.raises(SystemExit) as ei:
        main(["train", "depth", "--config", str(bad), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert ei.value.code == 2 and "crop_widht" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_depth_stage2_recipe_fine_tunes_on_the_training_side_only():
    """Stage 2 continues stage 1's network and data with more worlds along the training
    trajectories; nothing of the test split or of a held-out seed enters it."""
    from hybrid_vo.datasets.factory import parse_trajectory_world
    from hybrid_vo.frontend.depth_train import DepthTrainConfig

    s1 = load_config(DepthTrainConfig, recipe_path("depth_kitti_320x96"))
    s2 = load_config(DepthTrainConfig, recipe_path("depth_kitti_320x96_stage2"))
    assert s2.net == s1.net and s2.init_weights == ""              # given with --set
    assert (s2.epochs, s2.lr) == (4, 0.0002)
    assert set(s1.data.synth_trajectories) < set(s2.data.synth_trajectories)
    worlds = [parse_trajectory_world(e) for e in s2.data.synth_trajectories + s2.data.synth_val_trajectories]
    assert {w[0] for w in worlds} <= {"00", "02", "08", "09"} and max(w[1] for w in worlds) < 2000
    assert s2.data.val == s1.data.val and s2.data.stereo == s1.data.stereo
