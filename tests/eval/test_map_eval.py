"""``hybrid-vo eval map`` (hybrid_vo.eval.map_eval): exact depth maps the synthetic world far more
accurately than the learned-like corruption; the variants and the corruption themselves; bad
options exit 2 naming the option."""
from __future__ import annotations

import json

import numpy as np
import pytest

from cli_helpers import run


def test_exact_depth_maps_the_world_more_accurately_than_corrupted_depth(tmp_path, capsys):
    out = tmp_path / "o"
    code, stdout, err = run(["eval", "map", "--seq", "07", "--frames", "0:6", "--max-depth", "20",
                             "--only", "gt depth,noisy depth", "--out", str(out)], capsys)
    assert code == 0, err
    rep = json.loads((out / "eval_map.json").read_text())
    assert list(rep["results"]) == ["gt depth, gt poses", "noisy depth, gt poses"]
    gt = rep["results"]["gt depth, gt poses"]["quality"]
    noisy = rep["results"]["noisy depth, gt poses"]["quality"]
    assert set(gt) == {"single frame 0", "all frames, unfused", "octomap", "tsdf"}
    # exact depth lies on the mesh (measured 0.999); the corruption puts a sixth of its points
    # off it (measured 0.84; fused in the TSDF 0.93) while still covering most of the seen surface
    assert gt["all frames, unfused"]["accuracy_share"] > 0.97 > 0.9 > noisy["all frames, unfused"]["accuracy_share"]
    assert gt["tsdf"]["accuracy_share"] > noisy["tsdf"]["accuracy_share"] + 0.03
    assert noisy["all frames, unfused"]["completeness_share"] > 0.5
    assert rep["frames"] == [0, 5] and rep["config"]["max_depth"] == 20.0 and rep["source"] == "synthetic"
    assert (out / "eval_map.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "preview_gt-depth_gt-poses.png").is_file()
    assert len(stdout.splitlines()) == 8 and "noisy depth, gt poses" in stdout   # 2 conditions x 4 maps


def test_variants_change_only_their_settings():
    from hybrid_vo.errors import InputError
    from hybrid_vo.eval.map_eval import MapEvalOptions, eval_map_config, parse_variants

    cfg = eval_map_config(MapEvalOptions())
    v = parse_variants("two:occ=0.75,views=2;mv2:mv=2,mvtol=0.1", cfg)
    assert list(v) == ["", "two", "mv2"] and v[""] is cfg
    assert v["two"].occupancy.occupancy_threshold == 0.75 and v["two"].tsdf.min_weight == 2.0
    assert v["two"].consistency == cfg.consistency and v["mv2"].consistency.neighbours == 2
    assert v["mv2"].consistency.rel_tol == 0.1 and v["mv2"].occupancy == cfg.occupancy
    with pytest.raises(InputError, match="--variants: unknown key 'occupancy'"):
        parse_variants("x:occupancy=0.5", cfg)
    with pytest.raises(InputError, match="not a number"):
        parse_variants("x:occ=high", cfg)


def test_learned_like_depth_keeps_invalid_pixels_and_errs_by_regions():
    from hybrid_vo.eval.map_reference import learned_like_depth

    depth = np.full((96, 320), 10.0, np.float32)
    depth[:20] = 0.0   # sky
    d = learned_like_depth(depth, np.random.default_rng(0))
    assert d.shape == depth.shape and np.all(d[:20] == 0) and np.all(d[20:] > 0)
    rel = d[20:] / 10.0 - 1.0
    assert 0.005 < np.median(np.abs(rel)) < 0.1           # a few percent everywhere
    assert np.mean(np.abs(rel) > 0.14) > 0.01             # and some regions 15-50 % off


@pytest.mark.parametrize("argv, option", [
    (["--thresh", "0"], "--thresh"),
    (["--variants", "x:bogus=1"], "--variants"),
    (["--only", "no such condition", "--frames", "0:3"], "--only"),
    (["--depth-weights", "no/such.pt", "--only", "learned", "--frames", "0:3"], "no/such.pt"),
])
def test_bad_options_exit_2_naming_them(argv, option, tmp_path, capsys):
    code, _, err = run(["eval", "map", "--out", str(tmp_path), *argv], capsys)
    assert code == 2 and option in err and err.count("\n") == 1
