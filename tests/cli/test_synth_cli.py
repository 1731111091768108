"""``hybrid-vo synth --split``: a set of worlds (training and test sets of worlds), and
bad input exit 2 with one line."""
from __future__ import annotations

import json

import pytest

from cli_helpers import run


def test_split_renders_each_seed_root_and_manifest(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("HYBRID_VO_KITTI", raising=False)
    code, out, err = run(["synth", "--out", str(tmp_path), "--split", "5,7", "--seeds", "4,9", "--frames", "3",
                          "--generated", "--quiet"], capsys)
    assert code == 0, err
    assert out.split() == [str(tmp_path / "seed_4"), str(tmp_path / "seed_9")]
    man = json.loads((tmp_path / "dataset.json").read_text())
    assert man["sequences"] == ["05", "07"] and man["seeds"] == [4, 9] and man["frames_cap"] == 3
    assert man["trajectories"] == {"05": "generated", "07": "generated"}
    for s in (4, 9):
        for q in ("05", "07"):
            d = tmp_path / f"seed_{s}" / "sequences" / q
            assert len(list((d / "image_2").glob("*.png"))) == 3 and len(list((d / "depth_2").glob("*.png"))) == 3
            assert len((tmp_path / f"seed_{s}" / "poses" / f"{q}.txt").read_text().splitlines()) == 3
    # two seeds are two worlds: the first images differ
    a = (tmp_path / "seed_4" / "sequences" / "05" / "image_2" / "000000.png").read_bytes()
    b = (tmp_path / "seed_9" / "sequences" / "05" / "image_2" / "000000.png").read_bytes()
    assert a != b


@pytest.mark.parametrize("args, needle", [
    (["--seq", "05", "--split", "train"], "either --seq"),
    ([], "either --seq"),
    (["--split", "trian"], "--split"),
    (["--split", "train", "--seeds", "a,b"], "--seeds"),
    (["--split", "train", "--seeds", "-1"], "--seeds"),
    (["--split", "train", "--poses", "/nonexistent/poses"], "/nonexistent/poses"),
    (["--split", "train", "--trajectory", "x.txt"], "--trajectory"),
])
def test_synth_bad_input_exit_2(tmp_path, capsys, args, needle):
    code, _, err = run(["synth", "--out", str(tmp_path), *args], capsys)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "dataset.json").exists()
