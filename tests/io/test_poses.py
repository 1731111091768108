"""Pose file I/O: round trips, strict errors naming file and line, fuzzing."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybrid_vo.io.poses import read_kitti_poses, read_tum_poses, write_kitti_poses, write_tum_poses
from hybrid_vo.errors import InputError
from hybrid_vo.geometry.se3 import pose_from_xyz_euler


def random_poses(n, seed=0):
    rng = np.random.default_rng(seed)
    return pose_from_xyz_euler(rng.normal(0, 50, (n, 3)), rng.uniform(-1.4, 1.4, (n, 3)))


def test_kitti_round_trip(tmp_path):
    P = random_poses(20)
    write_kitti_poses(tmp_path / "a.txt", P)
    Q = read_kitti_poses(tmp_path / "a.txt")
    assert Q.shape == (20, 4, 4)
    np.testing.assert_allclose(Q, P, atol=1e-7)
    assert len((tmp_path / "a.txt").read_text().splitlines()) == 20


def test_tum_round_trip(tmp_path):
    P = random_poses(15, seed=3)
    t = np.arange(15) * 0.1 + 1e9
    write_tum_poses(tmp_path / "a.tum", t, P)
    t2, Q = read_tum_poses(tmp_path / "a.tum")
    np.testing.assert_allclose(t2, t, atol=1e-6)
    np.testing.assert_allclose(Q, P, atol=1e-7)


def test_kitti_accepts_16_values_and_trailing_blank(tmp_path):
    p = tmp_path / "p.txt"
    p.write_text(" ".join(map(str, np.eye(4).ravel())) + "\n1 0 0 5 0 1 0 0 0 0 1 0\n\n\n")
    P = read_kitti_poses(p)
    assert P.shape == (2, 4, 4) and P[1, 0, 3] == 5.0


@pytest.mark.parametrize("text,msg", [
    ("", "no poses"),
    ("1 0 0 0 0 1 0 0 0 0 1\n", "line 1: expected 12 numbers"),
    ("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 x 0 0 1 0\n", "line 2: 'x' is not a number"),
    ("1 0 0 0 0 1 0 0 0 0 1 nan\n", "line 1: holds NaN"),
    ("2 0 0 0 0 1 0 0 0 0 1 0\n", "line 1: the 3x3 block is not a rotation"),
    ("1 0 0 0 0 1 0 0 0 0 1 0\n\n1 0 0 0 0 1 0 0 0 0 1 0\n", "line 2: empty line"),
])
def test_kitti_errors_name_file_and_line(tmp_path, text, msg):
    p = tmp_path / "bad.txt"
    p.write_text(text)
    with pytest.raises(InputError) as ei:
        read_kitti_poses(p)
    assert msg in str(ei.value) and str(p) in str(ei.value)


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_kitti_poses(tmp_path / "nope.txt")
    (tmp_path / "b.txt").write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(InputError, match="not text"):
        read_kitti_poses(tmp_path / "b.txt")


@pytest.mark.parametrize("text,msg", [
    ("# only a comment\n", "no poses"),
    ("0 1 2 3 0 0 0\n", "line 1: expected 8 numbers"),
    ("0 1 2 3 0 0 0 2\n", "quaternion norm"),
    ("1 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", "line 2: time"),
])
def test_tum_errors(tmp_path, text, msg):
    p = tmp_path / "bad.tum"
    p.write_text(text)
    with pytest.raises(InputError, match=msg):
        read_tum_poses(p)


def test_write_rejects_bad_arrays(tmp_path):
    with pytest.raises(InputError):
        write_kitti_poses(tmp_path / "x.txt", np.zeros((3, 3, 4)))
    with pytest.raises(InputError):
        write_kitti_poses(tmp_path / "x.txt", np.full((2, 4, 4), np.nan))
    with pytest.raises(InputError):
        write_tum_poses(tmp_path / "x.tum", [0.0, 0.0], random_poses(2))


_tokens = st.sampled_from(["1", "0", "-0.5", "1e-3", "nan", "inf", "x", "1,", "", " ", "\t", "\n", "#", "1e999", "0x10", "--1"])
_texts = st.one_of(st.text(max_size=300), st.lists(_tokens, max_size=80).map(" ".join))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(_texts)
def test_fuzz_parsers_never_crash(tmp_path, text):
    p = tmp_path / "fuzz.txt"
    p.write_bytes(text.encode("utf-8", "surrogatepass"))
    for reader in (read_kitti_poses, lambda q: read_tum_poses(q)[1]):
        try:
            P = reader(p)
        except InputError as exc:
            assert str(p) in str(exc)
        else:
            assert P.ndim == 3 and P.shape[1:] == (4, 4) and np.all(np.isfinite(P))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=200))
def test_fuzz_bytes(tmp_path, data):
    p = tmp_path / "fuzz.bin"
    p.write_bytes(data)
    for reader in (read_kitti_poses, lambda q: read_tum_poses(q)[1]):
        try:
            P = reader(p)
        except InputError as exc:  # any bytes: a clean error naming the file, or finite poses
            assert str(p) in str(exc)
        else:
            assert P.ndim == 3 and P.shape[1:] == (4, 4) and np.all(np.isfinite(P))


def test_real_ground_truth(kitti_root):
    P = read_kitti_poses(kitti_root / "poses" / "00.txt")
    assert P.shape == (4541, 4, 4)
    np.testing.assert_allclose(P[0], np.eye(4), atol=1e-9)
