"""Scan file reading and writing: every format round-trips, every bad file is an InputError."""
import os
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from LastWorkbench.core import scanio
from LastWorkbench.core.errors import InputError
from LastWorkbench.core.scanio import (read_ply_vertex_props, read_scan, write_obj, write_pcd,
                                       write_ply, write_stl, write_xyz)


# ------------------------------------------------------------------------ test meshes

def icosphere(subdiv=2, radius=100.0, centre=(10.0, -20.0, 30.0)):
    """Closed triangle mesh, 162 vertices and 320 faces at subdiv=2."""
    t = (1 + 5 ** 0.5) / 2
    verts = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
             [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    faces = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
             [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
             [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    verts = [np.array(v, float) / np.linalg.norm(v) for v in verts]
    for _ in range(subdiv):
        cache, new_faces = {}, []

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                cache[key] = len(verts) - 1
            return cache[key]

        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new_faces += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        faces = new_faces
    return np.array(verts) * radius + centre, np.array(faces, np.int64)


def quad_torus(nu=12, nv=10, big=100.0, small=30.0):
    """Closed quad mesh (120 vertices, 120 quads) for the polygon paths."""
    u, v = np.meshgrid(np.arange(nu) * 2 * np.pi / nu, np.arange(nv) * 2 * np.pi / nv,
                       indexing="ij")
    pts = np.stack([(big + small * np.cos(v)) * np.cos(u), (big + small * np.cos(v)) * np.sin(u),
                    small * np.sin(v)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = i * nv + j
    b = ((i + 1) % nu) * nv + j
    c = ((i + 1) % nu) * nv + (j + 1) % nv
    d = i * nv + (j + 1) % nv
    return pts, np.stack([a, b, c, d], axis=-1).reshape(-1, 4)


def fan(quads):
    return np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=1).reshape(-1, 3)


V, F = icosphere()
QV, QF = quad_torus()


def cloud(n=500, seed=0):
    return np.random.default_rng(seed).normal(scale=80.0, size=(n, 3))


def assert_stl_mesh(scan, verts, faces, dtype):
    """STL welds corners and renumbers vertices: compare triangles by their coordinates."""
    expected = verts.astype(dtype).astype(np.float64)
    assert scan.points.dtype == np.float64 and scan.faces.dtype == np.int64
    assert len(scan.points) == len(verts)
    np.testing.assert_array_equal(scan.points[scan.faces], expected[faces])


def raises_input(path, *fragments, **kw):
    """read_scan must fail with an InputError naming the file and the problem."""
    with pytest.raises(InputError) as info:
        read_scan(path, **kw)
    msg = str(info.value)
    assert msg.startswith(f"{path}: "), msg
    assert "\n" not in msg
    for frag in fragments:
        assert frag in msg, msg
    return msg


# ----------------------------------------------------------------------------- STL

@pytest.mark.parametrize("binary", [True, False])
def test_stl_round_trip(tmp_path, binary):
    path = tmp_path / "ball.stl"
    write_stl(path, V, F, binary=binary)
    scan = read_scan(path)
    assert scan.source == str(path) and scan.notes == []
    # binary STL is float32; ASCII is written with repr() and read back exactly
    assert_stl_mesh(scan, V, F, np.float32 if binary else np.float64)
    assert len(scan.faces) == len(F)


def test_binary_stl_whose_header_starts_with_solid(tmp_path):
    path = tmp_path / "solid.stl"
    write_stl(path, V, F)
    data = bytearray(path.read_bytes())
    data[:80] = b"solid exported by a scanner that ignores the spec".ljust(80, b" ")
    path.write_bytes(bytes(data))
    assert_stl_mesh(read_scan(path), V, F, np.float32)


def test_stl_merges_duplicates_and_drops_degenerate_triangles(tmp_path):
    # every triangle stored with its own copy of each corner, plus two collapsed triangles
    verts = V[F].reshape(-1, 3)
    faces = np.arange(len(verts)).reshape(-1, 3)
    verts = np.vstack([verts, V[[0, 0, 5]], V[[7, 8, 7]]])
    faces = np.vstack([faces, len(faces) * 3 + np.arange(6).reshape(2, 3)])
    path = tmp_path / "soup.STL"                                  # extension case ignored
    write_stl(path, verts, faces)
    scan = read_scan(path)
    assert len(scan.points) == len(V) and len(scan.faces) == len(F)
    np.testing.assert_array_equal(scan.points[scan.faces], V.astype(np.float32)[F])


def test_stl_negative_zero_merges_with_zero(tmp_path):
    verts, faces = V.copy(), F
    verts[:, 0] -= verts[0, 0]                                    # vertex 0 at x == 0
    soup = verts[faces].reshape(-1, 3)
    soup[soup[:, 0] == 0, 0] *= -1.0                              # half the copies become -0.0
    soup[::2][soup[::2, 0] == 0, 0] = 0.0
    zero = soup[:, 0] == 0
    assert np.signbit(soup[zero, 0]).any() and not np.signbit(soup[zero, 0]).all()
    path = tmp_path / "zero.stl"
    write_stl(path, soup, np.arange(len(soup)).reshape(-1, 3))
    assert len(read_scan(path).points) == len(V)


def test_binary_stl_with_zero_triangle_count(tmp_path):
    path = tmp_path / "zero_count.stl"
    write_stl(path, V, F)
    data = bytearray(path.read_bytes())
    data[80:84] = bytes(4)                                        # exporter forgot the count
    path.write_bytes(bytes(data))
    assert_stl_mesh(read_scan(path), V, F, np.float32)


def test_stl_polygons_are_fanned_on_write(tmp_path):
    path = tmp_path / "torus.stl"
    write_stl(path, QV, QF, binary=False)
    assert_stl_mesh(read_scan(path), QV, fan(QF), np.float64)


# ----------------------------------------------------------------------------- PLY

@pytest.mark.parametrize("binary", [True, False])
def test_ply_mesh_round_trip_with_extra_props(tmp_path, binary):
    path = tmp_path / "ball.ply"
    section = np.arange(len(V)) % 7
    weight = np.linspace(0, 1, len(V)).astype(np.float32)
    write_ply(path, V, F, binary=binary, comments=["units mm", "two\nlines"],
              extra_vertex_props={"section": section, "weight": weight})
    scan = read_scan(path)
    np.testing.assert_array_equal(scan.points, V)                 # exact: double / repr()
    np.testing.assert_array_equal(scan.faces, F)
    props = read_ply_vertex_props(path)
    assert list(props) == ["x", "y", "z", "section", "weight"]
    np.testing.assert_array_equal(props["section"], section)
    assert props["section"].dtype.kind == "i"
    np.testing.assert_array_equal(props["weight"], weight)
    assert props["weight"].dtype == np.float32
    assert b"comment two\ncomment lines\n" in path.read_bytes()[:400]


@pytest.mark.parametrize("binary", [True, False])
def test_ply_point_cloud_round_trip(tmp_path, binary):
    pts = cloud()
    path = tmp_path / "cloud.ply"
    write_ply(path, pts, binary=binary)
    scan = read_scan(path)
    assert scan.faces is None and not scan.is_mesh
    np.testing.assert_array_equal(scan.points, pts)


def _props_ply_header(fmt, n, m, count_type="uchar", list_name="vertex_indices"):
    return (f"ply\r\nformat {fmt} 1.0\r\ncomment hand written\r\nobj_info test\r\n"
            f"element vertex {n}\r\nproperty float x\r\nproperty float y\r\nproperty float z\r\n"
            f"property float nx\r\nproperty float ny\r\nproperty float nz\r\n"
            f"property uchar red\r\nproperty uchar green\r\nproperty uchar blue\r\n"
            f"property int16 flags\r\nproperty float64 quality\r\n"
            f"element face {m}\r\nproperty list {count_type} int {list_name}\r\n"
            f"property uchar material\r\nend_header\r\n").encode()


@pytest.mark.parametrize("count_type", ["uchar", "int"])
def test_big_endian_ply_written_by_hand(tmp_path, count_type):
    verts = V.astype(np.float32)
    normals = (V - V.mean(0)) / 100.0
    head = _props_ply_header("binary_big_endian", len(V), len(F), count_type, "vertex_index")
    rows = [struct.pack(">6f3Bhd", *p, *nrm, i % 256, 7, 200, -i, i / 3.0)
            for i, (p, nrm) in enumerate(zip(verts, normals))]
    cfmt = ">B" if count_type == "uchar" else ">i"
    frows = [struct.pack(cfmt, 3) + struct.pack(">3iB", *f, 9) for f in F]
    path = tmp_path / "big.ply"
    path.write_bytes(head + b"".join(rows) + b"".join(frows))
    scan = read_scan(path)
    np.testing.assert_array_equal(scan.points, verts.astype(np.float64))
    np.testing.assert_array_equal(scan.faces, F)
    props = read_ply_vertex_props(path)
    np.testing.assert_array_equal(props["flags"], -np.arange(len(V)))
    np.testing.assert_array_equal(props["quality"], np.arange(len(V)) / 3.0)
    assert props["red"].dtype == np.uint8 and props["quality"].dtype.isnative


@pytest.mark.parametrize("fmt", ["binary_little_endian", "binary_big_endian", "ascii"])
def test_ply_polygons_of_mixed_size_are_fanned(tmp_path, fmt):
    # alternate quads with their two triangles: forces the variable-length row walk
    polys = []
    for k, q in enumerate(QF):
        polys += [list(q)] if k % 2 else [list(q[[0, 1, 2]]), list(q[[0, 2, 3]])]
    polys.append([0, 1])                                          # a 2-gon carries no area
    head = _props_ply_header(fmt, len(QV), len(polys))
    e = ">" if fmt == "binary_big_endian" else "<"
    if fmt == "ascii":
        body = "".join(f"{x!r} {y!r} {z!r} 0 0 1 1 2 3 -4 0.5\n" for x, y, z in QV)
        body += "".join(f"{len(p)} {' '.join(map(str, p))} 3\n" for p in polys)
        data = head + body.encode()
    else:
        data = head + b"".join(struct.pack(e + "6f3Bhd", *p, 0, 0, 1, 1, 2, 3, -4, 0.5)
                               for p in QV)
        data += b"".join(struct.pack(f"{e}B{len(p)}iB", len(p), *p, 3) for p in polys)
    path = tmp_path / "mixed.ply"
    path.write_bytes(data)
    scan = read_scan(path)
    # declared 'float': ASCII values are rounded to float32 like binary ones
    np.testing.assert_array_equal(scan.points, QV.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(scan.faces, fan(QF))


PLY_TYPES = ["char", "uchar", "short", "ushort", "int", "uint", "float", "double", "int8",
             "uint8", "int16", "uint16", "int32", "uint32", "float32", "float64"]


@pytest.mark.parametrize("fmt", ["binary_little_endian", "binary_big_endian", "ascii"])
def test_ply_every_property_type(tmp_path, fmt):
    codes = [scanio._PLY_TYPES[t] for t in PLY_TYPES]
    n = 120
    rng = np.random.default_rng(3)
    xyz = rng.normal(size=(n, 3)) * 50
    cols = [np.arange(n) % 100 - (50 if c[0] == "i" else 0) for c in codes]
    e = {"ascii": "<", "binary_little_endian": "<", "binary_big_endian": ">"}[fmt]
    dt = np.dtype([("x", e + "f8"), ("y", e + "f8"), ("z", e + "f8")]
                  + [(f"p_{t}", e + c) for t, c in zip(PLY_TYPES, codes)])
    rows = np.zeros(n, dt)
    rows["x"], rows["y"], rows["z"] = xyz.T
    for t, col in zip(PLY_TYPES, cols):
        rows[f"p_{t}"] = col
    head = (f"ply\nformat {fmt} 1.0\nelement vertex {n}\nproperty double x\n"
            f"property double y\nproperty double z\n"
            + "".join(f"property {t} p_{t}\n" for t in PLY_TYPES) + "end_header\n").encode()
    if fmt == "ascii":
        body = "".join(" ".join(repr(v.item()) for v in row) + "\n" for row in rows).encode()
    else:
        body = rows.tobytes()
    path = tmp_path / "types.ply"
    path.write_bytes(head + body)
    np.testing.assert_array_equal(read_scan(path).points, xyz)
    props = read_ply_vertex_props(path)
    for t, c, col in zip(PLY_TYPES, codes, cols):
        assert props[f"p_{t}"].dtype == np.dtype(c)
        np.testing.assert_array_equal(props[f"p_{t}"], col)


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian"])
def test_ply_vertex_lists_and_elements_around_the_mesh(tmp_path, fmt):
    tris = fan(QF)
    head = (f"ply\nformat {fmt} 1.0\nelement camera 1\nproperty float view_px\n"
            f"property list uchar int junk\nelement vertex {len(QV)}\nproperty double x\n"
            f"property double y\nproperty double z\nproperty list uchar float uv\n"
            f"element face {len(tris)}\nproperty list uchar int vertex_indices\n"
            f"element edge 2\nproperty int vertex1\nproperty int vertex2\nend_header\n")
    uv = [np.arange(2 + i % 2, dtype=np.float32) + i for i in range(len(QV))]
    if fmt == "ascii":
        body = "1.5 2 7 8\n" + "".join(
            f"{x!r} {y!r} {z!r} {len(u)} {' '.join(map(str, u))}\n" for (x, y, z), u in zip(QV, uv))
        body += "".join(f"3 {a} {b} {c}\n" for a, b, c in tris) + "0 1\n1 2\n"
        body = body.encode()
    else:
        body = struct.pack("<fB2i", 1.5, 2, 7, 8) + b"".join(
            struct.pack(f"<3dB{len(u)}f", *p, len(u), *u) for p, u in zip(QV, uv))
        body += b"".join(struct.pack("<B3i", 3, *f) for f in tris) + struct.pack("<4i", 0, 1, 1, 2)
    path = tmp_path / "lists.ply"
    path.write_bytes(head.encode() + body)
    scan = read_scan(path)
    assert scan.points.flags.writeable and scan.faces.flags.writeable
    np.testing.assert_array_equal(scan.points, QV)
    np.testing.assert_array_equal(scan.faces, tris)
    props = read_ply_vertex_props(path)
    assert props["uv"].dtype == object and len(props["uv"]) == len(QV)
    for got, want in zip(props["uv"], uv):
        np.testing.assert_array_equal(got, want)


def test_ply_constant_vertex_list_is_a_2d_array(tmp_path):
    pts = cloud(150)
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(pts)}\nproperty list uchar int ids\n"
            f"property double x\nproperty double y\nproperty double z\nend_header\n")
    body = "".join(f"2 {i} {-i} {x!r} {y!r} {z!r}\n" for i, (x, y, z) in enumerate(pts))
    path = tmp_path / "ids.ply"
    path.write_bytes(head.encode() + body.encode())
    np.testing.assert_array_equal(read_scan(path).points, pts)
    ids = read_ply_vertex_props(path)["ids"]
    np.testing.assert_array_equal(ids, np.stack([np.arange(150), -np.arange(150)], axis=1))


def test_ply_face_element_without_index_list(tmp_path):
    path = tmp_path / "nolist.ply"
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(V)}\nproperty double x\n"
            f"property double y\nproperty double z\nelement face 1\nproperty int a\n"
            f"end_header\n")
    body = "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in V)
    path.write_bytes(head.encode() + body.encode() + b"5\n")
    raises_input(path, "PLY face element has no 'vertex_indices' list")
    path.write_bytes(head.replace("property int a", "property list uchar int vertex_indices")
                     .encode() + body.encode() + b"3 1 2 2.5\n")
    raises_input(path, "declared int but holds 2.5")


# ----------------------------------------------------------------------------- OBJ

def test_obj_round_trip(tmp_path):
    path = tmp_path / "ball.obj"
    write_obj(path, V, F)
    scan = read_scan(path)
    np.testing.assert_array_equal(scan.points, V)
    np.testing.assert_array_equal(scan.faces, F)


def test_obj_with_texture_normals_negative_indices_and_quads(tmp_path):
    lines = ["# exported by hand", "mtllib foot.mtl", "o torus", "g half"]
    half = len(QV) // 2
    for p in QV[:half]:
        lines += [f"v {p[0]!r} {p[1]!r} {p[2]!r}", "vt 0.5 0.5", "vn 0 0 1"]
    lines.append("usemtl skin")
    for p in QV[half:]:
        lines.append(f"  v\t{p[0]!r} {p[1]!r} {p[2]!r} 1.0   # w and a comment")
    lines.append("s off")
    for k, (a, b, c, d) in enumerate(QF + 1):
        if k % 3 == 0:
            lines.append(f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c} {d}/{d}/{d}")
        elif k % 3 == 1:
            lines.append(f"f {a}//{a} {b}//{b} {c}//{c} {d}//{d}")
        else:                                 # relative to the vertices defined so far
            n = len(QV)
            lines.append(f"f {a - n - 1}/1 {b - n - 1}/1 {c - n - 1} {d - n - 1}")
    lines.append("l 1 2")
    path = tmp_path / "torus.obj"
    path.write_text("\r\n".join(lines) + "\r\n")
    scan = read_scan(path)
    np.testing.assert_array_equal(scan.points, QV)
    np.testing.assert_array_equal(scan.faces, fan(QF))


def test_obj_point_cloud_has_no_faces(tmp_path):
    path = tmp_path / "cloud.obj"
    write_obj(path, cloud(), None)
    scan = read_scan(path)
    assert scan.faces is None
    np.testing.assert_array_equal(scan.points, cloud())


def test_obj_with_colour_on_some_vertices_only(tmp_path):
    text = "".join(f"v {x!r} {y!r} {z!r}" + (" 0.5 0.5 0.5" if i % 3 == 0 else "") + "\n"
                   for i, (x, y, z) in enumerate(V))
    text += "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F)
    path = tmp_path / "colour.obj"
    path.write_text(text)
    scan = read_scan(path)
    np.testing.assert_array_equal(scan.points, V)
    np.testing.assert_array_equal(scan.faces, F)
    path.write_text("v 1 2\n" + text)
    raises_input(path, "OBJ vertex 1: 2 numbers")


# ----------------------------------------------------------------------- point lists

@pytest.mark.parametrize("ext", [".xyz", ".asc", ".txt", ".csv"])
def test_xyz_round_trip(tmp_path, ext):
    path = tmp_path / f"cloud{ext}"
    write_xyz(path, cloud())
    scan = read_scan(path)
    assert scan.faces is None
    np.testing.assert_array_equal(scan.points, cloud())


def test_csv_with_header_and_extra_columns(tmp_path):
    pts = cloud()
    text = "Scan export 2024\nx,y,z,nx,ny,nz\n" + "".join(
        f"{x:.6f}, {y:.6f}, {z:.6f},0,0,1\n" for x, y, z in pts)
    path = tmp_path / "cloud.csv"
    path.write_text(text)
    np.testing.assert_allclose(read_scan(path).points, pts, atol=5e-7)


def test_csv_header_names_choose_the_columns(tmp_path):
    pts = cloud()
    text = "id;Z;Y;X [mm]\n" + "".join(f"{i};{z!r};{y!r};{x!r}\n"
                                       for i, (x, y, z) in enumerate(pts))
    path = tmp_path / "named.csv"
    path.write_text(text)
    np.testing.assert_array_equal(read_scan(path).points, pts)


def test_csv_with_trailing_separators_and_crlf(tmp_path):
    pts = cloud()
    path = tmp_path / "sheet.csv"
    path.write_bytes(("X,Y,Z,\r\n" + "".join(f"{x!r},{y!r},{z!r},\r\n" for x, y, z in pts))
                     .encode())
    np.testing.assert_array_equal(read_scan(path).points, pts)


def test_semicolon_csv_with_decimal_commas(tmp_path):
    pts = np.round(cloud(), 3)
    text = "X;Y;Z\n" + "".join(f"{x:.3f};{y:.3f};{z:.3f}\n".replace(".", ",") for x, y, z in pts)
    path = tmp_path / "excel.csv"
    path.write_bytes(b"\xef\xbb\xbf" + text.encode())              # Excel writes a BOM
    np.testing.assert_allclose(read_scan(path).points, pts, atol=1e-9)


def test_whitespace_list_with_comments_labels_and_blank_lines(tmp_path):
    pts = cloud()
    rows = [f"pt{i}\t{x!r}  {y!r} {z!r} 255 0 0" for i, (x, y, z) in enumerate(pts)]
    rows.insert(10, "")
    rows.insert(20, "# a comment")
    path = tmp_path / "labelled.txt"
    path.write_text("// made by a scanner\n" + "\n".join(rows) + "\n\n")
    np.testing.assert_array_equal(read_scan(path).points, pts)


def test_utf16_point_list(tmp_path):
    pts = cloud()
    path = tmp_path / "windows.txt"
    path.write_bytes("x\ty\tz\r\n".encode("utf-16") + "".join(
        f"{x!r}\t{y!r}\t{z!r}\r\n" for x, y, z in pts).encode("utf-16-le"))
    np.testing.assert_array_equal(read_scan(path).points, pts)


# ----------------------------------------------------------------------------- PCD

@pytest.mark.parametrize("binary", [True, False])
def test_pcd_round_trip(tmp_path, binary):
    path = tmp_path / "cloud.pcd"
    write_pcd(path, cloud(), binary=binary)
    scan = read_scan(path)
    assert scan.faces is None
    np.testing.assert_array_equal(scan.points, cloud())


@pytest.mark.parametrize("binary", [True, False])
def test_pcd_with_other_fields_sizes_and_counts(tmp_path, binary):
    pts = cloud().astype(np.float32)
    n = len(pts)
    head = (f"# .PCD v0.7\nVERSION 0.7\nFIELDS rgb x y z normal label\nSIZE 4 4 4 4 4 2\n"
            f"TYPE F F F F F U\nCOUNT 1 1 1 1 3 1\nWIDTH {n}\nHEIGHT 1\n"
            f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {'binary' if binary else 'ascii'}\n")
    if binary:
        dt = np.dtype([("rgb", "<f4"), ("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                       ("n", "<f4", (3,)), ("label", "<u2")])
        rows = np.zeros(n, dt)
        rows["x"], rows["y"], rows["z"] = pts.T
        rows["label"] = 7
        body = rows.tobytes()
    else:
        body = "".join(f"4.2e-38 {x:.9g} {y:.9g} {z:.9g} 0 0 1 7\n" for x, y, z in pts).encode()
    path = tmp_path / "pcl.pcd"
    path.write_bytes(head.encode() + body)
    np.testing.assert_array_equal(read_scan(path).points, pts.astype(np.float64))


# ------------------------------------------------------------------------ bad input

def test_missing_empty_folder_and_unknown_extension(tmp_path):
    raises_input(tmp_path / "nope.stl", "file not found")
    (tmp_path / "empty.ply").write_bytes(b"")
    raises_input(tmp_path / "empty.ply", "empty file")
    (tmp_path / "scan.step").write_text("ISO-10303-21;")
    raises_input(tmp_path / "scan.step", "unknown extension '.step'", ".stl", ".ply")
    (tmp_path / "README").write_text("hello")
    raises_input(tmp_path / "README", "no file extension")
    (tmp_path / "dir.obj").mkdir()
    raises_input(tmp_path / "dir.obj", "folder")


def _truncate(path, nbytes):
    path.write_bytes(path.read_bytes()[:-nbytes])


def test_truncated_binary_stl(tmp_path):
    path = tmp_path / "cut.stl"
    write_stl(path, V, F)
    _truncate(path, 30)
    raises_input(path, f"truncated: header says {len(F)} triangles, file holds {len(F) - 1}")
    path.write_bytes(path.read_bytes()[:60])
    raises_input(path, "truncated", "84-byte header")


def test_truncated_ascii_stl(tmp_path):
    path = tmp_path / "cut.stl"
    write_stl(path, V, F, binary=False)
    text = path.read_bytes()
    path.write_bytes(text[:text.rindex(b"vertex")])
    raises_input(path, "ASCII STL truncated or malformed")


@pytest.mark.parametrize("binary", [True, False])
def test_truncated_ply(tmp_path, binary):
    path = tmp_path / "cut.ply"
    write_ply(path, V, F, binary=binary)
    _truncate(path, 20)
    raises_input(path, f"truncated: header says {len(F)} faces, file holds {len(F) - 2}")
    write_ply(path, V, binary=binary)
    _truncate(path, 30)                 # binary rows are 24 bytes, text rows about 55
    have = len(V) - (2 if binary else 1)
    raises_input(path, f"truncated: header says {len(V)} vertices, file holds {have}")


def test_truncated_variable_length_ply_faces(tmp_path):
    path = tmp_path / "cut.ply"
    write_ply(path, QV, QF)
    data = path.read_bytes()
    head_end = data.index(b"end_header\n") + 11
    data = data[:head_end].replace(b"element face 120", b"element face 121") + data[head_end:]
    path.write_bytes(data)
    raises_input(path, "truncated: header says 121 faces, file holds 120")


def test_truncated_binary_pcd(tmp_path):
    path = tmp_path / "cut.pcd"
    write_pcd(path, cloud(), binary=True)
    _truncate(path, 1)
    raises_input(path, "truncated: header says 500 points, file holds 499")
    write_pcd(path, cloud())
    data = path.read_bytes()
    path.write_bytes(data[:data.rindex(b"\n", 0, -1) + 1])      # drop the last line
    raises_input(path, "truncated: header says 500 points, file holds 499")


@pytest.mark.parametrize("header, problem", [
    (b"plx\nformat ascii 1.0\nend_header\n", "not a PLY file"),
    (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n", "no 'end_header'"),
    (b"ply\nformat ascii 2.0\nelement vertex 3\nproperty half x\nend_header\n",
     "unknown property type"),
    (b"ply\nelement vertex 3\nproperty float x\nend_header\n", "no 'format' line"),
    (b"ply\nformat binary_middle_endian 1.0\nend_header\n", "unknown format"),
    (b"ply\nformat ascii 1.0\nproperty float x\nend_header\n", "property before any element"),
    (b"ply\nformat ascii 1.0\nelement vertex -3\nend_header\n", "element <name> <count>"),
    (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float x\n"
     b"end_header\n", "duplicate property"),
    (b"ply\nformat ascii 1.0\nelement face 1\nproperty list float int vertex_indices\n"
     b"end_header\n", "list count type"),
    (b"ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int vertex_indices\n"
     b"end_header\n", "no 'vertex' element"),
    (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
     b"end_header\n1 2\n", "lacks scalar z"),
    (b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
     b"property float z\nend_header\n1 2 3\n4 five 6\n", "line 9: 'five' is not a number"),
])
def test_bad_ply_header_or_data(tmp_path, header, problem):
    path = tmp_path / "bad.ply"
    path.write_bytes(header)
    raises_input(path, problem)


def test_bad_pcd_headers(tmp_path):
    path = tmp_path / "bad.pcd"
    path.write_text("VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nPOINTS 1\n"
                    "DATA ascii\n1 2\n")
    raises_input(path, "PCD has no z field")
    path.write_text("VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nPOINTS 1\nDATA ascii\n")
    raises_input(path, "bad PCD header", "SIZE")
    path.write_text("VERSION 0.7\nFIELDS x y z\nPOINTS 1\n")
    raises_input(path, "no 'DATA' line")
    path.write_text("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 100\nDATA binary_compressed\n"
                    "\x10\x00\x00\x00")
    raises_input(path, "binary_compressed PCD is not supported")


def test_nan_and_inf_coordinates(tmp_path):
    pts = cloud()
    pts[[3, 40, 41], 1] = np.nan
    path = tmp_path / "nan.xyz"
    write_xyz(path, pts)
    raises_input(path, "3 of 500 points have NaN or Inf coordinates", "point 3")
    pts[3, 1] = 1.0
    pts[7, 2] = -np.inf
    path = tmp_path / "inf.ply"
    write_ply(path, pts)
    raises_input(path, "3 of 500 points have NaN or Inf coordinates", "point 7")


def test_face_indices_out_of_range(tmp_path):
    path = tmp_path / "range.ply"
    write_ply(path, V, F)
    data = bytearray(path.read_bytes())
    struct.pack_into("<i", data, len(data) - 4, 5000)             # last corner of last face
    path.write_bytes(bytes(data))
    raises_input(path, "face indices out of range", "1 faces", "0..161", "5000")
    path = tmp_path / "range.obj"
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in V) + "f 1 2 163\nf -1 -2 -200\n")
    raises_input(path, "face indices out of range", "2 faces")
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in V) + "f 1 2 0\n")
    raises_input(path, "OBJ face index 0 is invalid")


def test_too_few_points(tmp_path):
    path = tmp_path / "ten.xyz"
    write_xyz(path, cloud(10))
    raises_input(path, "only 10 points; a foot scan needs at least 100")
    path = tmp_path / "tiny.stl"
    write_stl(path, V[:4], [[0, 1, 2], [0, 2, 3]])
    raises_input(path, "only 4 points")
    path = tmp_path / "none.stl"
    path.write_text("solid empty\nendsolid empty\n")
    raises_input(path, "STL file holds no triangles")


def test_text_errors_name_the_line(tmp_path):
    path = tmp_path / "bad.xyz"
    lines = [f"{x!r} {y!r} {z!r}" for x, y, z in cloud()]
    lines[41] = "1.0 2.0 oops"
    path.write_text("x y z\n" + "\n".join(lines))
    raises_input(path, "line 43", "'oops' is not a number")
    path.write_text("just\nsome\nwords\n")
    raises_input(path, "no line with three numbers")
    lines[41] = "1.0 2.0"
    path.write_text("\n".join(lines))
    raises_input(path, "line 42: 2 columns")
    path = tmp_path / "text.stl"
    path.write_text("this is not an stl file at all, but it is long enough to have a header\n"
                    * 3)
    raises_input(path, "not an STL file")


@pytest.mark.parametrize("ext", scanio.EXTENSIONS)
def test_garbage_and_cut_files_only_raise_input_error(tmp_path, ext):
    rng = np.random.default_rng(len(ext))
    path = tmp_path / f"junk{ext}"
    for size in (1, 83, 84, 134, 5000):
        path.write_bytes(rng.integers(0, 256, size, dtype=np.uint8).tobytes())
        raises_input(path)
    writers = {".stl": lambda p: write_stl(p, V, F), ".ply": lambda p: write_ply(p, V, F),
               ".obj": lambda p: write_obj(p, V, F), ".pcd": lambda p: write_pcd(p, V, True)}
    good = tmp_path / f"good{ext}"
    writers.get(ext, lambda p: write_xyz(p, V))(good)
    data = good.read_bytes()
    for cut in np.linspace(1, len(data) - 1, 25).astype(int):
        path.write_bytes(data[:cut])
        try:
            read_scan(path)                  # a cut at a line end can still be a valid file
        except InputError as exc:
            assert str(exc).startswith(f"{path}: ")


# --------------------------------------------------------------------------- writers

def test_writers_are_atomic(tmp_path, monkeypatch):
    path = tmp_path / "cloud.xyz"
    write_xyz(path, cloud())
    before = path.read_bytes()

    def boom(*args):
        raise RuntimeError("disk full")

    monkeypatch.setattr(scanio, "_write_rows", boom)
    with pytest.raises(RuntimeError):
        write_xyz(path, cloud(200, seed=1))
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["cloud.xyz"]                 # no temporary left over


def test_writer_argument_checks(tmp_path):
    with pytest.raises(ValueError):
        write_xyz(tmp_path / "a.xyz", np.zeros((5, 2)))
    with pytest.raises(ValueError):
        write_stl(tmp_path / "a.stl", V, F + 1000)
    with pytest.raises(ValueError):
        write_ply(tmp_path / "a.ply", V, extra_vertex_props={"x": np.zeros(len(V))})
    with pytest.raises(ValueError):
        write_ply(tmp_path / "a.ply", V, extra_vertex_props={"big": np.full(len(V), 2 ** 40)})
    with pytest.raises(ValueError):
        write_ply(tmp_path / "a.ply", V, extra_vertex_props={"short": np.zeros(3)})
    assert not os.listdir(tmp_path)


# ------------------------------------------------------------------------- properties

finite64 = st.floats(allow_nan=False, allow_infinity=False)
finite32 = st.floats(allow_nan=False, allow_infinity=False, width=32)
PROPERTY = settings(max_examples=50, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.filter_too_much])


@st.composite
def mesh(draw, elements, distinct_corners=False, max_points=40):
    n = draw(st.integers(3 if distinct_corners else 1, max_points))
    verts = draw(hnp.arrays(np.float64, (n, 3), elements=elements, fill=st.nothing()))
    corner = st.integers(0, n - 1)
    face = st.lists(corner, min_size=3, max_size=3, unique=distinct_corners)
    faces = np.array(draw(st.lists(face, max_size=30)), np.int64).reshape(-1, 3)
    return verts, faces


@PROPERTY
@given(m=mesh(finite64), binary=st.booleans(),
       section=st.integers(-2 ** 31, 2 ** 31 - 1))
def test_ply_round_trip_property(tmp_path, m, binary, section):
    verts, faces = m
    path = tmp_path / "prop.ply"
    labels = np.full(len(verts), section)
    write_ply(path, verts, faces, binary=binary, extra_vertex_props={"section": labels})
    scan = read_scan(path, min_points=1)
    # bit-exact, -0.0 and subnormals included
    np.testing.assert_array_equal(scan.points.view(np.uint64), verts.view(np.uint64))
    if len(faces):
        np.testing.assert_array_equal(scan.faces, faces)
    else:
        assert scan.faces is None
    np.testing.assert_array_equal(read_ply_vertex_props(path)["section"], labels)


@PROPERTY
@given(m=mesh(finite32, distinct_corners=True), binary=st.booleans())
def test_stl_round_trip_property(tmp_path, m, binary):
    verts, faces = m
    tri = verts[faces]
    same = lambda a, b: np.all(tri[:, a] == tri[:, b], axis=1)   # noqa: E731 (-0.0 == 0.0)
    keep = ~(same(0, 1) | same(1, 2) | same(0, 2))
    assume(keep.any())
    path = tmp_path / "prop.stl"
    write_stl(path, verts, faces, binary=binary)
    scan = read_scan(path, min_points=1)
    np.testing.assert_array_equal(scan.points[scan.faces], tri[keep])
    # welded: no two vertices at the same place
    assert len(np.unique(scan.points + 0.0, axis=0)) == len(scan.points)
