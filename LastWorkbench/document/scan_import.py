"""Scan files into a document as native Mesh::Feature or Points::Feature objects.

Our own readers (core/scanio.py) read every format the same way in the CLI and in
FreeCAD; FreeCAD gets the result as a Mesh (triangles) or a Points cloud.
"""
import os

from LastWorkbench.core.scanio import read_scan
from LastWorkbench.document.convert import mesh_from_arrays, points_from_array


def add_scan(doc, scan, name="FootScan"):
    if scan.is_mesh:
        obj = doc.addObject("Mesh::Feature", name)
        obj.Mesh = mesh_from_arrays(scan.points, scan.faces)
    else:
        obj = doc.addObject("Points::Feature", name)
        obj.Points = points_from_array(scan.points)
    obj.Label = os.path.splitext(os.path.basename(scan.source))[0] or name
    return obj


def import_scan(doc, path, name="FootScan"):
    """Read a scan file and add it to `doc`; returns the new object."""
    return add_scan(doc, read_scan(path), name)


# FreeCAD's import hooks (registered in Init.py for the formats FreeCAD lacks)
def insert(filename, docname):
    import FreeCAD
    doc = FreeCAD.getDocument(docname) if docname in FreeCAD.listDocuments() else FreeCAD.newDocument(docname)
    obj = import_scan(doc, filename)
    doc.recompute()
    return obj


def open(filename):  # noqa: A001 - the name FreeCAD calls
    import FreeCAD
    doc = FreeCAD.newDocument(os.path.splitext(os.path.basename(filename))[0])
    obj = import_scan(doc, filename)
    doc.recompute()
    return obj
