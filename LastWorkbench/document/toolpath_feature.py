"""The toolpath as a FreeCAD Path object (Path::FeaturePython): the G-code of our post,
as Path.Command objects that the Path/CAM workbench shows and edits.

FreeCAD's own CAM has no G93 and cannot simulate a rotary axis; this object is built
from our program (rotary moves as A words, inverse-time feeds as G93 blocks), so the
commands in the document are exactly the lines in the .ngc file.  The module is `Path`
in 0.20 and in 1.x (where the workbench is called CAM).

API for the GUI (task panel) and scripts:
    obj = make_toolpath(doc, last_obj, ToolDiameter=6, Scallop=0.02, Post="linuxcnc",
                        MeshTolerance=0.05, Roughing=True)
    obj.Proxy.result  -> dict (json report) after a recompute;  obj.GCode -> the text
    write_program(obj, "last.ngc") -> writes the .ngc (atomically)
"""
import FreeCAD

from LastWorkbench.core.atomic import atomic_open
from LastWorkbench.core.errors import InputError, LastWBError
from LastWorkbench.document.feature_base import FeatureProxy, prop, result


def path_module():
    """`Path` (0.20 .. 1.x).  Raises a one-line error when FreeCAD has no Path module."""
    try:
        import Path
    except ImportError as exc:        # pragma: no cover - every FreeCAD build ships it
        raise LastWBError("FreeCAD", f"the Path (CAM) module is missing ({exc})")
    return Path


def read_shape(path):
    import Part
    try:
        shape = Part.read(str(path))
    except Exception as exc:           # OCCT raises its own types
        raise InputError(path, f"cannot read the last ({exc})")
    if shape.isNull() or not shape.Solids:
        raise InputError(path, "no solid in the file (a last is one closed solid)")
    return shape


def shape_mesh(shape, tolerance=0.05):
    """(vertices, faces) of the shape; `tolerance` is the linear deflection in mm (the
    largest distance between the mesh and the surface)."""
    import MeshPart
    import numpy as np
    if not tolerance > 0:
        raise InputError("mesh tolerance", f"must be > 0 mm (got {tolerance})")
    m = MeshPart.meshFromShape(Shape=shape, LinearDeflection=float(tolerance),
                               AngularDeflection=0.5, Relative=False)
    pts, tris = m.Topology
    return np.array([tuple(p) for p in pts], float), np.array(tris, np.int64)


def last_shape(obj):
    shape = getattr(obj, "Shape", None)
    if shape is None or shape.isNull() or not shape.Solids:
        raise InputError(getattr(obj, "Label", "last"), "the linked object has no solid")
    return shape


def path_from_gcode(text):
    """A Path.Path holding every block of the program (comments included)."""
    Path = path_module()
    p = Path.Path()
    p.setFromGCode(text)
    return p


def count_path_moves(path):
    return sum(1 for c in path.Commands if c.Name in ("G0", "G1", "G00", "G01"))


def compute(shape, tool_diameter, scallop, post="linuxcnc", mesh_tolerance=0.05, roughing=True,
            simulate=True, sim_angles=36, sim_dz=0.1, map_png=None):
    """Plan, post and (optionally) simulate: (toolpath, gcode text, report dict)."""
    from LastWorkbench.core.toolpath.post import gcode, load_machine
    from LastWorkbench.core.toolpath.stock import simulate as run_sim
    from LastWorkbench.core.toolpath.strategy import plan
    machine = load_machine(post)
    v, f = shape_mesh(shape, mesh_tolerance)
    tp = plan(v, f, tool_diameter, scallop, machine, roughing=roughing)
    text = gcode(tp, machine)
    report = {"tool_diameter_mm": tp.tool.diameter, "stepover_mm": tp.stepover,
              "n_cutter_locations": tp.n_cutter_locations, "machine": machine["name"]}
    if simulate:
        sim, _, _ = run_sim(tp, machine, n_theta=sim_angles, dz=sim_dz, map_png=map_png)
        report.update(sim)
    return tp, text, report


class ToolpathProxy(FeatureProxy):
    PROPERTIES = (
        prop("App::PropertyLink", "Last", "Toolpath", "the last solid to mill"),
        prop("App::PropertyLength", "ToolDiameter", "Toolpath", "ball-end cutter diameter", 6.0),
        prop("App::PropertyLength", "Scallop", "Toolpath", "target scallop height", 0.02),
        prop("App::PropertyString", "Post", "Toolpath", "linuxcnc, grblhal, fanuc or a machine file",
             "linuxcnc"),
        prop("App::PropertyLength", "MeshTolerance", "Toolpath", "tessellation deflection of the last", 0.05),
        prop("App::PropertyBool", "Roughing", "Toolpath", "rough first (stock allowance, bounded step-down)",
             True),
        prop("App::PropertyBool", "Simulate", "Toolpath", "run the rotary stock simulation on recompute",
             False),
        result("App::PropertyInteger", "CutterLocations", "number of cutter locations"),
        result("App::PropertyFloat", "StepoverMin", "smallest finishing stepover, mm"),
        result("App::PropertyFloat", "StepoverMax", "largest finishing stepover, mm"),
        result("App::PropertyFloat", "MaxGouge", "from the stock simulation, mm"),
        result("App::PropertyFloat", "MaxScallop", "from the stock simulation, mm"),
        result("App::PropertyFloat", "CycleTime", "seconds"),
        result("App::PropertyString", "GCode", "the program as written by the post"),
    )

    result = None          # the last report: not saved (a reopened object has None until recomputed)

    def execute(self, obj):
        if obj.Last is None:
            return
        from LastWorkbench.core.toolpath.post import cycle_time_s, load_machine
        tp, text, report = compute(last_shape(obj.Last), float(obj.ToolDiameter), float(obj.Scallop),
                                   obj.Post, float(obj.MeshTolerance), bool(obj.Roughing),
                                   simulate=bool(obj.Simulate))
        obj.Path = path_from_gcode(text)
        obj.GCode = text
        obj.CutterLocations = tp.n_cutter_locations
        obj.StepoverMin = float(tp.stepover["min"])
        obj.StepoverMax = float(tp.stepover["max"])
        obj.CycleTime = float(report.get("cycle_time_s", cycle_time_s(tp, load_machine(obj.Post))))
        if "max_gouge_mm" in report:
            obj.MaxGouge = report["max_gouge_mm"]
            obj.MaxScallop = report["max_scallop_mm"]
        self.result = report


def make_toolpath(doc, last_obj, name="Toolpath", **params):
    """A Path object for `last_obj` (anything with a solid Shape), computed now.

    params: ToolDiameter, Scallop, Post, MeshTolerance, Roughing, Simulate (property
    names; snake_case such as tool_diameter is accepted too)."""
    alias = {"tool_diameter": "ToolDiameter", "scallop": "Scallop", "post": "Post",
             "mesh_tolerance": "MeshTolerance", "roughing": "Roughing", "simulate": "Simulate"}
    params = {alias.get(k, k): v for k, v in params.items()}
    known = {p[1] for p in ToolpathProxy.PROPERTIES}
    unknown = sorted(set(params) - known)
    if unknown:
        raise InputError("make_toolpath", f"unknown parameter {', '.join(unknown)}")
    if params.get("ToolDiameter") is not None and not float(params["ToolDiameter"]) > 0:
        raise InputError("tool diameter", f"must be > 0 mm (got {params['ToolDiameter']})")
    if params.get("Scallop") is not None and not float(params["Scallop"]) > 0:
        raise InputError("scallop", f"must be > 0 mm (got {params['Scallop']})")
    if params.get("Post") is not None:
        from LastWorkbench.core.toolpath.post import load_machine
        load_machine(params["Post"])
    last_shape(last_obj)
    obj = doc.addObject("Path::FeaturePython", name)
    ToolpathProxy(obj)
    obj.Last = last_obj
    for k, v in params.items():
        if v is not None:
            setattr(obj, k, v)
    if FreeCAD.GuiUp:
        obj.ViewObject.Proxy = 0          # Path's own view provider draws the moves
    doc.recompute()
    if obj.State and "Invalid" in obj.State:
        raise LastWBError(obj.Label, "the toolpath could not be computed (see the report view)")
    return obj


def write_program(obj, path):
    with atomic_open(path, "w", encoding="ascii") as fh:
        fh.write(obj.GCode)
    return path
