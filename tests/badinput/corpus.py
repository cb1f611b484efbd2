"""The bad-input corpus, written into a test's folder at test time (no committed binaries).

make_corpus(folder) -> {name: Case}.  Each case is a file a user could hand to the CLI and
the fragment its one-line error must hold (several allowed: a file may be refused for
either of two equally true reasons).  Scans are derived from the bundled sample foot so
that everything but the defect under test is plausible.
"""
import json
import math
import os
import struct
import zipfile
from dataclasses import dataclass

import numpy as np

from LastWorkbench.core.scanio import read_scan, write_ply, write_stl, write_xyz

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SAMPLE = os.path.join(ROOT, "resources", "samples", "foot_right.stl")
SAMPLE_LEFT = os.path.join(ROOT, "resources", "samples", "foot_hallux_valgus_left.ply")


@dataclass
class Case:
    path: str
    expect: tuple          # any of these fragments (lower case) in the error line
    why: str = ""


_cache = {}


def sample():
    if "right" not in _cache:
        _cache["right"] = read_scan(SAMPLE)
        _cache["left"] = read_scan(SAMPLE_LEFT)
    return _cache["right"], _cache["left"]


def _box_cloud(n=20000, size=(260.0, 100.0, 80.0), seed=3):
    """Points on the faces of a shoe-box-sized box: foot-sized, but not a foot."""
    rng = np.random.default_rng(seed)
    L = np.array(size)
    pts = rng.uniform(0, 1, (n, 3)) * L
    axis = rng.integers(0, 3, n)
    side = rng.integers(0, 2, n)
    pts[np.arange(n), axis] = side * L[axis]
    return pts


def _tube(section, length=260.0, rings=131):
    """A mesh swept along scanner x (the sample's long axis) with the given (k, 2) section
    in the y-z plane, closed by a fan at each end: every cut across x is `section`."""
    k = len(section)
    xs = np.linspace(0, length, rings)
    ring = np.c_[np.zeros(k), section]
    verts = np.vstack([ring + [x, 0, 0] for x in xs])
    c = section.mean(axis=0)
    verts = np.vstack([verts, [0, *c], [length, *c]])
    a, b = len(verts) - 2, len(verts) - 1
    faces = []
    for i in range(rings - 1):
        for j in range(k):
            p, q = i * k + j, i * k + (j + 1) % k
            faces += [[p, q, q + k], [p, q + k, p + k]]
    last = (rings - 1) * k
    faces += [[a, (j + 1) % k, j] for j in range(k)]
    faces += [[b, last + j, last + (j + 1) % k] for j in range(k)]
    return verts, np.array(faces)


def _figure_eight(k=160, a=50.0, b=30.0):
    """A lemniscate of Gerono: a closed section that crosses itself at its centre."""
    t = np.linspace(0, 2 * np.pi, k, endpoint=False)
    return np.c_[a * np.sin(t), b * np.sin(t) * np.cos(t) + 40.0]


def make_corpus(folder):
    """Write every case into `folder`; returns {name: Case}."""
    os.makedirs(folder, exist_ok=True)
    right, left = sample()
    v, f = right.points, right.faces
    p = lambda name: os.path.join(folder, name)                   # noqa: E731
    cases = {}

    def add(name, expect, why=""):
        frags = (expect,) if isinstance(expect, str) else expect
        cases[name.replace(".", "_")] = Case(p(name), tuple(e.lower() for e in frags), why)

    # empty and truncated files
    for ext in ("stl", "ply", "obj", "xyz"):
        open(p(f"empty.{ext}"), "wb").close()
        add(f"empty.{ext}", "empty file")
    with open(SAMPLE, "rb") as fh:
        stl = fh.read()
    with open(p("truncated_binary.stl"), "wb") as fh:
        fh.write(stl[: len(stl) // 2 + 17])
    add("truncated_binary.stl", "truncated")
    with open(p("header_only.stl"), "wb") as fh:
        fh.write(stl[:84])
    add("header_only.stl", ("truncated", "no triangles"))
    write_ply(p("full.ply"), v, f, binary=True)
    with open(p("full.ply"), "rb") as fh:
        ply = fh.read()
    os.remove(p("full.ply"))
    with open(p("truncated_binary.ply"), "wb") as fh:
        fh.write(ply[: int(len(ply) * 0.6)])
    add("truncated_binary.ply", "truncated")
    head_end = ply.index(b"end_header")
    with open(p("truncated_header.ply"), "wb") as fh:
        fh.write(ply[:head_end - 5])
    add("truncated_header.ply", "end_header")
    write_stl(p("ascii.stl"), v[:2000], f[(f < 2000).all(axis=1)][:3000], binary=False)
    with open(p("ascii.stl"), "rb") as fh:
        txt = fh.read()
    os.remove(p("ascii.stl"))
    with open(p("truncated_ascii.stl"), "wb") as fh:
        fh.write(txt[: len(txt) // 2])
    add("truncated_ascii.stl", ("truncated", "malformed"))
    # a header that claims far more data than any file holds (must not allocate it)
    with open(p("huge_count.stl"), "wb") as fh:
        fh.write(b"x" * 80 + struct.pack("<I", 2 ** 32 - 1) + stl[84:84 + 50 * 200])
    add("huge_count.stl", "truncated")
    with open(p("huge_count.ply"), "wb") as fh:
        fh.write(b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\n"
                 b"property float x\nproperty float y\nproperty float z\nend_header\n"
                 + np.zeros(300, "<f4").tobytes())
    add("huge_count.ply", "truncated")
    # not scans at all
    with open(p("random_bytes.stl"), "wb") as fh:
        fh.write(np.random.default_rng(7).integers(0, 256, 30011, dtype=np.uint8).tobytes())
    add("random_bytes.stl", ("not an stl", "truncated"))
    with open(p("text.ply"), "w") as fh:
        fh.write("hello, this is not a scan\n")
    add("text.ply", "not a ply")
    with open(p("unknown.step"), "w") as fh:
        fh.write("ISO-10303-21;\n")
    add("unknown.step", "unknown extension")
    # NaN and Inf
    bad = v.copy()
    bad[123, 1] = np.nan
    write_ply(p("nan.ply"), bad, f, binary=False)
    add("nan.ply", "nan or inf")
    bad = v.copy()
    bad[7, 0] = np.inf
    write_stl(p("inf.stl"), bad, f)
    add("inf.stl", "nan or inf")
    bad = v[::4].copy()
    bad[::1000, 2] = np.nan
    write_xyz(p("nan.xyz"), bad)
    add("nan.xyz", "nan or inf")
    # too little data
    write_xyz(p("ten_points.xyz"), v[::3841][:10])
    add("ten_points.xyz", "only 10 points")
    same = np.repeat(v[:1], 500, axis=0)
    write_xyz(p("one_point_repeated.xyz"), same)
    add("one_point_repeated.xyz", ("not a foot length", "degenerate", "no extent"))
    # wrong sizes: a foot in km, a speck
    write_stl(p("kilometres.stl"), v / 1e6, f)
    add("kilometres.stl", "not a foot length")
    write_stl(p("huge_coordinates.stl"), v * 1e30, f)
    add("huge_coordinates.stl", "not a foot length")
    # two feet in one file, side by side as some scanners deliver them
    lv = left.points + [0.0, 140.0, 0.0]
    write_stl(p("two_feet.stl"), np.vstack([v, lv]), np.vstack([f, left.faces + len(v)]))
    add("two_feet.stl", ("two feet", "separate", "bodies"))
    pts = np.vstack([v[::2], lv[::2]])
    write_xyz(p("two_feet.xyz"), pts)
    add("two_feet.xyz", ("two feet", "separate", "bodies"))
    # foot-sized things that are not feet
    write_xyz(p("box_cloud.xyz"), _box_cloud())
    add("box_cloud.xyz", ("not a foot", "cut off", "no heel", "no toe"))
    # open sections: the sample with its sole cut off (a shell, every section an arc)
    keep = (v[f][:, :, 2] > 25.0).all(axis=1)
    write_stl(p("open_sections.stl"), v, f[keep])
    add("open_sections.stl", ("open", "not a foot", "cut off", "sole"))
    # self-intersecting sections: a figure-eight swept over a foot's length
    tv, tf = _tube(_figure_eight())
    write_stl(p("self_intersecting.stl"), tv, tf)
    add("self_intersecting.stl", ("self-intersect", "not a foot", "cut off", "crosses itself"))
    # a corrupted FreeCAD document: a zip whose Document.xml is junk
    with zipfile.ZipFile(p("corrupted.FCStd"), "w") as z:
        z.writestr("Document.xml", b"\x00\x01junk<Document><Objects")
        z.writestr("MeshKernel.bms", os.urandom(999))
    add("corrupted.FCStd", ("unknown extension", "corrupt", "not a freecad"))
    with open(p("not_a_zip.FCStd"), "wb") as fh:
        fh.write(b"PK\x03\x04" + os.urandom(500))
    add("not_a_zip.FCStd", ("unknown extension", "corrupt", "not a freecad"))
    return cases


# units that should be converted, not refused: the sample in metres and in inches
def units_cases(folder):
    right, _ = sample()
    out = {}
    for unit, factor in (("m", 1000.0), ("in", 25.4), ("cm", 10.0)):
        path = os.path.join(folder, f"foot_{unit}.stl")
        write_stl(path, right.points / factor, right.faces)
        out[unit] = path
    return out


# allowance overrides no last could have (customize --allowances)
ABSURD_ALLOWANCES = {
    "ball_500": ({"girth_allowance": {"ball": 500}}, "outside"),
    "negative_toe": ({"toe_allowance": -40}, "outside"),
    "string": ({"heel_height": "high"}, "expected a number"),
    "nan": ({"toe_spring": math.nan}, "expected a number"),
    "infinite": ({"girth_allowance.waist": math.inf}, "outside"),
    "unknown_rule": ({"girth_allowance.ankle": 3}, "unknown rule"),
    "bool": ({"heel_allowance": True}, "expected a number"),
    "list": ([1, 2, 3], "expected a dict"),
    "style": ({"style": {"toe_shape": "hexagonal"}}, "not one of"),
    "nested_junk": ({"min_clearance": {"toe_box": {"value": 1e9}}}, "outside"),
}


def write_allowances(folder):
    """{name: (path, fragment)} allowance files, plus a non-JSON and an empty one."""
    out = {}
    for name, (doc, frag) in ABSURD_ALLOWANCES.items():
        path = os.path.join(folder, f"allow_{name}.json")
        with open(path, "w") as fh:
            json.dump(doc, fh)          # NaN/Infinity: Python's JSON, as such files occur
        out[name] = (path, frag)
    for name, text, frag in (("not_json", "{girth: +3", "not valid json"),
                             ("empty", "", "not valid json")):
        path = os.path.join(folder, f"allow_{name}.json")
        with open(path, "w") as fh:
            fh.write(text)
        out[name] = (path, frag)
    out["missing"] = (os.path.join(folder, "allow_missing.json"), "no such file")
    return out
