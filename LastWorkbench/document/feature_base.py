"""What every LastWorkbench FeaturePython proxy shares: properties from a table, no
proxy state (FreeCAD saves the properties; 0.20 calls __getstate__, 0.21+ dumps), and
properties added to files saved by older versions when they are reopened.

RECOMPUTES records every execute() as (document, object name), newest last: tests check
with it that a changed property recomputes what depends on it and nothing else (FreeCAD
binds a proxy's execute once, so it cannot be patched from outside afterwards)."""
import functools

RECOMPUTES = []         # a few bytes per recompute: no need to trim it in a session


class FeatureProxy:
    # (type, name, group, tooltip, default or None, read_only)
    PROPERTIES = ()

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        run = cls.__dict__.get("execute")
        if run is None:
            return

        @functools.wraps(run)
        def execute(self, obj):
            RECOMPUTES.append((obj.Document.Name, obj.Name))
            return run(self, obj)
        cls.execute = execute

    def __init__(self, obj):
        obj.Proxy = self
        self.setup_properties(obj)

    def setup_properties(self, obj):
        have = set(obj.PropertiesList)
        for kind, name, group, tip, value, read_only in self.PROPERTIES:
            if name in have:
                continue
            obj.addProperty(kind, name, group, tip)
            if value is not None:
                setattr(obj, name, value)
            if read_only:
                obj.setEditorMode(name, 1)

    def __getstate__(self):
        return None

    def __setstate__(self, state):
        return None

    dumps, loads = __getstate__, __setstate__

    def onDocumentRestored(self, obj):
        self.setup_properties(obj)


def local_shape(obj):
    """The object's Shape as built, without its Placement (the canonical frame), or None."""
    try:
        shape = obj.Shape
    except Exception:       # no Shape property, or the object was deleted
        return None
    if shape is None or shape.isNull():
        return None
    import FreeCAD
    local = shape.copy()
    local.Placement = FreeCAD.Placement()
    return local


def periodic_curves(obj):
    """The closed B-spline sections (core ClosedNurbs) in the Shape of a Fit, a
    StandardLast or a CustomLast, in their canonical frame, heel to toe."""
    from LastWorkbench.document.convert import part_to_curve
    shape = local_shape(obj)
    if shape is None:
        return []
    # the free edges only: a StandardLast's compound holds its solid too, whose cap
    # boundaries are periodic B-splines as well
    edges = shape.Edges if shape.ShapeType == "Edge" else \
        [e for child in (shape.childShapes() if shape.ShapeType == "Compound" else [shape])
         if child.ShapeType in ("Edge", "Wire", "Compound") for e in child.Edges]
    curves = [part_to_curve(e.Curve) for e in edges if not e.Degenerated
              and e.Curve.TypeId == "Part::GeomBSplineCurve" and e.Curve.isPeriodic()]
    return sorted(curves, key=lambda c: float(c.poles[0, 2]))


def prop(kind, name, group, tip, value=None, read_only=False):
    return (kind, name, group, tip, value, read_only)


def result(kind, name, tip):
    """A read-only output property in the Result group."""
    return (kind, name, "Result", tip, None, True)


def make_feature(doc, proxy_class, name, links, params, view_provider=None,
                 kind="Part::FeaturePython"):
    """Add a FeaturePython (Part's by default) with its proxy, link its inputs, set its
    parameters and, with a GUI, attach the view provider named 'module:Class'."""
    import FreeCAD
    obj = doc.addObject(kind, name)
    proxy_class(obj)
    for key, value in list(links.items()) + list(params.items()):
        if value is not None:
            setattr(obj, key, value)
    if FreeCAD.GuiUp:
        if view_provider:
            import importlib
            module, cls = view_provider.split(":")
            getattr(importlib.import_module(module), cls)(obj.ViewObject)
        else:
            obj.ViewObject.Proxy = 0
    return obj
