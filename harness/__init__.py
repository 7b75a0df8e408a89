"""Open flight co-simulation harness for inertial navigation.

``harness.run(scenario, overrides=...)`` runs a scenario and returns a Result (api.py); the
named layouts of its arrays (``Nav9``, ``Err9``, ``Imu6``, ``Fix``, ``Innov``) come from
harness.layout. Imports are lazy: ``import harness`` costs nothing until something is used.

Conventions: SI inside, radians; navigation frame local geodetic NED; body axes forward, right,
down; heights above the WGS-84 ellipsoid; names carry frame and unit where it is not SI
(``v_eb_n``, ``C_b_n``, ``alt_ft``, ``bias_dph``).
"""
__version__ = "0.1.0"

_LAZY = {"run": ("harness.api", "run"), "Result": ("harness.api", "Result"),
         "UserError": ("harness.errors", "UserError"), "RunError": ("harness.errors", "RunError"),
         "Nav9": ("harness.layout", "Nav9"), "Err9": ("harness.layout", "Err9"), "Imu6": ("harness.layout", "Imu6"),
         "Fix": ("harness.layout", "Fix"), "Innov": ("harness.layout", "Innov"),
         "NavContext": ("harness.filter.plugin", "NavContext"), "InitialState": ("harness.filter.plugin", "InitialState"),
         "SensorChunk": ("harness.filter.plugin", "SensorChunk")}
__all__ = ["__version__", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        import importlib
        mod, attr = _LAZY[name]
        return getattr(importlib.import_module(mod), attr)
    raise AttributeError(f"module 'harness' has no attribute {name!r}")
