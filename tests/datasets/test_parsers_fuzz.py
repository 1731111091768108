"""Fuzzing the calibration, times and timestamp parsers: no input crashes them; each bad
input is an InputError naming the file."""
from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kitti_layout import calib_text
from hybrid_vo.datasets.calib import read_odometry_calib, read_raw_calib
from hybrid_vo.datasets.imageio import read_times
from hybrid_vo.datasets.kitti_raw import parse_timestamps
from hybrid_vo.errors import InputError

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def mutations():
    """Real-looking calibration text with random edits (cut, duplicated, garbled)."""
    base = calib_text()
    return st.tuples(st.integers(0, len(base)), st.integers(0, len(base)),
                     st.sampled_from(["", "x", "nan", ":", "\n", " 1e400", "P2: 1", "Tr: ", "\x00", "é"])) \
        .map(lambda t: base[: min(t[0], t[1])] + t[2] + base[max(t[0], t[1]):])


def check(fn, path):
    try:
        out = fn(path)
    except InputError as exc:
        assert str(path) in str(exc) or exc.path is not None
        return None
    return out


@FUZZ
@given(st.one_of(mutations(), st.text(max_size=200)))
def test_fuzz_odometry_calib(tmp_path, text):
    p = tmp_path / "calib.txt"
    p.write_bytes(text.encode("utf-8", "surrogatepass"))
    c = check(read_odometry_calib, p)
    if c is not None:
        assert all(np.all(np.isfinite(P)) and P.shape == (3, 4) for P in c.P.values())


@FUZZ
@given(st.text(max_size=200))
def test_fuzz_raw_calib(tmp_path, text):
    (tmp_path / "calib_cam_to_cam.txt").write_bytes(text.encode("utf-8", "surrogatepass"))
    c = check(lambda _: read_raw_calib(tmp_path), tmp_path / "calib_cam_to_cam.txt")
    if c is not None:
        assert c.P and all(np.all(np.isfinite(P)) and P.shape == (3, 4) for P in c.P.values())
        assert all(w >= 1 and h >= 1 for w, h in c.S_rect.values())


@FUZZ
@given(st.one_of(st.text(max_size=200), st.lists(st.floats(allow_nan=True), max_size=20).map(
    lambda xs: "\n".join(repr(x) for x in xs))))
def test_fuzz_times(tmp_path, text):
    p = tmp_path / "times.txt"
    p.write_bytes(text.encode("utf-8", "surrogatepass"))
    t = check(read_times, p)
    if t is not None:
        assert np.all(np.isfinite(t)) and np.all(np.diff(t) >= 0)


@FUZZ
@given(st.one_of(st.text(max_size=120), st.datetimes().map(lambda d: d.strftime("%Y-%m-%d %H:%M:%S.%f"))))
def test_fuzz_raw_timestamps(tmp_path, text):
    p = tmp_path / "timestamps.txt"
    p.write_bytes(text.encode("utf-8", "surrogatepass"))
    t = check(parse_timestamps, p)
    if t is not None:
        assert np.all(np.isfinite(t))
