"""Importers on random and odd-but-valid files: a Scan that holds exactly the data, or an
InputError (a one-line LastWBError), never any other exception."""
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from LastWorkbench.core.errors import InputError, LastWBError
from LastWorkbench.core.scanio import EXTENSIONS, read_scan

PROPERTY = settings(max_examples=100, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow, HealthCheck.data_too_large])


def read_or_refuse(path, **kw):
    """The Scan, or None when refused the only allowed way."""
    try:
        scan = read_scan(path, **kw)
    except InputError as exc:
        msg = str(exc)
        assert msg.startswith(f"{path}: ") and "\n" not in msg and len(msg) < 600
        return None
    assert np.isfinite(scan.points).all()
    if scan.faces is not None:
        assert scan.faces.min() >= 0 and scan.faces.max() < len(scan.points)
    return scan


@PROPERTY
@given(ext=st.sampled_from(EXTENSIONS + (".fcstd",)), data=st.binary(max_size=3000),
       prefix=st.sampled_from([b"", b"solid ", b"ply\n", b"ply\nformat ascii 1.0\n",
                               b"ply\nformat binary_little_endian 1.0\nelement vertex 3\n",
                               b"# .PCD v0.7\nFIELDS x y z\nDATA ascii\n", b"v 1 2 3\n", b"PK\x03\x04"]),
       foot=st.booleans())
def test_random_bytes(tmp_path, ext, data, prefix, foot):
    path = tmp_path / f"junk{ext}"
    path.write_bytes(prefix + data)
    if ext == ".fcstd":
        from LastWorkbench.cli.scanfile import read_fcstd
        try:
            read_fcstd(path)
        except LastWBError as exc:
            assert "\n" not in str(exc)
        return
    read_or_refuse(path, **({} if foot else {"min_points": 1}))


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False, width=32)
point_rows = st.lists(st.tuples(finite, finite, finite), min_size=1, max_size=60)


@PROPERTY
@given(rows=point_rows, sep=st.sampled_from([" ", "\t", ",", ";", "  ", " , "]),
       newline=st.sampled_from(["\n", "\r\n"]), header=st.sampled_from(["", "x y z", "//X,Y,Z", "# scan"]),
       extra=st.integers(0, 3), blank=st.booleans(), ext=st.sampled_from([".xyz", ".asc", ".csv", ".txt"]))
def test_odd_point_lists(tmp_path, rows, sep, newline, header, extra, blank, ext):
    """Separators, CRLF, headers, extra columns (intensity, colour), blank lines."""
    lines = [header] if header else []
    for k, r in enumerate(rows):
        cols = [repr(float(v)) for v in r] + ["7"] * extra
        lines.append(sep.join(cols))
        if blank and k % 7 == 3:
            lines.append("")
    path = tmp_path / f"odd{ext}"
    path.write_text(newline.join(lines) + newline)
    scan = read_or_refuse(path, min_points=1)
    if scan is not None:
        np.testing.assert_array_equal(scan.points, np.array(rows, float))


_PLY = {"float": "<f4", "double": "<f8", "int": "<i4", "short": "<i2", "uchar": "u1"}


@PROPERTY
@given(rows=point_rows, coord=st.sampled_from(["float", "double"]), binary=st.booleans(),
       before=st.lists(st.sampled_from(list(_PLY)), max_size=3),
       after=st.lists(st.sampled_from(list(_PLY)), max_size=3),
       comments=st.lists(st.text("abc xyz 019", max_size=20), max_size=3),
       faces=st.integers(0, 5), other_element=st.booleans())
def test_odd_plys(tmp_path, rows, coord, binary, before, after, comments, faces, other_element):
    """Extra properties around x y z, comments, a foreign element, faces: read exactly."""
    n = len(rows)
    props = [(f"a{i}", t) for i, t in enumerate(before)] + [(c, coord) for c in "xyz"] + \
            [(f"b{i}", t) for i, t in enumerate(after)]
    head = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0"]
    head += [f"comment {c}" for c in comments]
    head.append(f"element vertex {n}")
    head += [f"property {t} {name}" for name, t in props]
    rng = np.random.default_rng(n)
    tri = rng.integers(0, n, (faces if n >= 1 else 0, 3))
    if len(tri):
        head += [f"element face {len(tri)}", "property list uchar int vertex_indices"]
    if other_element:
        head += ["element camera 1", "property float fx"]
    head.append("end_header")
    pts = np.array(rows, float)
    if coord == "float":
        pts = pts.astype(np.float32).astype(float)
    body = b""
    if binary:
        rec = np.zeros(n, [(name, _PLY[t]) for name, t in props])
        for i, c in enumerate("xyz"):
            rec[c] = pts[:, i]
        body += rec.tobytes()
        for f in tri:
            body += struct.pack("<B3i", 3, *f)
        if other_element:
            body += struct.pack("<f", 1.5)
    else:
        text = []
        for r in pts:
            vals = {c: repr(float(v)) for c, v in zip("xyz", r)}
            text.append(" ".join(vals.get(name, "1") for name, _ in props))
        text += [f"3 {a} {b} {c}" for a, b, c in tri]
        if other_element:
            text.append("1.5")
        body = ("\n".join(text) + "\n").encode()
    path = tmp_path / "odd.ply"
    path.write_bytes(("\n".join(head) + "\n").encode() + body)
    scan = read_or_refuse(path, min_points=1)
    assert scan is not None, "a valid PLY was refused"
    np.testing.assert_array_equal(scan.points, pts)


@PROPERTY
@given(rows=st.lists(st.tuples(finite, finite, finite), min_size=3, max_size=60),
       header=st.binary(min_size=80, max_size=80), count=st.sampled_from(["right", "zero", "more", "less"]),
       attr=st.integers(0, 65535))
def test_odd_binary_stls(tmp_path, rows, header, count, attr):
    """Any 80-byte header (even 'solid...'), a zero or wrong triangle count, attribute bytes."""
    v = np.array(rows, np.float32)[: len(rows) // 3 * 3].reshape(-1, 3, 3)
    n = len(v)
    rec = np.zeros(n, [("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["v"] = v
    rec["attr"] = attr
    stated = {"right": n, "zero": 0, "more": n + 1, "less": max(n - 1, 0)}[count]
    path = tmp_path / "odd.stl"
    path.write_bytes(header + struct.pack("<I", stated) + rec.tobytes())
    scan = read_or_refuse(path, min_points=1)
    if scan is not None and count in ("right", "zero"):
        # every corner of a kept triangle is a read point (degenerate triangles dropped)
        corners = {tuple(c) for t in v.astype(float) for c in t}
        assert {tuple(p) for p in scan.points} <= corners
