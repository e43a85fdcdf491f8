"""What a robot knows of its surroundings, and Eq. 9's crash cost.

``Knowledge`` judges points on Python floats; these tests hold it to the numpy form it
replaced (``ArrayKnowledge``), value for value, because the study's runs must not change
by a bit when the judging gets faster: the same obstacle points from the same sonar
returns, and the same verdicts on the box, the peers and the obstacles.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.search.evaluation import SignalHistory, evaluation, fitness
from firmware_py.search.knowledge import Knowledge
from firmware_py.search.types import SearchParams

BEAMS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64
)
SIZE = (100.0, 80.0, 60.0)


class ArrayKnowledge:
    """The reference: the judging as first written, on numpy arrays."""

    def __init__(self, world_size_m, robot_radius_m):
        self.size = np.asarray(world_size_m, dtype=np.float64)
        self.radius = robot_radius_m
        self.keys = set()
        self.points = []
        self.peers = {}

    def add_sonar(self, position, yaw_rad, ranges, max_m):
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        for beam, r in zip(BEAMS, ranges, strict=True):
            if not 0.0 < r < max_m:
                continue
            p = position + rot @ beam * (r + self.radius)
            if np.any(p <= 0.5) or np.any(p >= self.size - 0.5):
                continue
            key = tuple(int(v) for v in np.floor(p / 0.5))
            if key not in self.keys:
                self.keys.add(key)
                self.points.append(p)

    def add_peer(self, robot_id, t, position):
        self.peers[robot_id] = (t, np.asarray(position, dtype=np.float64))

    def inside(self, p):
        r = self.radius
        return bool(np.all(p >= r) and np.all(p <= self.size - r))

    def clamp(self, p):
        return np.clip(p, self.radius, self.size - self.radius)

    def obstacle_near(self, p, margin_m):
        if not self.points:
            return False
        pts = np.array(self.points)
        return bool(np.min(np.sum((pts - p) ** 2, axis=1)) < margin_m**2)

    def peer_near(self, p, t, margin_m, max_age_s):
        return any(
            t - tp <= max_age_s and float(np.sum((q - p) ** 2)) < margin_m**2
            for tp, q in self.peers.values()
        )

    def crash_cost(self, p, t, margin_m, peer_age_s):
        return (
            int(self.obstacle_near(p, margin_m))
            + int(self.peer_near(p, t, margin_m, peer_age_s))
            + int(not self.inside(p))
        )


def pair():
    return Knowledge(SIZE, 0.125), ArrayKnowledge(SIZE, 0.125)


def same_points(know: Knowledge, ref: ArrayKnowledge) -> bool:
    got = know.obstacle_points
    return len(got) == len(ref.points) and np.array_equal(got, np.array(ref.points).reshape(-1, 3))


def test_sonar_returns_become_the_same_obstacle_points():
    rng = np.random.default_rng(11)
    know, ref = pair()
    for _ in range(2000):
        p = rng.uniform(-2, 102, 3)
        yaw = float(rng.choice([0.0, math.pi / 2, -math.pi, rng.uniform(-4, 4)]))
        ranges = tuple(rng.choice([rng.uniform(0, 12), 10.0, 0.0, 3]) for _ in range(6))
        if rng.random() < 0.5:
            ranges = tuple(np.array(ranges))  # the study passes numpy floats
        know.add_sonar(p, yaw, ranges, 10.0)
        ref.add_sonar(p, yaw, ranges, 10.0)
    assert len(ref.points) > 1000 and same_points(know, ref)


def test_sonar_wants_six_ranges_and_a_finite_position():
    know, ref = pair()
    for k in (know, ref):  # both take the six beams, then object to the seventh range
        with pytest.raises(ValueError):
            k.add_sonar(np.array([50.0, 40.0, 30.0]), 0.0, (1.0,) * 7, 10.0)
        with pytest.raises(ValueError):
            k.add_sonar(np.array([np.nan, 40.0, 30.0]), 0.0, (1.0,) * 6, 10.0)
        k.add_sonar(np.array([np.nan, 40.0, 30.0]), 0.0, (10.0,) * 6, 10.0)  # no returns
    assert same_points(know, ref) and len(ref.points) == 6
    know, _ = pair()
    know.add_sonar([50.0, 40.0, 30.0], 0.0, (2, 10, 10, 10, 10, 10), 10)  # a list, ints
    assert np.array_equal(know.obstacle_points, [[52.125, 40.0, 30.0]])


coords = st.floats(-1.0, 101.0, allow_nan=False)
edges = st.sampled_from([0.125, 0.12499999999999999, 79.875, 59.875, 99.875, 99.87500000000001])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(coords, edges), min_size=3, max_size=3), st.floats(0.0, 5.0))
def test_inside_clamp_and_crash_cost_are_the_array_forms(xyz, margin):
    know, ref = pair()
    rng = np.random.default_rng(int(abs(xyz[0]) * 1000))
    for rid in range(1, 6):
        q = np.array(xyz) + rng.normal(0, margin + 0.5, 3)
        t = float(rng.uniform(0, 100))
        know.add_peer(rid, t, q)
        ref.add_peer(rid, t, q)
    for _ in range(3):
        pos = np.array(xyz) + rng.normal(0, 3, 3)
        ranges = tuple(rng.uniform(0, 12, 6))
        know.add_sonar(pos, 0.0, ranges, 10.0)
        ref.add_sonar(pos, 0.0, ranges, 10.0)
    p = np.array(xyz)
    assert know.inside(p) == ref.inside(p)
    assert know.inside(list(xyz)) == ref.inside(p)
    assert np.array_equal(know.clamp(p), ref.clamp(p))
    assert know.clamp(p).dtype == np.float64
    for t in (0.0, 50.0, 150.0):
        assert know.peer_near(p, t, margin, 60.0) == ref.peer_near(p, t, margin, 60.0)
        assert know.crash_cost(p, t, margin, 60.0) == ref.crash_cost(p, t, margin, 60.0)
    assert know.obstacle_near(p, margin) == ref.obstacle_near(p, margin)


def test_a_peer_exactly_at_the_margin_is_not_near_and_nan_is_never_near():
    know, ref = pair()
    know.add_peer(2, 0.0, np.array([53.0, 40.0, 30.0]))
    ref.add_peer(2, 0.0, np.array([53.0, 40.0, 30.0]))
    for p in ([50.0, 40.0, 30.0], [50.0000001, 40.0, 30.0], [np.nan, 40.0, 30.0]):
        p = np.array(p)
        assert know.peer_near(p, 0.0, 3.0, 60.0) == ref.peer_near(p, 0.0, 3.0, 60.0)
    assert not know.peer_near(np.array([50.0, 40.0, 30.0]), 0.0, 3.0, 60.0)
    assert know.peer_near(np.array([50.0000001, 40.0, 30.0]), 0.0, 3.0, 60.0)
    assert not know.peer_near(np.array([51.0, 40.0, 30.0]), 61.0, 3.0, 60.0)  # too old


def test_clamp_and_inside_keep_nan_as_numpy_does():
    know, ref = pair()
    p = np.array([np.nan, -3.0, 200.0])
    assert np.array_equal(know.clamp(p), ref.clamp(p), equal_nan=True)
    assert not know.inside(p)
    assert np.array_equal(know.clamp(np.array([5, 200, -1])), [5.0, 79.875, 0.125])


def reference_predict(buf, latest, p):
    """SignalHistory.predict as first written: a plane fitted at every call."""
    if len(buf) < 4:
        return latest
    pos = np.array([q for q, _ in buf])
    s = np.array([v for _, v in buf])
    if np.ptp(s) == 0.0:
        return latest
    a = np.hstack([np.ones((len(pos), 1)), pos - pos[-1]])
    coef, _, rank, _ = np.linalg.lstsq(a, s, rcond=None)
    if rank < 4:
        return latest
    return float(s[-1] + coef[1:] @ (p - pos[-1]))


def test_signal_history_predicts_as_a_fresh_fit_would():
    rng = np.random.default_rng(5)
    hist = SignalHistory(size=8, spacing_m=1.0)
    buf = []
    p = np.array([50.0, 50.0, 50.0])
    for step in range(400):
        p = p + rng.normal(0, 0.8, 3) * (step % 50 > 3)  # now and then standing still
        s = float(rng.choice([3.0, rng.uniform(0, 10)]))  # flat stretches too
        if not buf or np.linalg.norm(buf[-1][0] - p) >= 1.0:
            buf = [*buf, (p.copy(), s)][-8:]
        hist.add(p, s)
        for _ in range(3):
            q = p + rng.normal(0, 5, 3)
            assert hist.predict(q) == reference_predict(buf, s, q)
        if step % 97 == 96:
            hist.clear()
            buf = []
    flat = SignalHistory()
    for x in range(6):
        flat.add(np.array([x, 0.0, 0.0]), float(x))  # on one line: rank < 4
    assert flat.predict(np.array([9.0, 9.0, 9.0])) == 5.0


def test_a_nan_position_is_never_far_enough_to_be_kept():
    hist = SignalHistory()
    hist.add(np.array([0.0, 0.0, 0.0]), 1.0)
    hist.add(np.array([np.nan, 0.0, 0.0]), 2.0)
    hist.add(np.array([5.0, 0.0, 0.0]), 3.0)
    assert len(hist._buf) == 2 and hist.latest == 3.0


def test_evaluation_and_fitness_subtract_the_crash_cost():
    know = Knowledge(SIZE, 0.125)
    prm = SearchParams()
    hist = SignalHistory()
    hist.add(np.array([50.0, 40.0, 30.0]), 7.0)
    p = np.array([50.0, 40.0, 30.0])
    assert evaluation(p, 0.0, hist, know, prm) == 7.0
    assert fitness(p, 0.0, 7.0, know, prm) == 7.0
    know.add_peer(2, 0.0, np.array([50.5, 40.0, 30.0]))
    assert evaluation(p, 0.0, hist, know, prm) == 6.0
    assert fitness(p, 0.0, 7.0, know, prm) == 6.0
    outside = np.array([-1.0, 40.0, 30.0])
    assert evaluation(outside, 0.0, hist, know, prm) == 6.0


def test_peers_are_read_only_so_the_float_copy_cannot_drift():
    know, _ = pair()
    know.add_peer(3, 1.0, [10.0, 20.0, 30.0])
    know.add_peer(3, 2.0, np.array([11.0, 20.0, 30.0]))
    t, q = know.peers[3]
    assert t == 2.0 and np.array_equal(q, [11.0, 20.0, 30.0]) and list(know.peers) == [3]
    with pytest.raises(TypeError):
        know.peers[4] = (0.0, np.zeros(3))
    assert know.peer_near(np.array([11.0, 21.0, 30.0]), 2.0, 1.5, 60.0)
    assert np.array_equal(know.peer_positions(2.0, 60.0), [[11.0, 20.0, 30.0]])
