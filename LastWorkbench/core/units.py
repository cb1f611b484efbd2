"""Scan units: found from the plausible length of a foot or last.

Scanners write metres, centimetres, millimetres or inches without saying so; an adult or
child foot (and its last) is about 150-350 mm long, so the longest extent decides.
"""
import numpy as np

from .errors import InputError

FACTORS = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}
PLAUSIBLE_MM = (150.0, 350.0)   # foot length range (ISO 9407 Mondopoint covers 100-350)


def detect_units(points, where="scan", override=None):
    """Return (factor to mm, unit name, note for the report)."""
    pts = np.asarray(points, dtype=float)
    if override:
        unit = override.lower()
        if unit not in FACTORS:
            raise InputError(where, f"unknown units {override!r}; use one of {', '.join(FACTORS)}")
        return FACTORS[unit], unit, f"units: {unit} (given)"
    extent = float(np.max(np.ptp(pts, axis=0)))
    lo, hi = PLAUSIBLE_MM
    for unit in ("mm", "cm", "m", "in"):
        length = extent * FACTORS[unit]
        if lo <= length <= hi:
            return FACTORS[unit], unit, f"units: assumed {unit} (longest extent {length:.1f} mm)"
    raise InputError(where, f"longest extent {extent:.4g} in file units is not a foot length "
                            f"({lo:.0f}-{hi:.0f} mm) in mm, cm, m or in; give the units explicitly")


def check_extent_mm(points, where, what="a last", lo=100.0, hi=450.0):
    """Refuse geometry that is not finite or whose longest extent is not lo-hi mm: a
    planner or a simulator handed a 0.3 um or a 1e32 mm 'last' works for minutes or ends
    in a traceback, so the size is checked before any work."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise InputError(where, "coordinates are not all finite numbers")
    extent = float(np.max(np.ptp(pts, axis=0)))
    if not lo <= extent <= hi:
        raise InputError(where, f"longest extent {extent:.4g} mm is not {what} length "
                                f"({lo:.0f}-{hi:.0f} mm); is it in mm (units)?")
    return extent
