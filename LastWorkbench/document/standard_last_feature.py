"""The StandardLast document object: the standard last a custom last starts from (paper 3.3).

Picked from the last database (resources/lastdb, or LastDatabase) for the foot of a
Segmentation and a shoe type, by foot length with the toe allowance and by ball girth
and width (core.customize.standard_last_for), or named by the user (LastName).  Mirrored
to the foot's side.  Its Shape is a compound of the skinned, capped solid and the section
rings (periodic Part.BSplineCurve), in the canonical frame, placed onto the scan like the
Segmentation.  Which last and why, and its measurements, are properties (saved).
"""
import os

import FreeCAD
import Part

from LastWorkbench.core.allowances import list_shoe_types, load_shoe_type
from LastWorkbench.core.errors import InputError, LastWBError
from LastWorkbench.document.convert import scan_from_object, sections_compound
from LastWorkbench.document.feature_base import FeatureProxy, make_feature, prop, result

AUTO = "auto"
# measurement names a last carries in its metadata (measured on its own sections)
MEASURES = ("stick_length", "last_bottom_length", "ball_girth", "waist_girth", "instep_girth",
            "long_heel_girth", "short_heel_girth", "ball_width", "heel_width", "heel_height",
            "toe_spring", "cone_height")


def shoe_types():
    try:
        return list(list_shoe_types()) or ["running"]
    except LastWBError:
        return ["running"]


def last_names(shoe_type, last_db=None):
    """'auto' then the labels (size and width, e.g. 265M) of the database's lasts of a type."""
    from LastWorkbench.core import lastdb
    try:
        db = lastdb.load_database(last_db or None)
    except LastWBError:
        return [AUTO]
    return [AUTO] + [e.label for e in db.of_type(shoe_type)]


def _foot_measures(scan_obj):
    """The foot's measurements for the selection (the same as Measure's foot column)."""
    from LastWorkbench.core.measure import measure_foot
    from LastWorkbench.core.segment import segment_scan
    seg = segment_scan(scan_from_object(scan_obj))
    return dict(measure_foot(seg.vertices, seg.faces, features=seg, where=scan_obj.Label))


def _entry_path(std):
    """The database file a loaded last came from (its source), when it is a file."""
    src = getattr(std, "source", "") or ""
    return src if os.path.isfile(src) else ""


class StandardLastFeature(FeatureProxy):
    """Proxy of a StandardLast object (module/class names are stored in files: keep them)."""

    PROPERTIES = (
        prop("App::PropertyLink", "Segmentation", "Standard last",
             "Feature planes of the foot the last is picked for (its Source is the foot scan)"),
        prop("App::PropertyEnumeration", "ShoeType", "Standard last",
             "Shoe type: which series of the database, and its toe allowance for the size"),
        prop("App::PropertyEnumeration", "LastName", "Standard last",
             "auto picks by foot length (plus the toe allowance) and ball girth; or a last "
             "of the series by size and width (e.g. 265M)"),
        prop("App::PropertyPath", "LastDatabase", "Standard last",
             "Last database folder (empty: the bundled resources/lastdb)"),
        result("App::PropertyString", "ChosenLast", "The last used (size and width)"),
        result("App::PropertyString", "LastFile", "Its file in the database"),
        result("App::PropertyStringList", "Reasons", "Why this last: length, girth and width rules"),
        result("App::PropertyString", "Side", "left or right (mirrored to the foot)"),
        result("App::PropertyFloat", "Size", "Mondopoint size (foot length, mm)"),
        result("App::PropertyString", "Width", "Width fitting (N, M, W)"),
        result("App::PropertyMap", "Measures", "The last's measurements (mm), as built"),
        result("App::PropertyFloat", "Volume", "Volume of the skinned solid (mm3)"),
    )

    def setup_properties(self, obj):
        fresh = "ShoeType" not in obj.PropertiesList
        super().setup_properties(obj)
        if fresh:
            obj.ShoeType = shoe_types()
            obj.LastName = last_names(obj.ShoeType)

    def onChanged(self, obj, prop):
        if "Restore" in obj.State or prop not in ("ShoeType", "LastDatabase"):
            return
        if "LastName" not in obj.PropertiesList or "ShoeType" not in obj.PropertiesList:
            return
        names = last_names(obj.ShoeType, obj.LastDatabase or None)
        keep = obj.LastName if obj.LastName in names else AUTO
        if list(obj.getEnumerationsOfProperty("LastName") or []) != names:
            obj.LastName = names
            obj.LastName = keep

    def execute(self, obj):
        from LastWorkbench.core.customize import standard_last_for
        from LastWorkbench.document.last_solid import solid_from_sections
        seg = obj.Segmentation
        if seg is None or getattr(seg, "Source", None) is None:
            raise ValueError(f"{obj.Label}: no Segmentation (with its foot scan) is set")
        try:
            st = load_shoe_type(obj.ShoeType)
            db = obj.LastDatabase or None
            if obj.LastName in ("", AUTO):
                std, sel, notes = standard_last_for(_foot_measures(seg.Source), st, None, db)
                reasons = list(sel.reasons) if sel is not None else list(notes)
            else:
                std, _, _ = standard_last_for({}, st, last=obj.LastName, last_db=db)
                reasons = [f"{obj.LastName} chosen by the user"]
            side = seg.Side or "right"
            if std.metadata.get("side", "right") != side:
                std = std.mirrored()
                reasons.append(f"mirrored to the {side} foot")
            solid = solid_from_sections(std.sections, where=f"standard last {obj.LastName}",
                                        ends=std.ends())
        except (LastWBError, InputError) as exc:
            FreeCAD.Console.PrintError(f"StandardLast: {exc}\n")
            raise
        md = std.metadata
        obj.Shape = Part.Compound([solid] + list(sections_compound(std.sections).Edges))
        obj.Placement = seg.Placement
        size = md.get("size")
        obj.ChosenLast = f"{st.name} {size:g}{md.get('width', '')}" if isinstance(size, (int, float)) \
            else os.path.basename(std.source)
        obj.LastFile = _entry_path(std)
        obj.Reasons = reasons
        obj.Side = side
        obj.Size = float(size) if isinstance(size, (int, float)) else 0.0
        obj.Width = str(md.get("width", ""))
        obj.Measures = {k: f"{float(md[k]):.2f}" for k in MEASURES if isinstance(md.get(k), (int, float))}
        obj.Volume = float(solid.Volume)


def standard_last_core(obj):
    """The core StandardLast an object holds (loaded from its file, mirrored to its side)."""
    from LastWorkbench.core.lastdb import load_last
    if not obj.LastFile:
        raise LastWBError(obj.Label, "holds no last file; recompute it first")
    std = load_last(obj.LastFile)
    if std.metadata.get("side", "right") != (obj.Side or "right"):
        std = std.mirrored()
    return std


def make_standard_last(doc, segmentation, name="StandardLast", **params):
    """Add a StandardLast for the foot of `segmentation`; params: ShoeType, LastName, LastDatabase."""
    shoe = params.pop("ShoeType", None)
    obj = make_feature(doc, StandardLastFeature, name, {"Segmentation": segmentation}, {},
                       "LastWorkbench.gui.view_providers:ViewProviderStandardLast")
    if shoe is not None:
        obj.ShoeType = shoe
    for key, value in params.items():
        if value is not None:
            setattr(obj, key, value)
    return obj
