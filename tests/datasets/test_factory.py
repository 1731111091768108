"""open_sequence: root resolution (--root, $HYBRID_VO_KITTI, data/kitti, synthetic fallback)."""
from __future__ import annotations


import pytest

from kitti_layout import RAW_DATE, make_kitti, make_kitti_raw
from hybrid_vo.datasets import factory
from hybrid_vo.datasets.factory import open_sequence
from hybrid_vo.errors import InputError


@pytest.fixture()
def no_defaults(monkeypatch, tmp_path):
    """No $HYBRID_VO_KITTI and no data/kitti anywhere."""
    monkeypatch.delenv("HYBRID_VO_KITTI", raising=False)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(factory, "_REPO", tmp_path / "no-repo")
    return tmp_path


def test_explicit_root(no_defaults):
    root = make_kitti(no_defaults / "k", extras=False)
    s = open_sequence("4", root=root, camera=2, frames=(3, 7), size=(40, 24))
    assert s.source == "kitti" and s.name == "04" and list(s.frame_ids) == [3, 4, 5, 6]
    assert s.size == (40, 24)
    with pytest.raises(InputError, match="--root folder not found"):
        open_sequence("04", root=no_defaults / "missing")
    with pytest.raises(InputError, match="unknown sequence '05'"):
        open_sequence("05", root=root)


def test_env_then_data_kitti(no_defaults, monkeypatch):
    root = make_kitti(no_defaults / "env", extras=False)
    monkeypatch.setenv("HYBRID_VO_KITTI", str(root))
    assert open_sequence("04").root == root
    monkeypatch.setenv("HYBRID_VO_KITTI", str(no_defaults / "nowhere"))
    with pytest.raises(InputError, match="HYBRID_VO_KITTI"):
        open_sequence("04")
    monkeypatch.delenv("HYBRID_VO_KITTI")
    local = make_kitti(no_defaults / "data" / "kitti", extras=False)
    s = open_sequence("04", size=None)
    assert s.root.resolve() == local.resolve() and s.source == "kitti"


def test_synthetic_fallback(no_defaults, monkeypatch, capsys):
    calls = []

    def fake_ensure(seq, size=(320, 96), frames=None, seed=0, cache_dir=None, moving_cars=0,
                    trajectory="generated", progress=True):
        calls.append((seq, size, frames))
        return make_kitti(no_defaults / "cache" / seq, seq=seq, extras=True), frames

    monkeypatch.setattr(factory, "ensure_synthetic_sequence", fake_ensure)
    s = open_sequence("07", frames=(2, 8), size=(40, 24))
    assert s.source == "synthetic" and s.name == "07" and len(s) == 6
    assert calls == [("07", (40, 24), (2, 8))]  # the clip asked for, not a frame count
    assert "synthetic" in capsys.readouterr().err
    assert s.depth(0).shape == (24, 40) and s.flow(0).shape == (24, 40, 2)
    # root_only: $HYBRID_VO_KITTI does not count, an explicit root still does
    env_root = make_kitti(no_defaults / "env", extras=False)
    monkeypatch.setenv("HYBRID_VO_KITTI", str(env_root))
    assert open_sequence("04").source == "kitti"
    s = open_sequence("07", frames=(2, 8), size=(40, 24), root_only=True)
    assert s.source == "synthetic" and "no --root" in capsys.readouterr().err
    assert open_sequence("04", root=env_root, size=None, root_only=True).source == "kitti"


def test_real_synthetic_fallback(no_defaults, monkeypatch, capsys):
    pytest.importorskip("hybrid_vo.synth.export")
    pytest.importorskip("open3d")
    monkeypatch.setenv("HYBRID_VO_CACHE", str(no_defaults / "cache"))
    s = open_sequence("05", frames=(1, 4), size=(64, 32))
    assert s.source == "synthetic" and list(s.frame_ids) == [1, 2, 3] and s.size == (64, 32)
    assert s.image(0).shape == (32, 64, 3) and s.poses.shape == (3, 4, 4)
    d = s.depth(0)
    assert d.shape == (32, 64) and (d > 0).mean() > 0.5
    assert "synthetic" in capsys.readouterr().err
    # generated once, then reused from the cache
    assert len(open_sequence("05", frames=(1, 4), size=(64, 32))) == 3


def test_kitti_raw_drives_open_behind_the_same_factory(no_defaults):
    date = make_kitti_raw(no_defaults / "raw")
    drive = f"{RAW_DATE}_drive_0007_sync"
    s = open_sequence(drive, root=no_defaults / "raw", camera=0, frames=(1, 4), size=(32, 16))
    assert s.source == "kitti_raw" and s.name == drive and list(s.frame_ids) == [1, 2, 3]
    assert s.poses is None
    assert open_sequence("7", root=date, camera=0).name == drive  # the date folder and a number
    with pytest.raises(InputError, match="KITTI raw root: name a drive.*drive_0007_sync"):
        open_sequence("07", root=no_defaults / "raw", camera=0)
    with pytest.raises(InputError, match="is a KITTI raw drive: give its root"):
        open_sequence(drive)  # no root anywhere: refused, not a synthetic world of that name


def test_parse_seq_takes_raw_drive_names_where_asked():
    from hybrid_vo.datasets.selection import parse_seq

    assert parse_seq("5") == "05"
    assert parse_seq("2011_09_26_drive_0001_sync", raw_drives=True) == "2011_09_26_drive_0001_sync"
    with pytest.raises(InputError, match="sequence number like 05, got"):
        parse_seq("2011_09_26_drive_0001_sync")
    with pytest.raises(InputError, match="or a KITTI raw drive"):
        parse_seq("drive_1", raw_drives=True)


def test_an_exported_synthetic_world_opens_as_synthetic(tmp_path):
    """A world `hybrid-vo synth` wrote, read back with --root, is source "synthetic" (its own
    camera height and pitch for the road cue), not "kitti"."""
    from hybrid_vo.datasets.factory import open_sequence
    from hybrid_vo.synth.export import export_sequence

    export_sequence("42", tmp_path, n_frames=3, size=(64, 20), progress=False)
    seq = open_sequence("42", root=tmp_path, camera=2, size=(64, 20))
    assert seq.source == "synthetic" and len(seq) == 3


def test_trajectory_world_entries_parse_or_name_the_form():
    from hybrid_vo.datasets.factory import parse_trajectory_world

    assert parse_trajectory_world("8:100:20:170") == ("08", 100, 20, 170)
    for bad in ("08:100:20", "08:x:0:10", "08:100:30:30", "08:-1:0:10"):
        with pytest.raises(InputError, match="SEQ:SEED:A:B"):
            parse_trajectory_world(bad)
