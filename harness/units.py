"""Unit conversions, as named constants. SI inside the harness; these are used only at the edges."""
import math

FT_TO_M = 0.3048
IN_TO_M = 0.0254
LBF_TO_N = 4.4482216152605
SLUG_TO_KG = 14.593902937
PSF_TO_PA = LBF_TO_N / FT_TO_M ** 2         # lbf/ft^2 -> Pa
K_TO_R = 1.8                                # a temperature difference, kelvin -> Rankine
SLUG_FT3_TO_KG_M3 = SLUG_TO_KG / FT_TO_M ** 3
GAUSS_TO_UT = 100.0
NM_TO_M = 1852.0
KTS_TO_MPS = NM_TO_M / 3600.0
DEG_TO_RAD = math.pi / 180.0
RAD_TO_DEG = 180.0 / math.pi
DPH_TO_RADPS = DEG_TO_RAD / 3600.0          # deg/h -> rad/s
G0_MPS2 = 9.80665                           # standard gravity, for ug and mg
UG_TO_MPS2 = 1e-6 * G0_MPS2
PPM = 1e-6
DPH_RTHZ_TO_RADPS_RTHZ = DPH_TO_RADPS       # deg/h/sqrt(Hz) -> rad/s/sqrt(Hz)
DPRTH_TO_RADPS_RTHZ = DEG_TO_RAD / 60.0     # deg/sqrt(h) -> rad/s/sqrt(Hz) (= rad/sqrt(s))
MPS_RTH_TO_MPS2_RTHZ = 1.0 / 60.0           # m/s/sqrt(h) -> m/s^2/sqrt(Hz)
ARCSEC_TO_RAD = DEG_TO_RAD / 3600.0
MRAD_TO_RAD = 1e-3
SQRT_S_PER_SQRT_H = 60.0                     # a random walk per sqrt(h) is 1/60 of it per sqrt(s)
