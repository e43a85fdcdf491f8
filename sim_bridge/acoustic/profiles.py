"""Modem profiles: the figures of the acoustic modems a scenario can name.

Ranges come in UnetStack's three tiers (ProtocolChannelModel: communication, detection and
interference range; its defaults are 2000, 2500 and 3000 m, so detection = 1.25 x and
interference = 1.5 x the communication range, the ratios used here for every modem):
within the communication range a frame can be decoded; out to the detection range it is
heard (it occupies the receiver and collides) but cannot be decoded; out to the
interference range it only interferes.

The AWGN link budget with datasheet source levels says every one of these modems would
decode far beyond its rated range: real ranges are set by multipath, Doppler and
synchronisation, which the budget does not model. ``margin_db`` stands for that loss. It
is calibrated so that a full frame (``frame_bytes``) at the communication range has
``CALIBRATION_PER`` = 10 % frame error rate in the reference environment (Thorp
absorption, shipping 0.5, wind 5 m/s). Beyond the communication range frames are
``out_of_range``; inside it the PER falls off steeply, as measured modems' do.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from protocol.modems import MODEMS, ModemSpec, modem_for
from protocol.scenario.schema import MODEM_PROFILES, Acoustic
from sim_bridge.acoustic.link_budget import (
    Environment,
    LinkBudget,
    Modulation,
    required_ebn0_db,
)

DETECTION_RATIO = 1.25  # UnetStack ProtocolChannelModel defaults 2500 / 2000 m
INTERFERENCE_RATIO = 1.5  # 3000 / 2000 m
CALIBRATION_PER = 0.1
CALIBRATION_ENV = Environment()


@dataclass(frozen=True, slots=True, kw_only=True)
class ModemProfile(ModemSpec):
    """A modem as the water sees it: the robots' datasheet figures (``ModemSpec``) and the
    physics behind its range and errors."""

    centre_khz: float
    bandwidth_khz: float
    source_level_db: float  # dB re 1 uPa at 1 m
    modulation: Modulation
    comm_range_m: float
    detection_range_m: float
    interference_range_m: float
    loss: float = 0.0  # extra uniform frame loss (the scenario's acoustic.loss)
    sound_speed_m_s: float | None = None  # None: Mackenzie (1981) from the water
    margin_db: float = 0.0  # implementation loss; see calibrated()
    source: str = ""  # where the figures come from

    def budget(self, env: Environment | None = None) -> LinkBudget:
        return LinkBudget(
            source_level_db=self.source_level_db,
            centre_khz=self.centre_khz,
            bandwidth_khz=self.bandwidth_khz,
            bitrate_bps=self.bitrate_bps,
            modulation=self.modulation,
            margin_db=self.margin_db,
            env=env,
        )


def calibrated(p: ModemProfile) -> ModemProfile:
    """The profile with margin_db set so a full frame at comm range has CALIBRATION_PER."""
    if p.modulation == "none" or math.isinf(p.comm_range_m):
        return dataclasses.replace(p, margin_db=0.0)
    bits = 8 * p.frame_bytes
    ber = -math.expm1(math.log1p(-CALIBRATION_PER) / bits)  # 1 - (1 - PER)^(1/bits)
    raw = dataclasses.replace(p, margin_db=0.0).budget(CALIBRATION_ENV)
    margin = raw.ebn0_db(p.comm_range_m) - required_ebn0_db(p.modulation, ber)
    return dataclasses.replace(p, margin_db=margin)


def _tiers(comm_m: float) -> dict[str, float]:
    return {
        "comm_range_m": comm_m,
        "detection_range_m": DETECTION_RATIO * comm_m,
        "interference_range_m": INTERFERENCE_RATIO * comm_m,
    }


def _datasheet(spec: ModemSpec) -> dict[str, object]:
    """The robots' figures for a modem, as keywords of a profile."""
    return {f.name: getattr(spec, f.name) for f in dataclasses.fields(ModemSpec)}


_UNET = "range tiers: UnetStack ProtocolChannelModel ratios (1 : 1.25 : 1.5)"

PROFILES: dict[str, ModemProfile] = {
    p.name: calibrated(p)
    for p in (
        ModemProfile(
            **_datasheet(MODEMS["ideal"]),
            centre_khz=25.0,
            bandwidth_khz=5.0,
            source_level_db=0.0,
            modulation="none",
            **_tiers(math.inf),
            source=(
                "for debugging: infinite bit rate (zero airtime), no loss, no range limit, "
                "no collisions, full duplex; only the propagation delay range / c remains"
            ),
        ),
        ModemProfile(
            **_datasheet(MODEMS["micron"]),
            centre_khz=22.0,
            bandwidth_khz=4.0,
            source_level_db=169.0,
            modulation="fsk",
            **_tiers(500.0),
            source=(
                "Tritech Micron Data Modem, product manual 0630-SOM-00001: 40 bit/s, up to "
                "500 m horizontal (150 m vertical), chirp spread spectrum swept 20-24 kHz "
                "(datasheet band 20-28 kHz), half duplex; it streams bytes, so frame_bytes is "
                "our largest frame; source level 169 dB and preamble 0.5 s are class figures, "
                "approximate; modulation modelled as non-coherent binary FSK; " + _UNET
            ),
        ),
        ModemProfile(
            **_datasheet(MODEMS["micromodem-rate0"]),
            centre_khz=25.0,
            bandwidth_khz=4.0,
            source_level_db=185.0,
            modulation="fsk",
            **_tiers(3000.0),
            source=(
                "WHOI Micro-Modem rate 0 (Freitag et al., 'The WHOI Micro-Modem', OCEANS 2005): "
                "FH-FSK at 80 bit/s, one 32-byte frame per packet (Goby MMDriver PACKET_SIZE), "
                "25 kHz band about 4 kHz wide; range 3 km of the 'a few km' class, source "
                "level 185 dB and preamble 0.5 s approximate; " + _UNET
            ),
        ),
        ModemProfile(
            **_datasheet(MODEMS["micromodem-psk6"]),
            centre_khz=25.0,
            bandwidth_khz=5.0,
            source_level_db=185.0,
            modulation="bpsk",
            **_tiers(2000.0),
            source=(
                "WHOI Micro-Modem coherent PSK at a low rate: about 490 bit/s (the issue's "
                "figure) with 32-byte frames in the 25 kHz band, 5 kHz wide; range 2 km, "
                "source level 185 dB and preamble 1.0 s (PSK probe and equaliser training) "
                "approximate; modelled as coherent BPSK; " + _UNET
            ),
        ),
        ModemProfile(
            **_datasheet(MODEMS["nanomodem"]),
            centre_khz=28.0,
            bandwidth_khz=8.0,
            source_level_db=168.0,
            modulation="fsk",
            **_tiers(2000.0),
            source=(
                "Newcastle University NanoModem v3 (USMART, research.ncl.ac.uk/usmart, Oct "
                "2018; Sherlock et al., Electronics 11(9) 1446, 2022): 640 bit/s raw, messages "
                "up to 64 bytes, 24-32 kHz, source level ~168 dB, range > 2 km; spread-spectrum "
                "M-ary orthogonal signalling, modelled as binary non-coherent orthogonal (FSK) "
                "signalling; preamble 0.2 s approximate; " + _UNET
            ),
        ),
        ModemProfile(
            **_datasheet(MODEMS["s2c"]),
            centre_khz=26.0,
            bandwidth_khz=16.0,
            source_level_db=185.0,
            modulation="qpsk",
            **_tiers(3500.0),
            source=(
                "EvoLogics S2C R 18/34 class: 18-34 kHz, up to 13.9 kbit/s, 3500 m; "
                "frame_bytes is the 64-byte instant-message limit; source level 185 dB and "
                "preamble 0.1 s approximate; sweep-spread carrier modelled as coherent QPSK; "
                + _UNET
            ),
        ),
    )
}
assert tuple(PROFILES) == MODEM_PROFILES


def profile_for(acoustic: Acoustic | None) -> ModemProfile:
    """The scenario's modem: its named profile with the [acoustic] overrides applied.

    No [acoustic] table means the ideal profile. ``range_m`` sets the communication range
    (detection and interference keep their ratios) and recalibrates the margin, so the
    PER waterfall moves with it; ``bitrate_bps`` and ``frame_bytes`` keep the margin, so a
    faster modem loses Eb/N0 as a real one does.
    """
    if acoustic is None:
        return PROFILES["ideal"]
    spec = modem_for(acoustic)  # the datasheet's overrides, as the robots apply them
    changes = _datasheet(spec)
    changes.update(
        (name, value)
        for name, value in (("loss", acoustic.loss), ("sound_speed_m_s", acoustic.sound_speed_m_s))
        if value is not None
    )
    if acoustic.range_m is not None:
        changes.update(_tiers(acoustic.range_m))
    p = dataclasses.replace(PROFILES[acoustic.profile], **changes)  # type: ignore[arg-type]
    return calibrated(p) if acoustic.range_m is not None else p
