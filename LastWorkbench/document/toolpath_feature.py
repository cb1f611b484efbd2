"""The toolpath as a FreeCAD Path object (Path::FeaturePython): the G-code of our post,
as Path.Command objects that the Path/CAM workbench shows and edits.

FreeCAD's own CAM has no G93 and cannot simulate a rotary axis; this object is built
from our program (rotary moves as A words, inverse-time feeds as G93 blocks), so the
commands in the document are exactly the lines in the .ngc file.  The module is `Path`
in 0.20 and in 1.x (where the workbench is called CAM, and `Path` is a package over
the C++ `PathApp`).

Where the Path is drawn: FreeCAD draws a move with an A word as the tool position
turned back by -A about the X axis through Path.Center (PathSegmentWalker), i.e. the
cutter's track on the part as it stands at A = 0 in the machine.  The object's
Placement (machine_placement) takes that frame onto the last in the document (the
inverse of the part-to-machine transform of the plan), so the Path lies on the
LastSolid; the words, and the .ngc written from GCode, stay in the machine frame.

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
    """The module with Path.Path and Path.Command: `Path` on 0.20 (the C++ module) and on
    1.x (the CAM package, `from PathApp import *`); `PathApp` itself when the package
    is there without its C++ names (a 1.x build whose CAM package failed half-way).
    Raises a one-line error when FreeCAD has neither."""
    import importlib
    problems = []
    for name in ("Path", "PathApp"):
        try:
            module = importlib.import_module(name)
        except ImportError as exc:
            problems.append(f"{name}: {exc}")
            continue
        if hasattr(module, "Command") and hasattr(module, "Path"):
            return module
        problems.append(f"{name} has no Path.Command")
    raise LastWBError("FreeCAD", "the Path (CAM) module is missing (" + "; ".join(problems) + ")")


def cam_workbench():
    """FreeCAD's name of the workbench that edits Path objects: CAMWorkbench from 1.0 on,
    PathWorkbench before (the Python module stayed `Path`)."""
    from LastWorkbench.freecad_env import freecad_version
    return "CAMWorkbench" if freecad_version() >= (1, 0) else "PathWorkbench"


def machine_placement(frame, machine):
    """The Placement taking the Path as FreeCAD draws it (machine words, turned back by
    -A about X: the part frame at A = 0) onto the last in the frame it was planned in
    (its own: the Toolpath multiplies the last's Placement in front), or None when no
    rigid placement does (the machine file's axes are not X axial, Z radial, A about X,
    or its A turns against FreeCAD's right-hand rule about its axial direction, which
    would draw a mirror image).

    part = R (p - origin) (strategy.part_frame); the tip at part angle a, axial z and
    radius tip is (tip sin a, tip cos a, z) in the part frame (droptool's u(a)), and
    the machine words are X = sx z + ox, Z = sr tip + oz, A = sa a, drawn at
    (X, sr tip sin A, sr tip cos A) about the centre (ox, 0, oz)."""
    import numpy as np
    ax = machine["axes"]
    if (ax["axial"]["letter"], ax["radial"]["letter"], ax["rotary"]["letter"]) != ("X", "Z", "A"):
        return None
    sx, sr, sa = (float(np.sign(ax[k].get("sign", 1)) or 1.0) for k in ("axial", "radial", "rotary"))
    centre = np.array([float(ax["axial"].get("offset", 0.0)), 0.0, float(ax["radial"].get("offset", 0.0))])
    to_part = np.array([[0.0, sa * sr, 0.0], [0.0, 0.0, sr], [sx, 0.0, 0.0]])
    rot = np.asarray(frame["rotation"], float).T @ to_part
    if np.linalg.det(rot) < 0:
        return None
    move = np.asarray(frame["origin"], float) - rot @ centre
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rot, move
    return FreeCAD.Placement(FreeCAD.Matrix(*m.ravel().tolist()))


def rotation_centre(machine):
    """The A axis in machine words (Path.Center, about which FreeCAD turns A moves)."""
    ax = machine["axes"]
    return FreeCAD.Vector(0.0, 0.0, float(ax["radial"].get("offset", 0.0)))


def read_shape(path):
    import Part
    try:
        shape = Part.read(str(path))
    except Exception as exc:           # OCCT raises its own types
        raise InputError(path, f"cannot read the last ({exc})")
    if shape.isNull() or not shape.Solids:
        raise InputError(path, "no solid in the file (a last is one closed solid)")
    return shape


def shape_mesh(shape, tolerance=0.05, info=None):
    """(vertices, faces) of the shape, every facet within `tolerance` mm of the surface
    (see shape_mesh_surface)."""
    return shape_mesh_surface(shape, tolerance, info)[:2]


def shape_mesh_surface(shape, tolerance=0.05, info=None):
    """(vertices, faces, surface) of the shape, every facet within `tolerance` mm of
    the surface; `surface` is the last's B-spline (core.toolpath.surface.Surface, on
    which the planner finishes its cutter locations) or None.

    A last from our pipeline (one periodic B-spline face closed on its heel point and toe
    tip, or with planar caps) is meshed from its B-spline by core.toolpath.tessellate,
    which checks every facet against the surface: OCCT's mesher (MeshPart) left facets
    0.42 mm inside such a last at LinearDeflection 0.05 (and at 0.02), and the cutter
    follows the mesh.  Any other shape goes to MeshPart.  `info` (a dict) gets the mesher
    and the deviation it guarantees."""
    import numpy as np
    if not tolerance > 0:
        raise InputError("mesh tolerance", f"must be > 0 mm (got {tolerance})")
    info = {} if info is None else info
    surface = last_surface(shape)
    if surface is not None:
        from LastWorkbench.core.toolpath.tessellate import tessellate
        v, f, dev = tessellate(surface, float(tolerance))
        # the poles are read off the face's surface: check a few vertices lie on the
        # shape itself (a located face would not; then OCCT meshes it)
        import Part
        probe = v[np.linspace(0, len(v) - 1, 12).astype(int)]
        if max(shape.distToShape(Part.Vertex(*map(float, p)))[0] for p in probe) < 1e-4:
            info.update(mesher="the last's B-spline surface, every facet checked against it",
                        max_deviation_mm=float(dev),
                        cutter_locations="on the B-spline surface (found on the mesh, finished on the surface)")
            return v, f, surface
    import MeshPart
    m = MeshPart.meshFromShape(Shape=shape, LinearDeflection=float(tolerance),
                               AngularDeflection=0.5, Relative=False)
    pts, tris = m.Topology
    info.update(mesher="FreeCAD MeshPart, LinearDeflection (facets not checked against the surface)",
                cutter_locations="on the mesh")
    return np.array([tuple(p) for p in pts], float), np.array(tris, np.int64), None


def last_surface(shape):
    """core.toolpath.surface.Surface of a last skinned by core/skin.py (one B-spline
    face periodic in u, non-rational, closed at both ends by collapsed pole rows or at
    most two planar caps), or None for any other shape."""
    from LastWorkbench.core.toolpath.surface import Surface
    import numpy as np
    faces = shape.Faces
    bs = [fc for fc in faces if fc.Surface.__class__.__name__ == "BSplineSurface"]
    if len(bs) != 1 or len(faces) > 3:
        return None
    if any(fc.Surface.__class__.__name__ != "Plane" for fc in faces if fc is not bs[0]):
        return None
    s = bs[0].Surface
    if not s.isUPeriodic() or s.isVPeriodic() or s.isURational() or s.isVRational():
        return None
    closed = sum(1 for e in bs[0].Edges if e.Degenerated)
    if closed + (len(faces) - 1) != 2:
        return None
    poles = np.array([[tuple(p) for p in row] for row in s.getPoles()], float)
    try:
        return Surface(poles, s.getUKnots(), s.getUMultiplicities(), s.getVKnots(),
                       s.getVMultiplicities(), s.UDegree, s.VDegree)
    except InputError:
        return None


def last_shape(obj):
    shape = getattr(obj, "Shape", None)
    if shape is None or shape.isNull() or not shape.Solids:
        raise InputError(getattr(obj, "Label", "last"), "the linked object has no solid")
    return shape


def last_local(obj):
    """(the last's solid in its own frame, its placement in the document).

    The plan works in the last's own frame (a LastSolid: heel to toe along +Z, the frame
    `lastwb customize` writes last.step in), whatever pose the foot scan put it in; the
    Path's Placement then carries the program back onto the last in the document."""
    shape = last_shape(obj)
    local = shape.copy()
    local.Placement = FreeCAD.Placement()
    return local, shape.Placement


def path_from_gcode(text, centre=None):
    """A Path.Path holding every block of the program (comments included); `centre` is
    the point FreeCAD turns A moves about (the A axis in machine words)."""
    Path = path_module()
    p = Path.Path()
    p.setFromGCode(text)
    if centre is not None:
        p.Center = centre
    return p


def count_path_moves(path):
    return sum(1 for c in path.Commands if c.Name in ("G0", "G1", "G00", "G01"))


def _workers():
    """Worker processes for the cutter locations: every core under freecadcmd and
    headless scripts, one in the GUI (core/toolpath/parallel.py: a forked Qt process is
    not safe to run)."""
    import FreeCAD
    if getattr(FreeCAD, "GuiUp", False):
        return 1
    from LastWorkbench.core.toolpath.parallel import default_workers
    return default_workers()


def compute(shape, tool_diameter, scallop, post="linuxcnc", mesh_tolerance=0.05, roughing=True,
            simulate=True, sim_angles=None, sim_dz=0.1, map_png=None):
    """Plan, post and (optionally) simulate: (toolpath, gcode text, report dict).  The
    simulation's meridians are stock.SIM_MERIDIANS unless given, as the CLI's."""
    from LastWorkbench.core.toolpath.post import gcode, load_machine
    from LastWorkbench.core.toolpath.stock import SIM_MERIDIANS, simulate as run_sim
    from LastWorkbench.core.toolpath.strategy import plan
    machine = load_machine(post)
    mesh = {"tolerance_mm": mesh_tolerance}
    v, f, surface = shape_mesh_surface(shape, mesh_tolerance, mesh)
    tp = plan(v, f, tool_diameter, scallop, machine, roughing=roughing, surface=surface,
              mesh_tolerance=mesh_tolerance, workers=_workers())
    text = gcode(tp, machine)
    report = {"tool_diameter_mm": tp.tool.diameter, "stepover_mm": tp.stepover,
              "n_cutter_locations": tp.n_cutter_locations, "machine": machine["name"],
              "mesh": dict(mesh, triangles=int(len(f)))}
    if simulate:
        sim, _, _ = run_sim(tp, machine, n_theta=sim_angles or SIM_MERIDIANS, dz=sim_dz, map_png=map_png)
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
        result("App::PropertyString", "PathFrame",
               "where the Path is drawn: on the part (Placement = machine to document), or in "
               "the machine frame"),
    )

    result = None          # the last report: not saved (a reopened object has None until recomputed)

    def setup_properties(self, obj):
        super().setup_properties(obj)
        obj.setEditorMode("Placement", 1)      # set by execute from the plan's part frame

    def execute(self, obj):
        if obj.Last is None:
            return
        from LastWorkbench.core.toolpath.post import cycle_time_s, load_machine
        local, placed = last_local(obj.Last)
        tp, text, report = compute(local, float(obj.ToolDiameter), float(obj.Scallop),
                                   obj.Post, float(obj.MeshTolerance), bool(obj.Roughing),
                                   simulate=bool(obj.Simulate))
        machine = load_machine(obj.Post)
        obj.Path = path_from_gcode(text, rotation_centre(machine))
        obj.GCode = text
        place = machine_placement(tp.frame, machine)
        if place is None:
            obj.Placement = placed
            obj.PathFrame = "machine"
            FreeCAD.Console.PrintWarning(
                f"{obj.Label}: the axes of {machine['name']} are not X axial, Z radial, A about X "
                "turning right-handed: the Path is drawn in the machine frame, off the last\n")
        else:
            obj.Placement = placed.multiply(place)
            obj.PathFrame = "part"
        obj.CutterLocations = tp.n_cutter_locations
        obj.StepoverMin = float(tp.stepover["min"])
        obj.StepoverMax = float(tp.stepover["max"])
        obj.CycleTime = float(report.get("cycle_time_s", cycle_time_s(tp, machine)))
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
