"""What every LastWorkbench FeaturePython proxy shares: properties from a table, no
proxy state (FreeCAD saves the properties; 0.20 calls __getstate__, 0.21+ dumps), and
properties added to files saved by older versions when they are reopened."""


class FeatureProxy:
    # (type, name, group, tooltip, default or None, read_only)
    PROPERTIES = ()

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


def prop(kind, name, group, tip, value=None, read_only=False):
    return (kind, name, group, tip, value, read_only)


def result(kind, name, tip):
    """A read-only output property in the Result group."""
    return (kind, name, "Result", tip, None, True)


def make_feature(doc, proxy_class, name, links, params, view_provider=None):
    """Add a Part::FeaturePython with its proxy, link its inputs, set its parameters and,
    with a GUI, attach the view provider named 'module:Class'."""
    import FreeCAD
    obj = doc.addObject("Part::FeaturePython", name)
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
