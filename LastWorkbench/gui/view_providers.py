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


class StatelessViewProvider:
    """Nothing to save beyond the view properties (0.20 calls __getstate__, 0.21+ dumps)."""

    def __getstate__(self):
        return None

    def __setstate__(self, state):
        return None

    dumps, loads = __getstate__, __setstate__


class ViewProviderFit(StatelessViewProvider):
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



# ------------------------------------------------------------------ Segmentation

SEGMENT_FACE_COLOR = (1.0, 0.55, 0.1)     # warm orange: reads on the grey scan and on white
SEGMENT_LINE_COLOR = (0.85, 0.3, 0.0)     # the plane outlines, darker
SEGMENT_TRANSPARENCY = 80                 # the scan shows through the planes
SEGMENT_LINE_WIDTH = 2.0
LABEL_COLOR = (0.55, 0.15, 0.0)           # dark burnt orange: readable on white and grey
LABEL_FONT = "DejaVu Sans:Bold"      # fontconfig name; Coin falls back to its own font
LABEL_SIZE = 22.0                         # pixels (SoText2 is screen-aligned bitmap text)
LABELS_NODE_NAME = "LastWB_PlaneLabels"
# planes closer than this along the foot (C and D are 14 mm apart on a size-40 foot) would
# print their names into each other: the front one's label goes up a line
LABEL_CROWDED_MM = 20.0
LABEL_RAISE_MM = 18.0


def _local_shape_box(obj):
    """Bounding box of the Segmentation's planes in its own (canonical) frame, or None."""
    try:
        shape = obj.Shape
    except Exception:
        return None
    if shape is None or shape.isNull():
        return None
    local = shape.copy()
    local.Placement = FreeCAD.Placement()      # the compound as built, before the Placement
    return local.BoundBox


def plane_label_positions(obj):
    """[(name, (x, y, z))]: the top corner of each plane, in the object's local frame.

    Local means canonical (+Y up, +Z heel to toe): the object's Placement carries the
    labels onto the scan together with the planes.  The corner is the planes' top edge at
    +X; without a shape (not recomputed yet) the plane points give the height.  A label
    that would crowd the one behind it (LABEL_CROWDED_MM) is raised by LABEL_RAISE_MM.
    """
    names = list(getattr(obj, "PlaneNames", []) or [])
    zs = list(getattr(obj, "PlaneZ", []) or [])
    n = min(len(names), len(zs))
    if n == 0:
        return []
    box = _local_shape_box(obj)
    if box is not None and box.isValid():
        x, y = box.XMax, box.YMax
    else:
        pts = list(getattr(obj, "PlanePoints", []) or [])
        if not pts:
            return []
        x, y = max(p.x for p in pts), max(p.y for p in pts)
    out, last_low = [], None
    for i in range(n):
        z = float(zs[i])
        raise_it = last_low is not None and abs(z - last_low) < LABEL_CROWDED_MM
        if not raise_it:
            last_low = z
        out.append((names[i], (float(x), float(y) + (LABEL_RAISE_MM if raise_it else 0.0), z)))
    return out


def _child_named(root, name):
    """The child of a Coin group with this node name, or None."""
    if root is None:
        return None
    for i in range(root.getNumChildren()):
        child = root.getChild(i)
        if child.getName().getString() == name:
            return child
    return None


def _labels_node(root):
    return _child_named(root, LABELS_NODE_NAME)


def label_strings(vobj):
    """The label texts now shown by the view provider's scene graph (for tests and checks)."""
    node = _labels_node(getattr(vobj, "RootNode", None))
    out = []
    if node is None or node.getNumChildren() == 0:
        return out
    annotation = node.getChild(0)
    for i in range(annotation.getNumChildren()):
        sep = annotation.getChild(i)
        if sep.getTypeId().getName().getString() != "Separator":
            continue
        text = sep.getChild(1)
        value = text.string.getValues()[0]
        out.append((value.getString() if hasattr(value, "getString") else str(value)).strip())
    return out


class ViewProviderSegmentation(StatelessViewProvider):
    """The feature planes O', A..I: orange see-through rectangles with their names.

    The names are SoText2 labels in the object's own scene graph, after its Placement
    transform: they are placed in the canonical frame like the planes and move with them.
    They live in a switch that follows the object's Visibility (the planes' display mode
    switch does not hold them).
    """

    def __init__(self, vobj):
        vobj.Proxy = self
        self.Object = vobj.Object

    def attach(self, vobj):
        self.Object = vobj.Object
        self.ViewObject = vobj
        self._label_key = None
        # on reopen the saved colours (perhaps the user's own) are already restored
        if not getattr(vobj.Object.Document, "Restoring", False):
            vobj.ShapeColor = SEGMENT_FACE_COLOR
            vobj.LineColor = SEGMENT_LINE_COLOR
            vobj.PointColor = SEGMENT_LINE_COLOR    # the corners, not black dots
            vobj.LineWidth = SEGMENT_LINE_WIDTH
            vobj.Transparency = SEGMENT_TRANSPARENCY
        self._ensure_labels_node(vobj)
        self.rebuild_labels(vobj.Object)

    # -- labels
    def _ensure_labels_node(self, vobj):
        root = getattr(vobj, "RootNode", None)
        if root is None:
            return None
        node = _labels_node(root)
        if node is None:
            from pivy import coin
            node = coin.SoSwitch()
            node.setName(LABELS_NODE_NAME)
            root.addChild(node)          # after the Placement transform: local coordinates
        self._set_labels_visible(vobj, node)
        return node

    @staticmethod
    def _set_labels_visible(vobj, node=None):
        node = node or _labels_node(getattr(vobj, "RootNode", None))
        if node is not None:
            node.whichChild.setValue(0 if vobj.Visibility else -1)

    def rebuild_labels(self, obj):
        vobj = getattr(self, "ViewObject", None) or getattr(obj, "ViewObject", None)
        if vobj is None:
            return
        labels = plane_label_positions(obj)
        key = tuple((n, tuple(round(c, 6) for c in p)) for n, p in labels)
        node = _labels_node(getattr(vobj, "RootNode", None)) or self._ensure_labels_node(vobj)
        if node is None or (key == getattr(self, "_label_key", None) and node.getNumChildren()):
            return
        from pivy import coin
        node.removeAllChildren()
        annotation = coin.SoAnnotation()     # drawn last, over the scan and the planes
        pick = coin.SoPickStyle()
        pick.style.setValue(coin.SoPickStyle.UNPICKABLE)
        color = coin.SoBaseColor()
        color.rgb.setValue(*LABEL_COLOR)
        font = coin.SoFont()
        font.name.setValue(LABEL_FONT)
        font.size.setValue(LABEL_SIZE)
        for child in (pick, color, font):
            annotation.addChild(child)
        for name, (x, y, z) in labels:
            sep = coin.SoSeparator()
            move = coin.SoTranslation()
            move.translation.setValue(x, y, z)
            text = coin.SoText2()
            text.string.setValue(name)
            text.justification.setValue(coin.SoText2.LEFT)
            sep.addChild(move)
            sep.addChild(text)
            annotation.addChild(sep)
        node.addChild(annotation)
        self._label_key = key
        self._set_labels_visible(vobj, node)

    # -- FreeCAD's calls
    def getIcon(self):
        return os.path.join(ICONS, "Last_Segment.svg")

    def claimChildren(self):
        return []       # the scan stays a top-level object, as under a Fit

    def updateData(self, obj, prop):
        if prop in ("PlaneNames", "PlaneZ", "PlanePoints", "Shape"):
            self.rebuild_labels(obj)

    def onChanged(self, vobj, prop):
        if prop == "Visibility":
            self._set_labels_visible(vobj)

    def finishRestoring(self):
        vobj = getattr(self, "ViewObject", None)
        if vobj is not None:
            self._label_key = None
            self.rebuild_labels(vobj.Object)

    def onDelete(self, vobj, subelements):
        return True



# ------------------------------------------------------------------ the last objects

STANDARD_LAST_COLOR = (0.72, 0.72, 0.72)   # the database's last: neutral grey, see-through
STANDARD_LAST_TRANSPARENCY = 70
CUSTOM_LINE_COLOR = (0.0, 0.35, 1.0)       # the custom sections: the Fit's blue
LAST_SOLID_COLOR = (0.85, 0.62, 0.36)      # beech: the colour of a turned last
CUSTOM_LINE_WIDTH = 2.0


class _SimpleViewProvider(StatelessViewProvider):
    """Icon, default colours on creation (a reopened file keeps its own), no children."""
    ICON = "LastWorkbench.svg"

    def __init__(self, vobj):
        vobj.Proxy = self
        self.Object = vobj.Object

    def attach(self, vobj):
        self.Object = vobj.Object
        self.ViewObject = vobj
        if not getattr(vobj.Object.Document, "Restoring", False):
            self.set_defaults(vobj)

    def set_defaults(self, vobj):
        return

    def getIcon(self):
        return os.path.join(ICONS, self.ICON)

    def claimChildren(self):
        return []

    def updateData(self, obj, prop):
        return

    def onChanged(self, vobj, prop):
        return

    def onDelete(self, vobj, subelements):
        return True


class ViewProviderStandardLast(_SimpleViewProvider):
    """The standard last: a see-through grey solid with its section rings."""
    ICON = "Last_StandardLast.svg"

    def set_defaults(self, vobj):
        vobj.ShapeColor = STANDARD_LAST_COLOR
        vobj.LineColor = (0.45, 0.45, 0.45)
        vobj.PointColor = (0.45, 0.45, 0.45)
        vobj.Transparency = STANDARD_LAST_TRANSPARENCY
        vobj.LineWidth = 1.0


class ViewProviderCustomLast(_SimpleViewProvider):
    """The custom last's sections: blue rings, like the Fit's."""
    ICON = "Last_CustomLast.svg"

    def set_defaults(self, vobj):
        vobj.LineColor = CUSTOM_LINE_COLOR
        vobj.PointColor = CUSTOM_LINE_COLOR
        vobj.LineWidth = CUSTOM_LINE_WIDTH


class ViewProviderLastSolid(_SimpleViewProvider):
    """The capped loft: an opaque beech-coloured solid."""
    ICON = "Last_LastSolid.svg"

    def set_defaults(self, vobj):
        vobj.ShapeColor = LAST_SOLID_COLOR
        vobj.LineColor = (0.45, 0.3, 0.15)
        vobj.PointColor = (0.45, 0.3, 0.15)


# ------------------------------------------------------------------ clearance map

CLEARANCE_MODE = "Clearance"
LEGEND_NODE_NAME = "LastWB_ClearanceLegend"
LEGEND_FONT_SIZE = 16.0
# the colour bar in the view's normalized coordinates ([-1, 1] both ways, any aspect)
LEGEND_X = (0.86, 0.92)
LEGEND_Y = (-0.55, 0.55)


def _legend_node(root):
    return _child_named(root, LEGEND_NODE_NAME)


def legend_texts(vobj):
    """The legend's label strings (tests read them)."""
    node = _legend_node(getattr(vobj, "RootNode", None))
    out = []
    if node is None:
        return out
    from pivy import coin
    search = coin.SoSearchAction()
    search.setType(coin.SoText2.getClassTypeId())
    search.setInterest(coin.SoSearchAction.ALL)
    search.apply(node)
    paths = search.getPaths()
    for i in range(paths.getLength()):
        text = paths[i].getTail()
        value = text.string.getValues()[0]
        out.append(value.getString() if hasattr(value, "getString") else str(value))
    return out


def build_legend(low=None, high=None, title="Foot-to-last room"):
    """A colour bar with labels, drawn over the model in a fixed place of the view: its own
    orthographic camera inside an SoAnnotation (drawn last, no depth test)."""
    from pivy import coin
    from LastWorkbench.document.clearance_map import legend_stops
    stops = legend_stops(low, high)
    ann = coin.SoAnnotation()
    ann.setName(LEGEND_NODE_NAME)
    pick = coin.SoPickStyle()
    pick.style.setValue(coin.SoPickStyle.UNPICKABLE)
    ann.addChild(pick)
    ann.addChild(coin.SoResetTransform())
    cam = coin.SoOrthographicCamera()
    cam.viewportMapping.setValue(coin.SoCamera.LEAVE_ALONE)
    cam.position.setValue(0.0, 0.0, 5.0)
    cam.height.setValue(2.0)
    cam.nearDistance.setValue(1.0)
    cam.farDistance.setValue(10.0)
    ann.addChild(cam)
    light = coin.SoLightModel()
    light.model.setValue(coin.SoLightModel.BASE_COLOR)
    ann.addChild(light)
    # the bar: one quad per interval, colours interpolated by Coin between the stops
    x0, x1 = LEGEND_X
    y0, y1 = LEGEND_Y
    n = len(stops)
    ys = [y0 + (y1 - y0) * i / (n - 1) for i in range(n)]
    coords = coin.SoCoordinate3()
    pts = []
    for y in ys:
        pts += [(x0, y, 0.0), (x1, y, 0.0)]
    coords.point.setValues(0, len(pts), pts)
    mat = coin.SoMaterial()
    colours = []
    for _, rgb, _ in stops:
        colours += [rgb, rgb]
    mat.diffuseColor.setValues(0, len(colours), colours)
    bind = coin.SoMaterialBinding()
    bind.value.setValue(coin.SoMaterialBinding.PER_VERTEX_INDEXED)
    faces = coin.SoIndexedFaceSet()
    idx = []
    for i in range(n - 1):
        idx += [2 * i, 2 * i + 1, 2 * i + 3, 2 * i + 2, -1]
    faces.coordIndex.setValues(0, len(idx), idx)
    faces.materialIndex.setValues(0, len(idx), idx)
    for node in (coords, mat, bind, faces):
        ann.addChild(node)
    # labels left of the bar, and the title above it
    bind2 = coin.SoMaterialBinding()
    bind2.value.setValue(coin.SoMaterialBinding.OVERALL)
    ann.addChild(bind2)
    colour = coin.SoBaseColor()
    colour.rgb.setValue(0.1, 0.1, 0.1)
    ann.addChild(colour)
    font = coin.SoFont()
    font.name.setValue(LABEL_FONT)
    font.size.setValue(LEGEND_FONT_SIZE)
    ann.addChild(font)
    for (mm, _, label), y in zip(stops, ys):
        sep = coin.SoSeparator()
        move = coin.SoTranslation()
        move.translation.setValue(x0 - 0.015, y - 0.012, 0.0)
        text = coin.SoText2()
        text.string.setValue(label)
        text.justification.setValue(coin.SoText2.RIGHT)
        sep.addChild(move)
        sep.addChild(text)
        ann.addChild(sep)
    sep = coin.SoSeparator()
    move = coin.SoTranslation()
    move.translation.setValue(x1, y1 + 0.07, 0.0)
    text = coin.SoText2()
    text.string.setValue(title)
    text.justification.setValue(coin.SoText2.RIGHT)
    sep.addChild(move)
    sep.addChild(text)
    ann.addChild(sep)
    return ann


class ViewProviderClearanceMap(StatelessViewProvider):
    """The clearance map: the last's shape-point mesh with one colour per vertex (Coin's
    per-vertex material binding, the same on every FreeCAD), and a colour-bar legend."""

    def __init__(self, vobj):
        vobj.Proxy = self
        self.Object = vobj.Object

    def attach(self, vobj):
        from pivy import coin
        self.Object = vobj.Object
        self.ViewObject = vobj
        self.coords = coin.SoCoordinate3()
        self.material = coin.SoMaterial()
        self.faces = coin.SoIndexedFaceSet()
        self.mode = coin.SoSeparator()
        bind = coin.SoMaterialBinding()
        bind.value.setValue(coin.SoMaterialBinding.PER_VERTEX_INDEXED)
        hints = coin.SoShapeHints()
        hints.vertexOrdering.setValue(coin.SoShapeHints.COUNTERCLOCKWISE)
        hints.shapeType.setValue(coin.SoShapeHints.UNKNOWN_SHAPE_TYPE)   # open at the ends: light both sides
        hints.creaseAngle.setValue(1.2)
        for node in (hints, self.coords, self.material, bind, self.faces):
            self.mode.addChild(node)
        vobj.addDisplayMode(self.mode, CLEARANCE_MODE)
        self._build(vobj.Object)

    def _build(self, obj):
        import numpy as np
        coords = getattr(self, "coords", None)
        if coords is None:
            return
        try:
            # the mesh as built: the view provider's transform node applies the Placement
            # (Topology would apply it a second time)
            mesh = obj.Mesh.copy()
            mesh.Placement = FreeCAD.Placement()
            pts, facets = mesh.Topology
            colours = list(obj.VertexColors)
        except Exception:
            return
        pts = [tuple(p) for p in pts]
        if not pts or len(colours) != len(pts):
            coords.point.setNum(0)
            self.faces.coordIndex.setNum(0)
            return
        idx = np.c_[np.asarray(facets, np.int64), -np.ones(len(facets), np.int64)].ravel().tolist()
        coords.point.setValues(0, len(pts), pts)
        coords.point.setNum(len(pts))
        self.material.diffuseColor.setValues(0, len(colours), [tuple(c)[:3] for c in colours])
        self.material.diffuseColor.setNum(len(colours))
        self.faces.coordIndex.setValues(0, len(idx), idx)
        self.faces.coordIndex.setNum(len(idx))
        self.faces.materialIndex.setValues(0, len(idx), idx)
        self.faces.materialIndex.setNum(len(idx))
        self._legend(obj)

    def _legend(self, obj):
        vobj = getattr(self, "ViewObject", None)
        root = getattr(vobj, "RootNode", None)
        if root is None:
            return
        old = _legend_node(root)
        if old is not None:
            root.removeChild(old)
        try:
            low, high = -obj.Low.Value, obj.High.Value
        except Exception:
            low = high = None
        legend = build_legend(low, high)
        switch_on = bool(vobj.Visibility)
        from pivy import coin
        switch = coin.SoSwitch()
        switch.setName(LEGEND_NODE_NAME)
        switch.addChild(legend)
        switch.whichChild.setValue(0 if switch_on else -1)
        root.addChild(switch)

    # -- FreeCAD's calls
    def getDisplayModes(self, vobj):
        return [CLEARANCE_MODE]

    def getDefaultDisplayMode(self):
        return CLEARANCE_MODE

    def setDisplayMode(self, mode):
        return mode

    def getIcon(self):
        return os.path.join(ICONS, "Last_Clearance.svg")

    def claimChildren(self):
        return []

    def updateData(self, obj, prop):
        if prop in ("Mesh", "VertexColors"):
            self._build(obj)

    def onChanged(self, vobj, prop):
        if prop == "Visibility":
            node = _legend_node(getattr(vobj, "RootNode", None))
            if node is not None:
                node.whichChild.setValue(0 if vobj.Visibility else -1)

    def finishRestoring(self):
        vobj = getattr(self, "ViewObject", None)
        if vobj is not None:
            self._build(vobj.Object)

    def onDelete(self, vobj, subelements):
        return True
