"""The CLI's scan input: every format core/scanio.py reads, plus a FreeCAD document.

A user who imported and cleaned a scan in FreeCAD saves an .FCStd and expects
`lastwb measure foot.FCStd` to work; the foot is the document's mesh (or point cloud),
with its placement.  FreeCAD is imported only for .FCStd files.  A damaged document
is refused by FreeCAD's own reader (OSError), which becomes one line.
"""
import os

from LastWorkbench.core.errors import InputError

FCSTD = ".fcstd"


def read_scan_file(path):
    """core.scanio.read_scan, or the mesh of a FreeCAD document."""
    from LastWorkbench.core.scanio import read_scan
    if os.path.splitext(os.fspath(path))[1].lower() != FCSTD:
        return read_scan(path)
    return read_fcstd(path)


def read_fcstd(path, min_points=None):
    import zipfile

    import numpy as np

    from LastWorkbench.core import scanio
    where = os.fspath(path)
    if not os.path.isfile(where):
        raise InputError(where, "file not found" if not os.path.exists(where) else
                         "is a folder, not a FreeCAD document")
    if not zipfile.is_zipfile(where):
        raise InputError(where, "not a FreeCAD document (an .FCStd is a zip archive; this is not)")
    from LastWorkbench.freecad_env import import_freecad
    try:
        FreeCAD = import_freecad()
    except ImportError as exc:
        raise InputError(where, f"reading an .FCStd needs FreeCAD ({exc})")
    before = set(FreeCAD.listDocuments())
    try:
        doc = FreeCAD.openDocument(where)
    except (OSError, RuntimeError, ValueError) as exc:
        _close_new(FreeCAD, before)
        raise InputError(where, f"FreeCAD cannot open the document ({' '.join(str(exc).split())[:200]})")
    try:
        meshes = [o for o in doc.Objects if o.TypeId == "Mesh::Feature" and o.Mesh.CountFacets]
        clouds = [o for o in doc.Objects if o.TypeId.startswith("Points::") and o.Points.CountPoints]
        found = meshes or clouds
        if not found:
            raise InputError(where, "the document holds no mesh or point cloud to use as the foot "
                                    f"({len(doc.Objects)} objects)")
        # several meshes: the one called Foot (customize's last.FCStd), else the first
        obj = next((o for o in found if "foot" in (o.Name + o.Label).lower()), found[0])
        label = obj.Label
        if obj.TypeId == "Mesh::Feature":
            pts, facets = obj.Mesh.Topology
            points = np.array([tuple(p) for p in pts], float)
            faces = np.array(facets, np.int64).reshape(-1, 3)
        else:
            points = np.array([tuple(p) for p in obj.Points.Points], float)
            faces = None
    finally:
        _close_new(FreeCAD, before)
    scan = scanio._checked_scan(f"{where}:{label}", points, faces,
                                scanio.MIN_POINTS if min_points is None else min_points)
    scanio._check_one_body(scan)
    return scan


def _close_new(FreeCAD, before):
    for name in set(FreeCAD.listDocuments()) - before:
        try:
            FreeCAD.closeDocument(name)
        except Exception:       # noqa: BLE001 - closing after a failed open is best effort
            pass
