"""Find and import FreeCAD from a plain Python (the CLI, pytest, benchmarks).

Inside FreeCAD this is a no-op.  Outside, FreeCAD's modules live in a lib folder that
depends on the build; LASTWB_FREECAD_LIB overrides the search.
"""
import glob
import os
import sys

CANDIDATES = [
    "/usr/lib/freecad-python3/lib",      # Debian/Ubuntu 0.20-0.21
    "/usr/lib/freecad/lib",              # Debian/Ubuntu 1.x, FreeCAD PPA
    "/usr/local/lib/freecad/lib",
    "/usr/lib64/freecad/lib64",          # Fedora
    "/opt/freecad/lib",
] + sorted(glob.glob("/usr/lib/freecad*/lib"))
if os.environ.get("CONDA_PREFIX"):     # conda-forge's freecad (0.21 .. 1.x)
    CANDIDATES.append(os.path.join(os.environ["CONDA_PREFIX"], "lib"))


def import_freecad():
    """Return the FreeCAD module, importing it first (it must precede Part/Mesh)."""
    if "FreeCAD" in sys.modules:
        return sys.modules["FreeCAD"]
    env = os.environ.get("LASTWB_FREECAD_LIB")
    for path in ([env] if env else []) + CANDIDATES:
        if path and os.path.exists(os.path.join(path, "FreeCAD.so")) and path not in sys.path:
            sys.path.append(path)
    try:
        import FreeCAD  # noqa: F401  (FreeCAD first: importing Part first segfaults)
    except ImportError as exc:
        raise ImportError(
            "FreeCAD's Python modules were not found; run `make setup` or set "
            "LASTWB_FREECAD_LIB to the folder holding FreeCAD.so") from exc
    return sys.modules["FreeCAD"]


def freecad_version(FreeCAD=None):
    """(major, minor) of the running FreeCAD, e.g. (0, 20) or (1, 1); (0, 0) if unknown.

    FreeCAD.Version() is a list of strings ['0', '20', '2', ...] on every release."""
    if FreeCAD is None:
        FreeCAD = sys.modules.get("FreeCAD") or import_freecad()
    try:
        v = FreeCAD.Version()
        return int(v[0]), int(str(v[1]).split(".")[0])
    except (AttributeError, IndexError, TypeError, ValueError):
        return (0, 0)
