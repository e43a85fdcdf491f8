"""The robots' instruments: noisy readings from the truth, each sensor at its own rate.

Pure: no I/O, no clock; the sim bridge calls ``SensorSuite.due`` every tick with the
truth of all robots and publishes what comes back, one ``per_robot`` Readings a robot.
Robot index i is ``sc.robots[i]``.

Conventions (frames as ``protocol.vehicle``: world NED, body FRD, Z-Y-X attitude):

- IMU specific force f = R^T (a - g) with g = (0, 0, +9.80665) m/s^2 (z down). A robot
  at rest reads (0, 0, -9.80665): the accelerometer feels what holds it up against
  gravity (buoyancy, the water), and up is -z. In free fall it would read 0.
- A bias is a constant added to every axis of its reading; noise is white, Gaussian,
  one draw per axis per reading. Attitude noise is given in degrees; angles are not
  wrapped.
- Schedule: robot i of N reads a sensor of rate r at i / (N r) + k / r, k = 0, 1, ...,
  so the robots are spread evenly over one period. A reading is due when its scheduled
  time is <= t; if a call comes more than one period late only the latest is read and
  the ones passed over are counted as skipped.
- Fix (inverted USBL): measured when due, delivered range / c later, range from the
  beacon and c from Mackenzie (1981) at the mean depth of beacon and robot. A dropout
  suppresses measurements; a fix already in flight still arrives.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import msgspec
import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocol import messages as m
from protocol.scenario import SENSOR_NAMES, Scenario, intensity
from protocol.scenario.schema import Intensity
from protocol.vehicle import GRAVITY_M_S2, rotation
from sim_bridge.world.raycast import ranges
from sim_bridge.world.water import sound_speed_mackenzie

Arr = NDArray[np.float64]
Idx = NDArray[np.intp]

_G_WORLD = np.array([0.0, 0.0, GRAVITY_M_S2])
# Sonar beams in the body frame, in the order of Sonar.ranges_m: +x, -x, +y, -y, +z, -z.
SONAR_AXES = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64
)
_EPS = 1e-9  # in periods: float noise in t never moves a reading to the next call


# a reading's field in a robot's Readings (fixes, several to a tick, go in ``fixes``)
_FIELD_OF = {m.Imu: "imu", m.Depth: "depth", m.Intensity: "intensity", m.Sonar: "sonar"}


def per_robot(clock: m.Clock, due: list[tuple[int, msgspec.Struct]], n: int) -> list[m.Readings]:
    """Each of ``n`` robots' Readings of ``clock``'s tick, from ``SensorSuite.due``'s
    (robot index, reading) pairs: one a robot, with nothing in it where nothing is due."""
    fields: list[dict[str, msgspec.Struct]] = [{} for _ in range(n)]
    fixes: list[list[m.Fix]] = [[] for _ in range(n)]
    for i, msg in due:
        if isinstance(msg, m.Fix):
            fixes[i].append(msg)
        else:
            fields[i][_FIELD_OF[type(msg)]] = msg
    return [m.Readings(clock, fixes=tuple(f), **kw) for kw, f in zip(fields, fixes, strict=True)]


def intensity_reading(s: np.ndarray, c: Intensity, rng: np.random.Generator) -> np.ndarray:
    """What the intensity sensor reads where the true signal is ``s``: log-normal fading
    (only drawn when there is some, so a scenario without it keeps its noise stream), the
    bias and additive noise, never below zero."""
    if c.fading_db:
        s = s * 10.0 ** (rng.normal(0.0, c.fading_db, s.shape) / 10.0)
    return np.maximum(s + c.bias + rng.normal(0.0, c.noise, s.shape), 0.0)


class _Truth(NamedTuple):
    position: Arr
    velocity: Arr  # no sensor reads it yet (a DVL would)
    attitude: Arr
    rates: Arr  # body
    accel: Arr  # world


Reader = Callable[[float, Idx, _Truth, np.random.Generator], Sequence[msgspec.Struct]]


@dataclass
class _Channel:
    read: Reader
    rate_hz: float
    phase_s: Arr  # (N,)
    next_k: NDArray[np.int64]  # (N,) index of the next scheduled reading
    until_s: Arr  # (N,) dropout end
    rng: np.random.Generator


class SensorSuite:
    def __init__(self, sc: Scenario, seed: int, beacon_m: ArrayLike | None = None) -> None:
        self.sc = sc
        self.n = len(sc.robots)
        size = np.asarray(sc.world.size_m, dtype=np.float64)
        self.beacon_m = (
            np.array([size[0] / 2, size[1] / 2, 0.0])
            if beacon_m is None
            else np.asarray(beacon_m, dtype=np.float64)
        )
        self._targets = np.array([t.position_m for t in sc.targets], dtype=np.float64)
        self._obst_c = np.array([o.center_m for o in sc.obstacles], dtype=np.float64)
        self._obst_r = np.array([o.radius_m for o in sc.obstacles], dtype=np.float64)
        readers: dict[str, Reader] = {
            "imu": self._imu,
            "depth": self._depth,
            "intensity": self._intensity,
            "sonar": self._sonar,
            "fix": self._fix,
        }
        streams = np.random.SeedSequence(seed).spawn(len(SENSOR_NAMES))  # one per sensor
        self._channels: dict[str, _Channel] = {}
        for name, stream in zip(SENSOR_NAMES, streams, strict=True):
            rate = getattr(sc.sensors, name).rate_hz
            self._channels[name] = _Channel(
                read=readers[name],
                rate_hz=rate,
                phase_s=np.arange(self.n) / (self.n * rate),
                next_k=np.zeros(self.n, dtype=np.int64),
                until_s=np.full(self.n, -np.inf),
                rng=np.random.default_rng(stream),
            )
        self.counters: dict[str, int] = {
            f"{name}_{what}": 0
            for name in SENSOR_NAMES
            for what in ("emitted", "skipped", "suppressed")
        }
        self._in_flight: list[tuple[float, int, int, m.Fix]] = []  # (delivery, seq, robot, fix)
        self._seq = itertools.count()

    def dropout(self, robot_index: int, sensor: str, until_t: float) -> None:
        """Suppress one robot's sensor from now until sim time until_t."""
        if sensor not in self._channels:
            raise ValueError(f"unknown sensor {sensor!r}; one of {', '.join(SENSOR_NAMES)}")
        self._channels[sensor].until_s[robot_index] = until_t

    def due(
        self,
        t: float,
        position: ArrayLike,
        velocity: ArrayLike,
        attitude: ArrayLike,
        rates: ArrayLike,
        accel: ArrayLike,
    ) -> list[tuple[int, msgspec.Struct]]:
        """(robot index, message) for every reading due at sim time t, fixes that arrive too."""
        truth = _Truth(
            *(
                np.asarray(a, dtype=np.float64).reshape(self.n, 3)
                for a in (position, velocity, attitude, rates, accel)
            )
        )
        out: list[tuple[int, msgspec.Struct]] = []
        for name, ch in self._channels.items():
            idx = self._take(name, ch, t)
            if idx.size:
                msgs = ch.read(t, idx, truth, ch.rng)
                out += zip(idx.tolist(), msgs, strict=False)  # the fix's reader: none yet
                self.counters[f"{name}_emitted"] += len(msgs)
        while self._in_flight and self._in_flight[0][0] <= t:
            _, _, i, fix = heapq.heappop(self._in_flight)
            out.append((i, fix))
            self.counters["fix_emitted"] += 1
        return out

    def _take(self, name: str, ch: _Channel, t: float) -> Idx:
        """Advance the schedule to t; the robots whose reading is due and not dropped out."""
        k = np.floor((t - ch.phase_s) * ch.rate_hz + _EPS).astype(np.int64)
        due = k >= ch.next_k
        self.counters[f"{name}_skipped"] += int(np.sum((k - ch.next_k)[due]))
        ch.next_k = np.where(due, k + 1, ch.next_k)
        off = due & (t < ch.until_s)
        self.counters[f"{name}_suppressed"] += int(np.sum(off))
        return np.flatnonzero(due & ~off)

    def _imu(self, t: float, idx: Idx, x: _Truth, rng: np.random.Generator) -> list[m.Imu]:
        c = self.sc.sensors.imu
        rot = rotation(*x.attitude[idx].T)
        f = np.einsum("nji,nj->ni", rot, x.accel[idx] - _G_WORLD)  # R^T (a - g)
        accel = f + c.accel_bias_m_s2 + rng.normal(0.0, c.accel_noise_m_s2, f.shape)
        gyro = x.rates[idx] + c.gyro_bias_rad_s + rng.normal(0.0, c.gyro_noise_rad_s, f.shape)
        att = x.attitude[idx] + rng.normal(0.0, np.radians(c.attitude_noise_deg), f.shape)
        return [
            m.Imu(t, tuple(a), tuple(g), tuple(r))
            for a, g, r in zip(accel.tolist(), gyro.tolist(), att.tolist(), strict=True)
        ]

    def _depth(self, t: float, idx: Idx, x: _Truth, rng: np.random.Generator) -> list[m.Depth]:
        c = self.sc.sensors.depth
        z = x.position[idx, 2] + c.bias_m + rng.normal(0.0, c.noise_m, idx.size)
        return [m.Depth(t, v) for v in z.tolist()]

    def _intensity(
        self, t: float, idx: Idx, x: _Truth, rng: np.random.Generator
    ) -> list[m.Intensity]:
        c = self.sc.sensors.intensity
        d = np.linalg.norm(x.position[idx, None, :] - self._targets.reshape(1, -1, 3), axis=2)
        s = intensity_reading(intensity(d, self.sc.signal).sum(axis=1), c, rng)
        return [m.Intensity(t, v) for v in s.tolist()]

    def _sonar(self, t: float, idx: Idx, x: _Truth, rng: np.random.Generator) -> list[m.Sonar]:
        c = self.sc.sensors.sonar
        beams = np.einsum("nij,bj->nbi", rotation(*x.attitude[idx].T), SONAR_AXES)
        true = ranges(
            x.position[idx],
            beams,
            self.sc.world.size_m,
            self._obst_c,
            self._obst_r,
            self.sc.robot_model.radius_m,
            c.max_range_m,
        )
        noisy = np.clip(true + c.bias_m + rng.normal(0.0, c.noise_m, true.shape), 0.0, None)
        r = np.where(true >= c.max_range_m, c.max_range_m, np.minimum(noisy, c.max_range_m))
        return [m.Sonar(t, tuple(row), c.max_range_m) for row in r.tolist()]

    def _fix(self, t: float, idx: Idx, x: _Truth, rng: np.random.Generator) -> list[m.Fix]:
        """Measure now and put the fixes in flight; ``due`` delivers them."""
        c, w = self.sc.sensors.fix, self.sc.world
        p = x.position[idx]
        measured = p + c.bias_m + rng.normal(0.0, c.noise_m, p.shape)
        speed = sound_speed_mackenzie(
            w.temperature_c, w.salinity_ppt, (p[:, 2] + self.beacon_m[2]) / 2
        )
        arrive = t + np.linalg.norm(p - self.beacon_m, axis=1) / speed
        for i, q, ta in zip(idx.tolist(), measured.tolist(), arrive.tolist(), strict=True):
            fix = m.Fix(ta, t, tuple(q), c.noise_m)
            heapq.heappush(self._in_flight, (ta, next(self._seq), i, fix))
        return []
