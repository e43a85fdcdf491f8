"""What a robot's acoustic modem is: the datasheet figures it plans its traffic with.

One ``ModemSpec`` per modem a scenario can name (``[acoustic] profile``), with the
scenario's overrides applied by ``modem_for``. The channel model
(``sim_bridge/acoustic/profiles.py``) adds the water's side (source level, band, ranges)
to these same figures, so the robots and the water never disagree on a bit rate.

The deployment plan (``ModemPlan``) is here too, as both the channel, which keeps the
TDMA slots, and the brain, which sizes its timeouts and its offered load to the channel,
need the same one: a slot holds one full frame, its preamble, the longest propagation
across the world and a guard; a cycle is one slot per robot of the roster, robot k of the
roster (in order) owning slot k.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from protocol.acoustic import MAX_FRAME_BYTES
from protocol.scenario.schema import MODEM_PROFILES, Acoustic, Mac

TDMA_GUARD_S = 0.1  # clock skew and turnaround between one slot and the next
# The plan's sound speed: slower than any water a robot swims in (fresh water at 0 degC is
# about 1403 m/s), so the longest propagation it plans for is never an underestimate.
PLAN_SOUND_SPEED_M_S = 1400.0


@dataclass(frozen=True, slots=True, kw_only=True)
class ModemSpec:
    name: str
    bitrate_bps: float
    frame_bytes: int  # the longest frame the modem accepts
    preamble_s: float  # acquisition signal and turnaround guard, added to every frame
    half_duplex: bool = True  # a modem that is transmitting hears nothing
    mac: Mac = "tdma"  # the MAC that delivers on every real modem (README: "The MAC per modem")
    tdma_slot_s: float | None = None  # None: the plan's (see ModemPlan)

    def airtime_s(self, nbytes: int) -> float:
        """How long a frame of nbytes occupies the modem: preamble + 8 n / R."""
        return self.preamble_s + 8.0 * nbytes / self.bitrate_bps


MODEMS: dict[str, ModemSpec] = {
    s.name: s
    for s in (
        ModemSpec(name="ideal", bitrate_bps=math.inf, frame_bytes=4096, preamble_s=0.0,
                  half_duplex=False, mac="aloha"),  # no airtime: nothing to share
        ModemSpec(name="micron", bitrate_bps=40.0, frame_bytes=MAX_FRAME_BYTES, preamble_s=0.5),
        ModemSpec(name="micromodem-rate0", bitrate_bps=80.0, frame_bytes=32, preamble_s=0.5),
        ModemSpec(name="micromodem-psk6", bitrate_bps=490.0, frame_bytes=32, preamble_s=1.0),
        ModemSpec(name="nanomodem", bitrate_bps=640.0, frame_bytes=64, preamble_s=0.2),
        ModemSpec(name="s2c", bitrate_bps=13900.0, frame_bytes=64, preamble_s=0.1),
    )
}  # fmt: skip
assert tuple(MODEMS) == MODEM_PROFILES


def modem_for(acoustic: Acoustic | None) -> ModemSpec:
    """The scenario's modem as its robots know it: the named spec with the ``[acoustic]``
    overrides that a datasheet covers (bit rate, frame size, preamble, MAC). No
    ``[acoustic]`` table means the ideal modem."""
    if acoustic is None:
        return MODEMS["ideal"]
    try:
        spec = MODEMS[acoustic.profile]
    except KeyError:
        raise ValueError(f"unknown modem profile {acoustic.profile!r}") from None
    changes = {
        name: value
        for name, value in (
            ("bitrate_bps", acoustic.bitrate_bps),
            ("frame_bytes", acoustic.frame_bytes),
            ("preamble_s", acoustic.preamble_s),
            ("mac", acoustic.mac),
        )
        if value is not None
    }
    return dataclasses.replace(spec, **changes)  # type: ignore[arg-type]


@dataclass(frozen=True, slots=True)
class ModemPlan:
    """The channel as the whole roster shares it: ``slot_s`` per robot, ``robots`` slots a
    cycle, and what one robot may offer of it."""

    spec: ModemSpec
    robots: int
    reach_s: float  # the longest propagation across the world at the plan's sound speed
    slot_s: float

    @classmethod
    def of(
        cls, spec: ModemSpec, robots: int, world_size_m: tuple[float, float, float]
    ) -> ModemPlan:
        reach_s = math.hypot(*world_size_m) / PLAN_SOUND_SPEED_M_S
        slot = spec.tdma_slot_s or spec.airtime_s(spec.frame_bytes) + reach_s + TDMA_GUARD_S
        return cls(spec, robots, reach_s, slot)

    @property
    def cycle_s(self) -> float:
        """Every robot's turn once: under TDMA the cycle of the slots; under any MAC the
        least time in which each robot can have sent one full frame."""
        return self.slot_s * self.robots

    @property
    def frame_interval_s(self) -> float:
        """The least time between one robot's frames so that it offers no more than its
        share: one frame a cycle where the MAC keeps frames apart (TDMA, CSMA), one every
        two cycles under ALOHA, whose throughput peaks at an offered load of one half.
        Zero for a modem with no airtime (the ideal one): nothing to share."""
        if self.spec.airtime_s(self.spec.frame_bytes) == 0.0:
            return 0.0
        return self.cycle_s * (2.0 if self.spec.mac == "aloha" else 1.0)

    def slot_begin(self, slot: int, t: float) -> float:
        """When ``slot`` begins in the cycle that holds time t."""
        return math.floor(t / self.cycle_s) * self.cycle_s + slot * self.slot_s

    def tdma_start(self, slot: int, now: float, airtime_s: float, reach_s: float) -> float:
        """The earliest time from ``now`` at which a frame of ``airtime_s`` can go in
        ``slot`` and have arrived ``reach_s`` later, before the slot ends."""
        begin = self.slot_begin(slot, now)
        if now < begin - 1e-9:
            return begin
        if now + airtime_s + reach_s <= begin + self.slot_s + 1e-9:
            return now
        return begin + self.cycle_s
