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
