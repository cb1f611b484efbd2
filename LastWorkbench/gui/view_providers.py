"""View providers of LastWorkbench's document objects.

Saved files store the module and class names (LastWorkbench.gui.view_providers.
ViewProviderFit): keep them, or leave an alias when moving a class.
"""
import os

import FreeCAD

from LastWorkbench import ICONS

FIT_LINE_COLOR = (0.0, 0.35, 1.0)     # a strong blue that reads on the grey scan and on white
FIT_LINE_WIDTH = 2.0

# The rings lie on the scan surface, half a tolerance in front of or behind its triangles,
# so an opaque scan hides them in dashes (z-fighting).  The Fit pushes its scan's faces a
# little back in depth with a polygon offset in the scan's own scene graph: display only,
# never saved, and removed with the last Fit of that scan.  The units are depth-buffer
# steps (about 0.2 mm over a foot-sized scene); lines are not affected by it.
SCAN_OFFSET_NAME = "LastWB_SectionsInFront"
SCAN_OFFSET_UNITS = 10000.0


def _offset_node(root):
    for i in range(root.getNumChildren()):
        child = root.getChild(i)
        if child.getName().getString() == SCAN_OFFSET_NAME:
            return child
    return None


def set_scan_offset(scan, on=True):
    """Add (or remove) the polygon offset that keeps fitted rings in front of `scan`."""
    try:
        root = scan.ViewObject.RootNode
    except Exception:       # no scan, no GUI, or the scan was deleted
        return False
    if root is None:
        return False
    node = _offset_node(root)
    if on and node is None:
        from pivy import coin
        node = coin.SoPolygonOffset()
        node.setName(SCAN_OFFSET_NAME)
        node.factor.setValue(1.0)
        node.units.setValue(SCAN_OFFSET_UNITS)
        root.insertChild(node, 0)
    elif not on and node is not None:
        root.removeChild(node)
    return True


def _name(obj):
    try:
        return obj.Name if obj is not None else None
    except Exception:       # deleted meanwhile
        return None


def _other_fits_of(scan, fit):
    try:
        users = scan.InList
    except Exception:
        return []
    return [o for o in users
            if _name(o) != _name(fit) and _name(getattr(o, "Source", None)) == _name(scan)
            and type(getattr(o, "Proxy", None)).__name__ == "FitFeature"]


class ViewProviderFit:
    """The Fit's sections as blue rings over the scan they were cut from."""

    def __init__(self, vobj):
        vobj.Proxy = self
        self.Object = vobj.Object

    def attach(self, vobj):
        self.Object = vobj.Object
        # attach() runs when the Fit is created and again when a file is reopened; then
        # the saved colour and width (perhaps the user's own) are already restored.
        if not getattr(vobj.Object.Document, "Restoring", False):
            vobj.LineColor = FIT_LINE_COLOR
            vobj.LineWidth = FIT_LINE_WIDTH
        self._scan = getattr(vobj.Object, "Source", None)
        set_scan_offset(self._scan)

    def getIcon(self):
        return os.path.join(ICONS, "Last_Fit.svg")

    def claimChildren(self):
        # The scan is the Fit's Source but stays a top-level object: claiming it would
        # hide it under the Fit in the tree and make it hard to show the two together.
        return []

    def updateData(self, obj, prop):
        if prop == "Source":
            old = getattr(self, "_scan", None)
            if _name(old) not in (None, _name(obj.Source)) and not _other_fits_of(old, obj):
                set_scan_offset(old, on=False)
            self._scan = obj.Source
            set_scan_offset(obj.Source)

    def onChanged(self, vobj, prop):
        return

    def setEdit(self, vobj, mode=0):
        """Double-click: change the fit parameters in the task panel."""
        if mode != 0:
            return None
        import FreeCADGui
        from LastWorkbench.gui.task_fit import TaskFit
        obj = vobj.Object
        if FreeCADGui.Control.activeDialog():
            FreeCAD.Console.PrintWarning("Last: close the open task panel first\n")
            return False
        FreeCADGui.Control.showDialog(TaskFit(obj.Document, obj.Source, fit=obj))
        return True

    def unsetEdit(self, vobj, mode=0):
        if mode != 0:
            return None
        import FreeCADGui
        FreeCADGui.Control.closeDialog()
        return True

    def onDelete(self, vobj, subelements):
        scan = getattr(vobj.Object, "Source", None)
        if scan is not None and not _other_fits_of(scan, vobj.Object):
            set_scan_offset(scan, on=False)
        return True     # deleting the Fit leaves the scan itself alone

    # persistence: nothing beyond the view properties (0.20 uses __getstate__, 0.21+ dumps)
    def __getstate__(self):
        return None

    def __setstate__(self, state):
        return None

    def dumps(self):
        return None

    def loads(self, state):
        return None
