"""Properties of the water that the sensors and the acoustic emulator share."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def sound_speed_mackenzie(
    temperature_c: ArrayLike, salinity_ppt: ArrayLike, depth_m: ArrayLike
) -> NDArray[np.float64] | float:
    """Speed of sound in sea water, m/s (element-wise).

    K. V. Mackenzie, "Nine-term equation for sound speed in the oceans", J. Acoust. Soc.
    Am. 70(3), 807-812 (1981):

        c = 1448.96 + 4.591 T - 5.304e-2 T^2 + 2.374e-4 T^3 + 1.340 (S - 35)
            + 1.630e-2 D + 1.675e-7 D^2 - 1.025e-2 T (S - 35) - 7.139e-13 T D^3

    Valid for temperature -2 to 30 degC, salinity 25 to 40 ppt and depth 0 to 8000 m
    (standard error 0.070 m/s); the paper's check value is c(25, 35, 1000) = 1550.744 m/s.
    Outside that range it is extrapolated, not refused.
    """
    t = np.asarray(temperature_c, dtype=np.float64)
    s = np.asarray(salinity_ppt, dtype=np.float64) - 35.0
    d = np.asarray(depth_m, dtype=np.float64)
    return (
        1448.96
        + 4.591 * t
        - 5.304e-2 * t**2
        + 2.374e-4 * t**3
        + 1.340 * s
        + 1.630e-2 * d
        + 1.675e-7 * d**2
        - 1.025e-2 * t * s
        - 7.139e-13 * t * d**3
    )
