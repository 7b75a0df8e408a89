"""The Earth's main magnetic field from the World Magnetic Model (through pygeomag, which ships
NOAA's coefficient files: WMM2010, 2015v2, 2020 and 2025, each for its five years, so that a
recorded flight of 2012 has the field of 2012): the field in local north, east, down at a geodetic
position and a date. Evaluating the model costs about 0.1 ms, so ``EarthField`` keeps one
value per cell of ``CELL_S`` seconds of simulation time: over a second an aircraft moves well
under 0.1 km, where the field changes by a few nT of its ~50 000."""
from __future__ import annotations

import math

GAUSS_PER_NT = 1e-5
EPOCH_YEAR = 2026.0          # a run's date for the model unless a scenario sets mag.date_year (t = 0 is 2026-01-01)


MODELS = ((2025.0, "WMM_2025.COF"), (2020.0, "WMM_2020.COF"), (2015.0, "WMM_2015v2.COF"), (2010.0, "WMM_2010.COF"))


class EarthField:
    CELL_S = 1.0

    def __init__(self, year):
        from pygeomag import GeoMag
        name = next((f for lo, f in MODELS if year >= lo), None)
        if name is None or year > MODELS[0][0] + 5:
            raise ValueError(f"the magnetic models cover {MODELS[-1][0]:.0f}-{MODELS[0][0] + 5:.0f}, not {year}")
        self.model = GeoMag(coefficients_file=f"wmm/{name}")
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
