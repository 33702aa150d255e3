"""WGS-84 normal gravity: the local effective gravity (gravitation plus centrifugal) the IMU feels.

A constant 9.80665 m/s^2 is off by about 0.06 m/s^2 for an airliner cruising near the equator; that
error enters the alpha prediction directly (eq. 13), so the engine uses the latitude and altitude
the source gives.
"""

from __future__ import annotations

import numpy as np

#: WGS-84 constants (NIMA TR8350.2, 2000).
SEMI_MAJOR_AXIS_M = 6378137.0
FLATTENING = 1.0 / 298.257223563
EQUATORIAL_GRAVITY = 9.7803253359
SOMIGLIANA_K = 0.00193185265241
ECCENTRICITY_SQ = 0.00669437999013
GRAVITY_RATIO_M = 0.00344978600308
#: Standard gravity, m/s^2 (only for unit conversions such as mG -> m/s^2, never for the model).
STANDARD_GRAVITY = 9.80665


def normal_gravity(latitude_rad: np.ndarray | float, altitude_m: np.ndarray | float) -> np.ndarray:
    """WGS-84 normal gravity at a geodetic latitude and an altitude above the ellipsoid.

    Somigliana's closed formula at the surface, then the second-order free-air series in height.

    Parameters
    ----------
    latitude_rad : float or ndarray, shape (n,)
        Geodetic latitude, rad.
    altitude_m : float or ndarray, shape (n,)
        Height above the ellipsoid, m (mean-sea-level altitude is close enough: the geoid
        separation changes g by under 3e-4 m/s^2).

    Returns
    -------
    ndarray, shape () or (n,)
        Gravity magnitude, m/s^2.
    """
    s2 = np.sin(np.asarray(latitude_rad, dtype=float)) ** 2
    h = np.asarray(altitude_m, dtype=float)
    g0 = EQUATORIAL_GRAVITY * (1.0 + SOMIGLIANA_K * s2) / np.sqrt(1.0 - ECCENTRICITY_SQ * s2)
    a = SEMI_MAJOR_AXIS_M
    return g0 * (
        1.0
        - 2.0 / a * (1.0 + FLATTENING + GRAVITY_RATIO_M - 2.0 * FLATTENING * s2) * h
        + 3.0 * h * h / (a * a)
    )
