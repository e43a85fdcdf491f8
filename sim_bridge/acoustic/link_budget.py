"""The passive-sonar link budget of one acoustic link: SNR, bit and frame error rates.

Every level is in dB (pressure re 1 uPa, distances in metres, frequencies in kHz):

- Transmission loss (Urick, "Principles of Underwater Sound", 3rd ed. 1983, ch. 5;
  Stojanovic 2007): ``TL(d) = k 10 log10(d / 1 m) + alpha(f) d / 1000``, with
  spreading factor k (1 cylindrical, 2 spherical, 1.5 "practical") and absorption
  alpha in dB/km. Distances under 1 m count as 1 m (the source level's reference).
- Absorption, Thorp (W. H. Thorp, "Analytic description of the low-frequency attenuation
  coefficient", J. Acoust. Soc. Am. 42(1), 270, 1967), in the form Stojanovic gives:
  ``alpha = 0.11 f^2/(1+f^2) + 44 f^2/(4100+f^2) + 2.75e-4 f^2 + 0.003`` dB/km.
- Absorption, Francois & Garrison (R. E. Francois, G. R. Garrison, "Sound absorption based
  on ocean measurements", J. Acoust. Soc. Am. 72(3) 896-907 and 72(6) 1879-1890, 1982):
  boric acid, magnesium sulphate and pure-water terms, with temperature, salinity, depth
  and pH (see ``francois_garrison_db_per_km``).
- Ambient noise, the empirical spectra of Coates (1990) as given by M. Stojanovic, "On the
  relationship between capacity and distance in an underwater acoustic communication
  channel", ACM SIGMOBILE MC2R 11(4), 34-43, 2007 (dB re 1 uPa^2/Hz, f in kHz):
  turbulence ``17 - 30 log f``; shipping (activity s in 0..1)
  ``40 + 20 (s - 0.5) + 26 log f - 60 log(f + 0.03)``; wind (w m/s)
  ``50 + 7.5 sqrt(w) + 20 log f - 40 log(f + 0.4)``; thermal ``-15 + 20 log f``. The four are
  added as powers and integrated over the band: ``NL = 10 log10(integral N(f) df)``.
- ``SNR = SL - TL - NL + DI - margin`` (directivity index DI = 0, omnidirectional
  transducers). ``margin`` is the implementation loss that the AWGN formulas leave out
  (multipath, Doppler, synchronisation, coding); ``profiles.py`` calibrates it.
- ``Eb/N0 = SNR B / R`` (linear; bandwidth B in Hz, bit rate R in bit/s).
- Bit error rate in AWGN (J. G. Proakis, "Digital Communications", 4th ed., ch. 5):
  non-coherent binary FSK (any binary orthogonal signalling) ``0.5 exp(-Eb/N0 / 2)``;
  coherent BPSK and Gray-coded QPSK ``Q(sqrt(2 Eb/N0)) = 0.5 erfc(sqrt(Eb/N0))``.
- Frame error rate, independent bit errors: ``PER = 1 - (1 - BER)^bits``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

Modulation = Literal["none", "fsk", "bpsk", "qpsk"]
MODULATIONS: tuple[str, ...] = ("none", "fsk", "bpsk", "qpsk")
Absorption = Literal["thorp", "francois-garrison"]

_NOISE_POINTS = 257  # trapezoid nodes across the band


def thorp_db_per_km(f_khz: float) -> float:
    """Thorp (1967) absorption in dB/km; valid above a few hundred Hz."""
    f2 = f_khz * f_khz
    return 0.11 * f2 / (1.0 + f2) + 44.0 * f2 / (4100.0 + f2) + 2.75e-4 * f2 + 0.003


def francois_garrison_db_per_km(
    f_khz: float,
    temperature_c: float,
    salinity_ppt: float,
    depth_m: float,
    ph: float = 8.0,
) -> float:
    """Francois & Garrison (1982) absorption in dB/km.

    alpha = A1 P1 f1 f^2 / (f1^2 + f^2)      boric acid
          + A2 P2 f2 f^2 / (f2^2 + f^2)      magnesium sulphate
          + A3 P3 f^2                        pure water
    with c = 1412 + 3.21 T + 1.19 S + 0.0167 D (the paper's own sound speed), T_K = 273 + T,
    A1 = 8.86 / c 10^(0.78 pH - 5), P1 = 1, f1 = 2.8 sqrt(S/35) 10^(4 - 1245/T_K);
    A2 = 21.44 S / c (1 + 0.025 T), P2 = 1 - 1.37e-4 D + 6.2e-9 D^2,
    f2 = 8.17 10^(8 - 1990/T_K) / (1 + 0.0018 (S - 35));
    A3 = 4.937e-4 - 2.59e-5 T + 9.11e-7 T^2 - 1.50e-8 T^3 (T <= 20 degC) or
         3.964e-4 - 1.146e-5 T + 1.45e-7 T^2 - 6.5e-10 T^3 (T > 20 degC),
    P3 = 1 - 3.83e-5 D + 4.9e-10 D^2. Fitted to ocean measurements (roughly -2 to 22 degC,
    30 to 35 ppt); extrapolated outside them, not refused.
    """
    t, s, d, f2 = temperature_c, salinity_ppt, depth_m, f_khz * f_khz
    c = 1412.0 + 3.21 * t + 1.19 * s + 0.0167 * d
    tk = 273.0 + t
    a1 = 8.86 / c * 10.0 ** (0.78 * ph - 5.0)
    f1 = 2.8 * math.sqrt(s / 35.0) * 10.0 ** (4.0 - 1245.0 / tk)
    a2 = 21.44 * s / c * (1.0 + 0.025 * t)
    p2 = 1.0 - 1.37e-4 * d + 6.2e-9 * d * d
    f2r = 8.17 * 10.0 ** (8.0 - 1990.0 / tk) / (1.0 + 0.0018 * (s - 35.0))
    if t <= 20.0:
        a3 = 4.937e-4 - 2.59e-5 * t + 9.11e-7 * t**2 - 1.50e-8 * t**3
    else:
        a3 = 3.964e-4 - 1.146e-5 * t + 1.45e-7 * t**2 - 6.5e-10 * t**3
    p3 = 1.0 - 3.83e-5 * d + 4.9e-10 * d * d
    boric = a1 * f1 * f2 / (f1 * f1 + f2)
    mgso4 = a2 * p2 * f2r * f2 / (f2r * f2r + f2)
    return boric + mgso4 + a3 * p3 * f2


def transmission_loss_db(d_m: float, alpha_db_per_km: float, k: float = 1.5) -> float:
    """Spreading plus absorption loss over d metres (Urick; Stojanovic 2007)."""
    d = max(d_m, 1.0)
    return k * 10.0 * math.log10(d) + alpha_db_per_km * d / 1000.0


def noise_psd_db(f_khz: float, shipping: float = 0.5, wind_m_s: float = 5.0) -> float:
    """Ambient noise spectral level, dB re 1 uPa^2/Hz (Coates 1990, after Stojanovic 2007)."""
    lf = math.log10(f_khz)
    turbulence = 17.0 - 30.0 * lf
    ships = 40.0 + 20.0 * (shipping - 0.5) + 26.0 * lf - 60.0 * math.log10(f_khz + 0.03)
    wind = 50.0 + 7.5 * math.sqrt(wind_m_s) + 20.0 * lf - 40.0 * math.log10(f_khz + 0.4)
    thermal = -15.0 + 20.0 * lf
    return 10.0 * math.log10(sum(10.0 ** (x / 10.0) for x in (turbulence, ships, wind, thermal)))


def band_noise_db(
    f_lo_khz: float, f_hi_khz: float, shipping: float = 0.5, wind_m_s: float = 5.0
) -> float:
    """Noise level in the band, dB re 1 uPa^2: the spectrum integrated over f_lo..f_hi."""
    f = np.linspace(f_lo_khz, f_hi_khz, _NOISE_POINTS)
    psd = np.array([10.0 ** (noise_psd_db(x, shipping, wind_m_s) / 10.0) for x in f])
    power = float(np.sum((psd[1:] + psd[:-1]) * np.diff(f)) * 0.5 * 1000.0)  # df in Hz
    return 10.0 * math.log10(power)


def bit_error_rate(modulation: str, ebn0: float) -> float:
    """BER in AWGN at Eb/N0 (linear) for the modulation (Proakis, ch. 5)."""
    if modulation == "none":
        return 0.0
    if modulation == "fsk":
        return 0.5 * math.exp(-0.5 * ebn0)
    if modulation in ("bpsk", "qpsk"):
        return 0.5 * math.erfc(math.sqrt(ebn0))
    raise ValueError(f"unknown modulation {modulation!r}; one of {', '.join(MODULATIONS)}")


def frame_error_rate(ber: float, bits: int) -> float:
    """PER = 1 - (1 - BER)^bits, computed without cancellation for tiny BER."""
    if ber <= 0.0:
        return 0.0
    if ber >= 1.0:
        return 1.0
    return -math.expm1(bits * math.log1p(-ber))


@dataclass(frozen=True, slots=True)
class Environment:
    """The water and the noise the link budget sees."""

    temperature_c: float = 15.0
    salinity_ppt: float = 35.0
    depth_m: float = 50.0  # for Francois-Garrison's pressure terms
    ph: float = 8.0
    shipping: float = 0.5  # Stojanovic's shipping activity, 0..1
    wind_m_s: float = 5.0
    spreading_k: float = 1.5
    absorption: Absorption = "thorp"


class LinkBudget:
    """SNR, BER and PER against distance for one modem in one environment.

    The noise level and the absorption are computed once; ``snr_db`` and ``per`` are
    plain scalar maths, cheap enough to call per frame.
    """

    def __init__(
        self,
        *,
        source_level_db: float,
        centre_khz: float,
        bandwidth_khz: float,
        bitrate_bps: float,
        modulation: str,
        margin_db: float = 0.0,
        env: Environment | None = None,
    ) -> None:
        if modulation not in MODULATIONS:
            raise ValueError(f"unknown modulation {modulation!r}; one of {', '.join(MODULATIONS)}")
        self.env = env = env or Environment()
        self.modulation = modulation
        self.source_level_db = source_level_db
        self.margin_db = margin_db
        self.k = env.spreading_k
        if modulation == "none":
            self.alpha_db_per_km = 0.0
            self.noise_db = -math.inf
            self.bandwidth_to_rate_db = 0.0
            return
        if env.absorption == "thorp":
            self.alpha_db_per_km = thorp_db_per_km(centre_khz)
        elif env.absorption == "francois-garrison":
            self.alpha_db_per_km = francois_garrison_db_per_km(
                centre_khz, env.temperature_c, env.salinity_ppt, env.depth_m, env.ph
            )
        else:
            raise ValueError(f"unknown absorption model {env.absorption!r}")
        half = bandwidth_khz / 2.0
        self.noise_db = band_noise_db(
            centre_khz - half, centre_khz + half, env.shipping, env.wind_m_s
        )
        self.bandwidth_to_rate_db = 10.0 * math.log10(bandwidth_khz * 1000.0 / bitrate_bps)

    def tl_db(self, d_m: float) -> float:
        return transmission_loss_db(d_m, self.alpha_db_per_km, self.k)

    def snr_db(self, d_m: float) -> float:
        """SNR in the band at d metres, implementation margin taken off."""
        if self.modulation == "none":
            return math.inf
        return self.source_level_db - self.tl_db(d_m) - self.noise_db - self.margin_db

    def ebn0_db(self, d_m: float) -> float:
        return self.snr_db(d_m) + self.bandwidth_to_rate_db

    def ber(self, d_m: float) -> float:
        if self.modulation == "none":
            return 0.0
        return bit_error_rate(self.modulation, 10.0 ** (self.ebn0_db(d_m) / 10.0))

    def per(self, d_m: float, bits: int) -> float:
        """Probability that a frame of this many bits has at least one bit error."""
        return frame_error_rate(self.ber(d_m), bits)


def required_ebn0_db(modulation: str, ber: float) -> float:
    """The Eb/N0 (dB) at which the modulation's BER falls to ``ber`` (bisection)."""
    lo, hi = -30.0, 60.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if bit_error_rate(modulation, 10.0 ** (mid / 10.0)) > ber:
            lo = mid
        else:
            hi = mid
    return hi
