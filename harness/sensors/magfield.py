"""The Earth's main magnetic field from the World Magnetic Model (WMM2025, through pygeomag,
which ships NOAA's coefficient file): the field in local north, east, down at a geodetic
position and a date. Evaluating the model costs about 0.1 ms, so ``EarthField`` keeps one
value per cell of ``CELL_S`` seconds of simulation time: over a second an aircraft moves well
under 0.1 km, where the field changes by a few nT of its ~50 000."""
from __future__ import annotations

import math

GAUSS_PER_NT = 1e-5
EPOCH_YEAR = 2026.0          # a run's date for the model unless a scenario sets mag.date_year (t = 0 is 2026-01-01)


class EarthField:
    CELL_S = 1.0

    def __init__(self, year):
        from pygeomag import GeoMag
        self.model = GeoMag(coefficients_file="wmm/WMM_2025.COF")
        lo, hi = self.model.life_span
        if not lo <= year <= hi:
            raise ValueError(f"the magnetic model covers {lo:.0f}-{hi:.0f}, not {year}")
        self.year = year
        self.cell = None
        self.ned_gauss = (0.0, 0.0, 0.0)

    def at(self, lat_rad, lon_rad, h_m):
        """(north, east, down) field in gauss (WMM's x, y, z) at a geodetic position."""
        r = self.model.calculate(glat=math.degrees(lat_rad), glon=math.degrees(lon_rad), alt=h_m / 1000.0,
                                 time=self.year)
        return (r.x * GAUSS_PER_NT, r.y * GAUSS_PER_NT, r.z * GAUSS_PER_NT)

    def near(self, t, lat_rad, lon_rad, h_m):
        """The field at the position held at the start of the current CELL_S of time t."""
        cell = int(t // self.CELL_S)
        if cell != self.cell:
            self.cell = cell
            self.ned_gauss = self.at(lat_rad, lon_rad, h_m)
        return self.ned_gauss
