"""protocol.track: a mission's track keeps its whole span in a fixed number of points."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.track import Track


def test_points_closer_than_the_period_are_not_kept():
    tr = Track(0.5, capacity=8)
    kept = [tr.add(t, (t, 0.0, 0.0)) for t in (0.0, 0.2, 0.5, 0.9, 1.0)]
    assert kept == [True, False, True, False, True]
    assert tr.t.tolist() == [0.0, 0.5, 1.0]
    assert tr.xyz[:, 0].tolist() == [0.0, 0.5, 1.0]


def test_a_full_track_halves_and_still_spans_the_whole_run():
    tr = Track(1.0, capacity=16)
    for t in np.arange(0.0, 1000.0, 0.1):
        tr.add(float(t), (float(t), 2 * float(t), -1.0))
    assert len(tr) <= 16
    assert tr.t[0] == 0.0 and tr.t[-1] > 1000.0 - 2 * tr.period_s
    assert tr.period_s == 64.0  # 1000 s in at most 16 points: six halvings
    assert np.all(np.diff(tr.t) >= tr.period_s / 2 - 1e-9)
    assert tr.xyz[:, 1].tolist() == (2 * tr.t).tolist()  # each point kept with its time


def test_its_memory_does_not_grow_with_the_run():
    tr = Track(0.5, capacity=64)
    size = tr.t.base.nbytes + tr.xyz.base.nbytes
    for t in range(100_000):
        tr.add(float(t), (1.0, 2.0, 3.0))
    assert tr.t.base.nbytes + tr.xyz.base.nbytes == size and len(tr) <= 64


def test_nearest_picks_the_closest_kept_time():
    tr = Track(1.0)
    for t in (0.0, 1.0, 2.0):
        tr.add(t, (t, 0.0, 0.0))
    assert tr.nearest(1.4) == (1.0, 0.0, 0.0)
    assert tr.nearest(1.6) == (2.0, 0.0, 0.0)
    assert tr.nearest(-5.0) == (0.0, 0.0, 0.0) and tr.nearest(50.0) == (2.0, 0.0, 0.0)
    assert Track(1.0).nearest(0.0) is None


def test_an_earlier_point_is_ignored_and_json_is_plain_lists():
    tr = Track(0.5)
    tr.add(10.0, (1.0, 2.0, 3.0))
    assert not tr.add(9.0, (0.0, 0.0, 0.0))
    assert tr.as_json() == {"t": [10.0], "xyz": [[1.0, 2.0, 3.0]]}


@pytest.mark.parametrize(("period", "capacity"), [(0.0, 8), (float("nan"), 8), (1.0, 1)])
def test_a_bad_track_is_refused(period, capacity):
    with pytest.raises(ValueError, match="Track needs"):
        Track(period, capacity)


def test_records_that_begin_a_sample_apart_keep_the_same_points_after_the_first():
    """Slots lie on a fixed grid: a listener that missed the first sample of a run (it
    began at 0.02 s, not 0.0) keeps the same points from the next slot on, through a
    halving too (with a period after the last point kept, every later point moved)."""
    times = [round(0.02 * k, 2) for k in range(5000)]
    a, b = Track(0.5, capacity=64), Track(0.5, capacity=64)
    for t in times:
        a.add(t, (t, 0.0, 0.0))
    for t in times[1:]:
        b.add(t, (t, 0.0, 0.0))
    assert a.period_s == b.period_s > 0.5  # both halved
    assert a.t[0] == 0.0 and b.t[0] == 0.02
    assert a.t[1:].tolist() == b.t[1:].tolist()
