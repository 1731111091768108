"""A synthetic sequence id and seed name one world and one trajectory: a clip A:B is frames
A..B-1 of it, whatever other clips were asked for, and the cache renders only missing frames."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hybrid_vo.datasets.factory import open_synthetic_sequence
from hybrid_vo.errors import InputError
from hybrid_vo.synth.trajectory import WORLD_FRAMES, default_length, generate_trajectory

SIZE = (32, 16)


def _clip(monkeypatch, cache, a, b, seq="05"):
    monkeypatch.setenv("HYBRID_VO_CACHE", str(cache))
    return open_synthetic_sequence(seq, frames=(a, b), size=SIZE)


def test_generated_trajectories_are_prefixes_of_one_drive():
    long = generate_trajectory("05", default_length("05") + 100, seed=0)  # longer than the default
    assert np.array_equal(generate_trajectory("05", 40, seed=0), long[:40])
    assert np.array_equal(generate_trajectory("05", default_length("05"), seed=0), long[:-100])
    assert not np.allclose(generate_trajectory("05", 40, seed=1), long[:40])
    with pytest.raises(ValueError, match=f"{WORLD_FRAMES} frames"):
        generate_trajectory("05", WORLD_FRAMES + 1)


def test_clips_rendered_apart_are_slices_of_one_world(tmp_path, monkeypatch):
    """Each clip in its own cache, so every frame compared was rendered on its own."""
    a = _clip(monkeypatch, tmp_path / "a", 0, 40)
    b = _clip(monkeypatch, tmp_path / "b", 0, 80)
    c = _clip(monkeypatch, tmp_path / "c", 20, 40)
    assert len(a) == 40 and len(b) == 80 and list(c.frame_ids) == list(range(20, 40))
    assert np.array_equal(a.poses, b.poses[:40])
    assert np.array_equal(c.poses, b.poses[20:40])
    for i in (5, 39):
        assert np.array_equal(a.image(i), b.image(i))
        assert np.array_equal(a.depth(i), b.depth(i))
    for i in (0, 19):
        assert np.array_equal(c.image(i), b.image(20 + i))
        assert np.array_equal(c.depth(i), b.depth(20 + i))
        assert np.array_equal(c.flow(i), b.flow(20 + i))
    assert np.array_equal(a.flow(39), b.flow(39))  # the world goes on after a clip's last frame
    # a clip renders its own frames only
    assert sorted(int(p.stem) for p in (c.seq_dir / "image_2").glob("*.png")) == list(range(20, 40))


def test_one_cache_folder_per_world_filled_on_demand(tmp_path, monkeypatch):
    first = _clip(monkeypatch, tmp_path, 0, 30)
    kept = first.seq_dir / "image_2" / "000010.png"
    mtime = kept.stat().st_mtime_ns
    later = _clip(monkeypatch, tmp_path, 10, 50)
    assert later.root == first.root and first.root.parent.name.startswith("v")
    assert kept.stat().st_mtime_ns == mtime  # reused, not rendered again
    assert np.array_equal(later.image(0), first.image(10))
    on_disk = lambda: sorted(int(p.stem) for p in (first.seq_dir / "image_2").glob("*.png"))
    assert on_disk() == list(range(50))
    # across the default length (500 for 05, as the README says): the same drive goes on
    assert default_length("05") == 500
    across = _clip(monkeypatch, tmp_path, 498, 503)
    before = _clip(monkeypatch, tmp_path, 490, 500)
    assert np.array_equal(across.poses[:2], before.poses[8:])
    assert np.array_equal(across.image(1), before.image(9))
    assert on_disk() == list(range(50)) + list(range(490, 503))
    # no end: the default length; no frames: 0..default
    assert list(_clip(monkeypatch, tmp_path, 495, None).frame_ids) == list(range(495, 500))
    with pytest.raises(InputError, match="outside the synthetic world"):
        _clip(monkeypatch, tmp_path, WORLD_FRAMES - 10, WORLD_FRAMES + 10)
    with pytest.raises(InputError, match="default length"):
        _clip(monkeypatch, tmp_path, 600, None)
    # a folder of an older renderer is refused, never mixed with new frames
    wj = first.seq_dir / "world.json"
    meta = json.loads(wj.read_text())
    wj.write_text(json.dumps({**meta, "version": meta["version"] - 1}))
    with pytest.raises(InputError, match="older renderer"):
        _clip(monkeypatch, tmp_path, 0, 60)


def test_a_given_trajectory_is_the_whole_world(tmp_path):
    """A trajectory array (the L-VO training windows of real KITTI poses) is one world, opened
    whole by default, and any clip of it is a slice."""
    poses = generate_trajectory("31", 30, seed=4)
    whole = open_synthetic_sequence("31", size=SIZE, trajectory=poses, cache_dir=tmp_path, reason=None,
                                    progress=False)
    part = open_synthetic_sequence("31", frames=(10, 20), size=SIZE, trajectory=poses, cache_dir=tmp_path,
                                   reason=None, progress=False)
    assert len(whole) == 30 and part.root == whole.root and whole.root.name.startswith("31_32x16_s0_t")
    assert np.array_equal(part.poses, whole.poses[10:20])
    other = open_synthetic_sequence("31", frames=(0, 4), size=SIZE, trajectory=poses[:20], cache_dir=tmp_path,
                                    reason=None, progress=False)
    assert other.root != whole.root  # another trajectory is another world
