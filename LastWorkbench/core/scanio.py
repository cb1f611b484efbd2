"""Scan files in and out: STL, PLY, OBJ, point lists (XYZ/ASC/CSV/TXT) and PCD.

Scanners and phone apps export whatever they like; read_scan() turns each into one Scan
and refuses a bad file with a one-line InputError rather than a traceback or a hang.
Parsing is vectorised (np.frombuffer with structured dtypes for binary data, numpy's C
number parser for text) because a foot scan has around a million points.  Units are
left alone: units.py decides them.  The writers exist for tests, sample data and the
scanner, and all write atomically.
"""
import os
import re
import struct
import warnings
from collections import namedtuple
from dataclasses import dataclass, field

import numpy as np

from .atomic import atomic_open
from .errors import InputError
from .scan import Scan

__all__ = ["MIN_POINTS", "EXTENSIONS", "read_scan", "read_ply_vertex_props",
           "write_stl", "write_ply", "write_obj", "write_xyz", "write_pcd"]

MIN_POINTS = 100        # fewer points cannot describe a foot; it is a wrong or empty file
BODY_CELLS = 60         # occupancy cells along the longest extent when looking for bodies
SECOND_BODY = 0.25      # a second body this big (share of the largest's samples and length)
                        # is another foot, not scanner debris

# Exceptions a parser can raise on malformed data; read_scan turns them into InputError.
_PARSE_ERRORS = (ValueError, TypeError, IndexError, KeyError, OverflowError,
                 struct.error, MemoryError)


# ---------------------------------------------------------------------------- reading

def read_scan(path, *, min_points=MIN_POINTS, one_body=None):
    """Read any supported scan file into a Scan (points float64, faces int64 or None).

    min_points is the plausibility floor for a foot; tests of tiny meshes lower it.
    one_body refuses a file holding two bodies of similar size (two feet side by side);
    by default it is checked when min_points is a foot's.
    """
    where = os.fspath(path)
    if not os.path.exists(where):
        raise InputError(where, "file not found")
    if os.path.isdir(where):
        raise InputError(where, "is a folder, not a scan file")
    ext = os.path.splitext(where)[1].lower()
    reader = _READERS.get(ext)
    if reader is None:
        known = " ".join(sorted(_READERS))
        what = f"unknown extension '{ext}'" if ext else "no file extension"
        raise InputError(where, f"{what}; readable scan formats: {known}")
    data = _read_bytes(where)
    points, faces = _guarded(where, ext[1:].upper(), reader, data, where)
    scan = _checked_scan(where, points, faces, min_points)
    if one_body or (one_body is None and min_points >= MIN_POINTS):
        _check_one_body(scan)
    return scan


def read_ply_vertex_props(path):
    """All vertex properties of a PLY file by name, e.g. the scanner's per-point 'section'.

    Scalar properties come back as (N,) arrays in native byte order; a list property as
    an (N, k) array when every row has k items, otherwise as an object array of arrays.
    """
    where = os.fspath(path)
    data = _read_bytes(where)
    _, values = _guarded(where, "PLY", _ply_parse, data, where, ("vertex",))
    if "vertex" not in values:
        raise InputError(where, "PLY file has no 'vertex' element")
    out = {}
    for name, val in values["vertex"].items():
        if isinstance(val, _PlyList):
            out[name] = _list_as_array(val)
        else:
            out[name] = val.astype(val.dtype.newbyteorder("="))
    return out


def _read_bytes(where):
    try:
        with open(where, "rb") as fh:
            data = fh.read()
    except FileNotFoundError:
        raise InputError(where, "file not found") from None
    except IsADirectoryError:
        raise InputError(where, "is a folder, not a scan file") from None
    except PermissionError:
        raise InputError(where, "permission denied") from None
    except OSError as exc:
        raise InputError(where, f"cannot read the file: {exc.strerror or exc}") from None
    if not data:
        raise InputError(where, "empty file (0 bytes)")
    return data


def _guarded(where, kind, fn, *args):
    """Call a parser; a slip on malformed data becomes an InputError, not a traceback."""
    try:
        return fn(*args)
    except InputError:
        raise
    except _PARSE_ERRORS as exc:
        detail = str(exc).splitlines()[0][:200] if str(exc) else ""
        raise InputError(where, f"cannot parse {kind} file ({type(exc).__name__}"
                                f"{': ' + detail if detail else ''})") from exc


def _checked_scan(where, points, faces, min_points):
    """The checks every format shares, so downstream code can trust any Scan."""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(points)
    finite = np.isfinite(points).all(axis=1)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        raise InputError(where, f"{len(bad)} of {n} points have NaN or Inf coordinates "
                                f"(first is point {bad[0]})")
    if n < min_points:
        have = f"only {n} points" if n else "no points"
        raise InputError(where, f"{have}; a foot scan needs at least {min_points}")
    if faces is not None:
        faces = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
        if len(faces) == 0:
            faces = None
        else:
            out = (faces < 0) | (faces >= n)
            if out.any():
                nbad = int(out.any(axis=1).sum())
                raise InputError(where, f"face indices out of range: {nbad} faces use vertex "
                                        f"indices outside 0..{n - 1} (e.g. {faces[out][0]})")
    return Scan(points=points, faces=faces, source=where, notes=[])


def _check_one_body(scan):
    """Refuse two feet (or a foot and a last) in one file: the occupied cells of a coarse
    grid fall into separate connected groups of similar size.  A grid rather than the
    mesh's own connectivity, because scanners often deliver one foot as several unwelded
    patches that touch; small groups (debris, a stray sock fibre) are left to later stages."""
    from scipy import ndimage
    pts = scan.points
    lo, ext = pts.min(axis=0), np.ptp(pts, axis=0)
    length = float(ext.max())
    if not 0 < length < np.inf:
        return
    if scan.faces is not None:
        tri = pts[scan.faces]
        edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2)
        cell = max(length / BODY_CELLS, 1.2 * float(np.percentile(edges, 99)))
        samples = np.vstack([pts, tri.mean(axis=1)])
    else:
        area = 2 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2])
        cell = max(length / BODY_CELLS, 2.5 * float(np.sqrt(area / len(pts))))
        samples = pts
    idx = np.minimum(((samples - lo) / cell).astype(np.int64), int(length / cell) + 1)
    grid = np.zeros(idx.max(axis=0) + 1, bool)
    grid[tuple(idx.T)] = True
    labels, k = ndimage.label(grid, structure=np.ones((3, 3, 3), bool))
    if k < 2:
        return
    lab = labels[tuple(idx.T)]
    counts = np.bincount(lab, minlength=k + 1)[1:]
    first, second = np.argsort(counts)[::-1][:2] + 1
    lengths = [float(np.ptp(samples[lab == b], axis=0).max()) for b in (first, second)]
    big = counts[second - 1] >= max(SECOND_BODY * counts[first - 1], MIN_POINTS / 2)
    if big and lengths[1] >= SECOND_BODY * lengths[0]:
        raise InputError(scan.source, f"{k} separate bodies, the two largest {lengths[0]:.4g} and "
                                      f"{lengths[1]:.4g} long (file units): two feet in one file? "
                                      f"Give one foot per file")


# ---------------------------------------------------------------------- text numbers

_NEWLINE = b"\n"
_NONSPACE = re.compile(rb"\S")
_TOKEN = re.compile(rb"\S+")
_NUMBER = re.compile(rb"[+-]?(?:\d+\.?\d*(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?"
                     rb"|nan|inf(?:inity)?)", re.I)


def _numbers(text, where, what, first_line=None):
    """Whitespace-separated numbers via numpy's C parser; a bad token is named in the error."""
    if not _NONSPACE.search(text):
        return np.zeros(0)      # np.fromstring returns [-1.] for blank text
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        try:
            return np.fromstring(text, dtype=np.float64, sep=" ")
        except (DeprecationWarning, ValueError):
            pass                # numpy < 2 warns where it stops; later versions raise
    for m in _TOKEN.finditer(text):
        if not _NUMBER.fullmatch(m.group()):
            tok = m.group()[:40].decode("latin-1")
            at = ""
            if first_line is not None:
                at = f", line {first_line + text.count(_NEWLINE, 0, m.start())}"
            raise InputError(where, f"{what}{at}: {tok!r} is not a number")
    raise InputError(where, f"{what}: unreadable numbers")


# ------------------------------------------------------------------------------ STL

_STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])
_STL_VERTEX = re.compile(rb"^[ \t]*vertex[ \t]+([^\r\n]*)", re.M | re.I)
_STL_FACET = re.compile(rb"^[ \t]*facet\b", re.M | re.I)
_CONTROL = re.compile(rb"[\x00-\x08\x0e-\x1f]")


def _read_stl(data, where):
    if _stl_is_ascii(data):
        corners = _stl_ascii_corners(data, where)
    else:
        corners = _stl_binary_corners(data, where)
    if len(corners) == 0:
        raise InputError(where, "STL file holds no triangles")
    return _merge_corners(corners)


_STL_END = re.compile(rb"endsolid", re.I)


def _stl_is_ascii(data):
    """Binary STL headers often start with 'solid' too, so size and content decide."""
    if len(data) >= 84 and 84 + 50 * int.from_bytes(data[80:84], "little") == len(data):
        return False
    head = data[:4096]
    return (head.lstrip()[:5].lower() == b"solid" and not _CONTROL.search(head)
            and (b"facet" in head.lower() or b"endsolid" in head.lower()))


def _stl_binary_corners(data, where):
    if len(data) < 84:
        raise InputError(where, f"truncated: a binary STL has an 84-byte header, "
                                f"the file has {len(data)} bytes")
    n = int.from_bytes(data[80:84], "little")
    have = (len(data) - 84) // 50
    if n == 0 and have and (len(data) - 84) % 50 == 0:
        n = have                # some exporters leave the count at 0
    if have < n:
        if not _CONTROL.search(data[:4096]):
            raise InputError(where, "not an STL file: text without a 'solid ... facet' "
                                    "structure, and not binary STL either")
        raise InputError(where, f"truncated: header says {n} triangles, file holds {have}")
    rec = np.frombuffer(data, _STL_RECORD, count=n, offset=84)
    return rec["v"].reshape(-1, 3)


def _stl_ascii_corners(data, where):
    rows = _STL_VERTEX.findall(data)
    if len(rows) % 3:
        raise InputError(where, f"ASCII STL truncated or malformed: {len(rows)} vertex lines "
                                f"is not a multiple of 3")
    if rows and not _STL_END.search(data, max(0, len(data.rstrip()) - 1024)):
        raise InputError(where, f"ASCII STL truncated: no 'endsolid' line at the end "
                                f"(after {len(rows) // 3} triangles)")
    facets = len(_STL_FACET.findall(data))
    if facets != len(rows) // 3:
        raise InputError(where, f"ASCII STL malformed: {facets} facets but "
                                f"{len(rows)} vertex lines")
    vals = _numbers(b"\n".join(rows), where, "ASCII STL vertex")
    if vals.size != 3 * len(rows):
        raise InputError(where, "ASCII STL malformed: a vertex line does not hold 3 numbers")
    return vals.reshape(-1, 3)


def _merge_corners(corners):
    """Weld STL's separate triangle corners into shared vertices, drop collapsed triangles.

    Corners are grouped by a 64-bit hash of their bit patterns (one argsort, several times
    faster than np.unique(axis=0)); a hash collision falls back to an exact lexsort.
    Vertices are numbered in order of first use.
    """
    with np.errstate(invalid="ignore"):             # signalling NaNs: rejected later
        c = np.ascontiguousarray(corners) + corners.dtype.type(0)   # -0.0 -> +0.0
    if c.dtype.itemsize == 4:
        bits = c.view(np.uint32).reshape(-1, 3)
        keys = [(bits[:, 0].astype(np.uint64) << np.uint64(32)) | bits[:, 1], bits[:, 2].copy()]
    else:
        bits = c.view(np.uint64).reshape(-1, 3)
        keys = [bits[:, 0].copy(), bits[:, 1].copy(), bits[:, 2].copy()]
    h = np.zeros(len(c), np.uint64)
    for key, mult in zip(keys, (0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9)):
        h ^= key.astype(np.uint64) * np.uint64(mult)
        h ^= h >> np.uint64(31)
    order = np.argsort(h)
    hs = h[order]
    same = np.ones(len(c) - 1, bool)
    for key in keys:
        ks = key[order]
        same &= ks[1:] == ks[:-1]
    if np.any(same != (hs[1:] == hs[:-1])):             # a collision: sort exactly instead
        order = np.lexsort(keys[::-1])
        same[:] = True
        for key in keys:
            ks = key[order]
            same &= ks[1:] == ks[:-1]
    new = np.concatenate([[True], ~same])
    starts = np.flatnonzero(new)
    group = np.cumsum(new) - 1
    first = np.minimum.reduceat(order, starts)      # earliest corner of each group
    by_first = np.argsort(first)
    rank = np.empty(len(first), np.int64)
    rank[by_first] = np.arange(len(first))
    inv = np.empty(len(order), np.int64)
    inv[order] = rank[group]
    points = c[first[by_first]].astype(np.float64)
    tri = inv.reshape(-1, 3)
    keep = (tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])
    if not keep.all():
        tri = tri[keep]
        used = np.zeros(len(points), bool)
        used[tri] = True
        if not used.all():
            tri = (np.cumsum(used) - 1)[tri]
            points = points[used]
    return points, tri


# ------------------------------------------------------------------------------ PLY

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
              "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
              "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
_PLY_NAMES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort",
              "i4": "int", "u4": "uint", "f4": "float", "f8": "double"}
_STRUCT_CODES = {"i1": "b", "u1": "B", "i2": "h", "u2": "H", "i4": "i", "u4": "I"}
_PLY_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_PLY_END = re.compile(rb"^end_header[ \t]*(?:\r\n|\n|\r|$)", re.M)

_PlyList = namedtuple("_PlyList", "counts items")   # list property: lengths, flat items


@dataclass
class _PlyProp:
    name: str
    dtype: str                  # numpy code without byte order, e.g. 'f4'
    count_dtype: str = None     # set for list properties


@dataclass
class _PlyElement:
    name: str
    count: int
    props: list = field(default_factory=list)


def _read_ply(data, where):
    _, values = _ply_parse(data, where, ("vertex", "face"))
    if "vertex" not in values:
        raise InputError(where, "PLY file has no 'vertex' element")
    vert = values["vertex"]
    missing = [c for c in "xyz" if not isinstance(vert.get(c), np.ndarray)]
    if missing:
        raise InputError(where, f"PLY vertex element lacks scalar {', '.join(missing)} "
                                f"(has: {', '.join(vert) or 'nothing'})")
    points = np.empty((len(vert["x"]), 3))
    for i, c in enumerate("xyz"):
        points[:, i] = vert[c]
    faces = None
    if "face" in values:
        face = values["face"]
        lst = face.get("vertex_indices", face.get("vertex_index"))
        if not isinstance(lst, _PlyList):
            raise InputError(where, "PLY face element has no 'vertex_indices' list")
        faces = _fan(lst.counts, lst.items)
    return points, faces


def _ply_parse(data, where, wanted):
    """Header plus the values of the wanted elements: {element: {property: array}}.

    Elements are read in file order and reading stops once all wanted ones are in.
    """
    fmt, elements, start, header_lines = _ply_header(data, where)
    todo = set(wanted)
    values = {}
    if fmt == "ascii":
        tok = _numbers(data[start:], where, "PLY data", first_line=header_lines + 1)
        pos = 0
        for el in elements:
            if not todo:
                break
            vals, pos = _ply_ascii_element(tok, pos, el, where)
            values.setdefault(el.name, vals)
            todo.discard(el.name)
    else:
        endian = _PLY_FORMATS[fmt]
        pos = start
        for el in elements:
            if not todo:
                break
            vals, pos = _ply_binary_element(data, pos, el, endian, where)
            values.setdefault(el.name, vals)
            todo.discard(el.name)
    return elements, values


def _ply_header(data, where):
    if not data.startswith(b"ply"):
        raise InputError(where, "not a PLY file: it does not start with 'ply'")
    m = _PLY_END.search(data, 0, 1 << 20)
    if m is None:
        raise InputError(where, "bad PLY header: no 'end_header' line")
    lines = data[:m.start()].decode("latin-1").splitlines()
    if not lines or lines[0].strip() != "ply":
        raise InputError(where, "bad PLY header: first line is not 'ply'")

    def bad(lineno, line, why):
        return InputError(where, f"bad PLY header, line {lineno} {line.strip()[:60]!r}: {why}")

    fmt, elements = None, []
    for lineno, line in enumerate(lines[1:], start=2):
        parts = line.split()
        if not parts or parts[0] in ("comment", "obj_info"):
            continue
        key = parts[0]
        if key == "format":
            if len(parts) < 2 or parts[1] not in _PLY_FORMATS:
                raise bad(lineno, line, "unknown format")
            fmt = parts[1]
        elif key == "element":
            if len(parts) != 3 or not parts[2].isdigit():
                raise bad(lineno, line, "expected 'element <name> <count>'")
            elements.append(_PlyElement(parts[1], int(parts[2])))
        elif key == "property":
            if not elements:
                raise bad(lineno, line, "property before any element")
            if len(parts) == 5 and parts[1] == "list":
                count_t, item_t, name = _PLY_TYPES.get(parts[2]), _PLY_TYPES.get(parts[3]), parts[4]
                if count_t is None or item_t is None:
                    raise bad(lineno, line, "unknown property type")
                if count_t[0] == "f":
                    raise bad(lineno, line, "list count type must be an integer type")
                prop = _PlyProp(name, item_t, count_t)
            elif len(parts) == 3 and parts[1] != "list":
                if parts[1] not in _PLY_TYPES:
                    raise bad(lineno, line, "unknown property type")
                prop = _PlyProp(parts[2], _PLY_TYPES[parts[1]])
            else:
                raise bad(lineno, line, "expected 'property <type> <name>' "
                                        "or 'property list <type> <type> <name>'")
            if any(p.name == prop.name for p in elements[-1].props):
                raise bad(lineno, line, "duplicate property name")
            elements[-1].props.append(prop)
        else:
            raise bad(lineno, line, f"unknown keyword {key!r}")
    if fmt is None:
        raise InputError(where, "bad PLY header: no 'format' line")
    return fmt, elements, m.end(), len(lines) + 1


def _truncated(where, el, have):
    what = {"vertex": "vertices", "face": "faces"}.get(el.name, f"'{el.name}' elements")
    return InputError(where, f"truncated: header says {el.count} {what}, file holds {have}")


def _empty_values(el):
    return {p.name: (_PlyList(np.zeros(0, np.int64), np.zeros(0, p.dtype))
                     if p.count_dtype else np.zeros(0, p.dtype)) for p in el.props}


def _ply_walk(el, n, pos, end, segs, tail, where):
    """Row starts and list lengths, row by row: variable-length rows allow nothing faster.

    segs holds (units before the count, count size, item size, count reader) per list.
    """
    min_row = sum(before + csize for before, csize, _, _ in segs) + tail
    limit = min(n, (end - pos) // min_row + 1)      # never allocate what the file cannot hold
    starts, counts = [], []
    for i in range(limit):
        row_start, row = pos, []
        for before, csize, isize, read in segs:
            pos += before
            if pos + csize > end:
                raise _truncated(where, el, i)
            c = read(pos)
            if c is None or c < 0:
                raise InputError(where, f"PLY {el.name} {i}: bad list length")
            row.append(c)
            pos += csize + c * isize
        pos += tail
        if pos > end:
            raise _truncated(where, el, i)
        starts.append(row_start)
        counts.append(row)
    if len(starts) < n:
        raise _truncated(where, el, len(starts))
    return (np.array(starts, np.int64),
            np.array(counts, np.int64).reshape(len(starts), len(segs)), pos)


def _ply_segments(el, size_of, reader_for):
    segs, fixed = [], 0
    for p in el.props:
        if p.count_dtype is None:
            fixed += size_of(p.dtype)
        else:
            segs.append((fixed, size_of(p.count_dtype), size_of(p.dtype), reader_for(p)))
            fixed = 0
    return segs, fixed


def _item_offsets(off, counts, step):
    total = int(counts.sum())
    within = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    return np.repeat(off, counts) + within * step


def _ply_extract(el, starts, counts, size_of, gather):
    """Values of variable-length rows, vectorised once the row starts are known."""
    off, out, j = starts.copy(), {}, 0
    for p in el.props:
        if p.count_dtype is None:
            out[p.name] = gather(off, p.dtype)
            off += size_of(p.dtype)
        else:
            c = counts[:, j]
            j += 1
            off += size_of(p.count_dtype)
            out[p.name] = _PlyList(c, gather(_item_offsets(off, c, size_of(p.dtype)), p.dtype))
            off += c * size_of(p.dtype)
    return out


def _ply_binary_element(data, pos, el, endian, where):
    n = el.count
    if not any(p.count_dtype for p in el.props):
        dt = np.dtype([(f"p{k}", endian + p.dtype) for k, p in enumerate(el.props)])
        if dt.itemsize == 0:
            return {}, pos
        have = (len(data) - pos) // dt.itemsize
        if have < n:
            raise _truncated(where, el, have)
        arr = np.frombuffer(data, dt, n, pos)
        return {p.name: arr[f"p{k}"] for k, p in enumerate(el.props)}, pos + n * dt.itemsize
    if n == 0:
        return _empty_values(el), pos

    def size_of(code):
        return np.dtype(code).itemsize

    def reader_for(p):
        st = struct.Struct(endian + _STRUCT_CODES[p.count_dtype])
        return lambda at: st.unpack_from(data, at)[0]

    segs, tail = _ply_segments(el, size_of, reader_for)
    _, first, _ = _ply_walk(el, 1, pos, len(data), segs, tail, where)
    # Fast path: every row shaped like the first (all triangles), one structured dtype.
    fields, j = [], 0
    for k, p in enumerate(el.props):
        if p.count_dtype is None:
            fields.append((f"p{k}", endian + p.dtype))
        else:
            fields += [(f"c{k}", endian + p.count_dtype),
                       (f"p{k}", endian + p.dtype, (int(first[0, j]),))]
            j += 1
    dt = np.dtype(fields)
    if (len(data) - pos) // dt.itemsize >= n:
        arr = np.frombuffer(data, dt, n, pos)
        list_keys = [k for k, p in enumerate(el.props) if p.count_dtype]
        lists = [(k, int(first[0, j])) for j, k in enumerate(list_keys)]
        if all((arr[f"c{k}"] == c).all() for k, c in lists):
            out = {}
            for k, p in enumerate(el.props):
                if p.count_dtype is None:
                    out[p.name] = arr[f"p{k}"]
                else:
                    items = arr[f"p{k}"]
                    out[p.name] = _PlyList(np.full(n, items.shape[1], np.int64),
                                           items.reshape(-1))
            return out, pos + n * dt.itemsize
    starts, counts, end = _ply_walk(el, n, pos, len(data), segs, tail, where)
    buf = np.frombuffer(data, np.uint8)

    def gather(offsets, code):
        dt1 = np.dtype(endian + code)
        if offsets.size == 0:
            return np.zeros(0, dt1)
        idx = offsets[:, None] + np.arange(dt1.itemsize)
        return buf[idx].view(dt1).reshape(-1)

    return _ply_extract(el, starts, counts, size_of, gather), end


def _ascii_cast(values, code, name, where):
    """Text values into the declared type; an int property must hold whole numbers."""
    if code[0] in "iu":
        frac = values != np.floor(values)
        if frac.any():
            raise InputError(where, f"PLY property {name!r} is declared "
                                    f"{_PLY_NAMES[code]} but holds {values[frac][0]!r}")
    return values.astype(code)


def _ply_ascii_element(tok, pos, el, where):
    n, left = el.count, len(tok) - pos
    if not any(p.count_dtype for p in el.props):
        k = len(el.props)
        if k == 0:
            return {}, pos
        if left < n * k:
            raise _truncated(where, el, left // k)
        block = tok[pos:pos + n * k].reshape(n, k)
        return ({p.name: _ascii_cast(block[:, i], p.dtype, p.name, where)
                 for i, p in enumerate(el.props)}, pos + n * k)
    if n == 0:
        return _empty_values(el), pos

    def read_count(at):
        c = tok[at]
        return int(c) if np.isfinite(c) and c >= 0 and c == int(c) else None

    segs, tail = _ply_segments(el, lambda code: 1, lambda p: read_count)
    _, first, _ = _ply_walk(el, 1, pos, len(tok), segs, tail, where)
    width = len(el.props) + int(first.sum())
    if left >= n * width:
        block = tok[pos:pos + n * width].reshape(n, width)
        out, col, j, uniform = {}, 0, 0, True
        for p in el.props:
            if p.count_dtype is None:
                out[p.name] = _ascii_cast(block[:, col], p.dtype, p.name, where)
                col += 1
            else:
                c = int(first[0, j])
                j += 1
                if not (block[:, col] == c).all():
                    uniform = False
                    break
                items = block[:, col + 1:col + 1 + c].reshape(-1)
                out[p.name] = _PlyList(np.full(n, c, np.int64),
                                       _ascii_cast(items, p.dtype, p.name, where))
                col += 1 + c
        if uniform:
            return out, pos + n * width
    starts, counts, end = _ply_walk(el, n, pos, len(tok), segs, tail, where)

    def gather(offsets, code):
        return _ascii_cast(tok[offsets], code, el.name, where)

    return _ply_extract(el, starts, counts, lambda code: 1, gather), end


def _list_as_array(lst):
    counts, items = lst
    items = items.astype(items.dtype.newbyteorder("="))
    if len(counts) == 0 or (counts == counts[0]).all():
        return items.reshape(len(counts), int(counts[0]) if len(counts) else 0)
    out = np.empty(len(counts), object)
    out[:] = np.split(items, np.cumsum(counts)[:-1])
    return out


def _fan(counts, items):
    """Polygons as triangle fans (v0, vi, vi+1); polygons with fewer than 3 corners vanish."""
    counts = np.asarray(counts, np.int64)
    items = np.asarray(items).astype(np.int64)
    if counts.size and (counts == 3).all():
        return items.reshape(-1, 3)
    ntri = np.maximum(counts - 2, 0)
    starts = np.cumsum(counts) - counts
    poly = np.repeat(np.arange(len(counts)), ntri)
    j = np.arange(int(ntri.sum())) - np.repeat(np.cumsum(ntri) - ntri, ntri) + 1
    s = starts[poly]
    return np.stack([items[s], items[s + j], items[s + j + 1]], axis=1)


# ------------------------------------------------------------------------------ OBJ

def _read_obj(data, where):
    """v and f lines of an OBJ; everything else (vt, vn, groups, materials) is skipped.

    Lines are classified with numpy on the raw bytes and read in contiguous blocks, so
    no Python object is made per line.
    """
    if b"\t" in data:
        data = data.replace(b"\t", b" ")
    if b"\\" in data:
        data = re.sub(rb"\\\r?\n", b" ", data)        # line continuations
    buf, starts, ends = _line_index(data)
    hashes = np.flatnonzero(buf[:len(data)] == ord("#"))
    if np.any(buf[hashes - 1] != 10):                   # (buf[-1] is padding, a newline)
        data = re.sub(rb"#[^\n]*", b"", data)          # comments after data on a line
        buf, starts, ends = _line_index(data)
    if np.any(buf[starts] == 32):
        data = re.sub(rb"(?m)^ +", b"", data)
        buf, starts, ends = _line_index(data)
    second_is_space = buf[starts + 1] == 32
    is_v = (buf[starts] == ord("v")) & second_is_space
    is_f = (buf[starts] == ord("f")) & second_is_space
    nv, nf = int(is_v.sum()), int(is_f.sum())

    vtext = _obj_blocks(data, starts, ends, is_v).translate(_OBJ_V)
    flat = _numbers(vtext, where, "OBJ vertex")
    ncols = len(vtext[:vtext.find(b"\n")].split()) if nv > 1 else flat.size
    if ncols >= 3 and flat.size == ncols * nv:
        points = flat.reshape(nv, ncols)[:, :3]
    else:
        # ragged rows (w or colours on some lines only): first three numbers of each
        toks = []
        for i, line in enumerate(vtext.split(b"\n")):
            parts = line.split()
            if len(parts) < 3:
                raise InputError(where, f"OBJ vertex {i + 1}: {len(parts)} numbers, "
                                        f"need 3 (x y z)")
            toks += parts[:3]
        points = _numbers(b" ".join(toks), where, "OBJ vertex").reshape(-1, 3)
    if nf == 0:
        return points, None
    # 'f' becomes 0, a polygon separator: 0 is no valid OBJ index.
    ftext = _obj_blocks(data, starts, ends, is_f)
    if b"/" in ftext:
        ftext = re.sub(rb"/\S*", b"", ftext)            # v/vt/vn -> v
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        try:
            flat = np.fromstring(ftext.translate(_OBJ_F), dtype=np.int64, sep=" ")
        except (DeprecationWarning, ValueError):
            flat = None
    if flat is None:
        _numbers(ftext.translate(_OBJ_V_F), where, "OBJ face")   # names a bad token
        raise InputError(where, "OBJ face indices must be whole numbers")
    sep = flat == 0
    if int(sep.sum()) != nf:
        raise InputError(where, "OBJ face index 0 is invalid (indices count from 1, "
                                "or back from -1)")
    bounds = np.append(np.flatnonzero(sep), len(flat))
    counts = np.diff(bounds) - 1
    items = flat[~sep]
    if (items < 0).any():
        # A negative index counts back from the vertices defined so far.
        before = np.cumsum(is_v)[is_f]
        items = np.where(items < 0, np.repeat(before, counts) + items, items - 1)
    else:
        items = items - 1
    return points, _fan(counts, items)


def _line_index(data):
    """Bytes (padded by two newlines) with the start and end offset of every line."""
    buf = np.frombuffer(data + b"\n\n", np.uint8)
    nl = np.flatnonzero(buf[:len(data)] == 10)
    return buf, np.concatenate([[0], nl + 1]), np.concatenate([nl, [len(data)]])


_OBJ_V = bytes.maketrans(b"v", b" ")
_OBJ_F = bytes.maketrans(b"f", b"0")
_OBJ_V_F = bytes.maketrans(b"f", b" ")


def _obj_blocks(data, starts, ends, mask):
    """The lines picked by mask, joined; runs of consecutive lines are sliced in one go."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    first, last = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return b"\n".join([data[starts[a]:ends[b]] for a, b in zip(first.tolist(), last.tolist())])


# ----------------------------------------------------------------------- point lists

_HEADER_SCAN_LINES = 1000
_FIELD_SPLIT = re.compile(rb"[\s,;]+")
_DECIMAL_SPLIT = re.compile(rb"[\s;]+")
_DECIMAL_COMMA = re.compile(rb"[+-]?(?:\d+(?:,\d*)?|,\d+)(?:[eE][+-]?\d+)?")
_TO_SPACES = {"decimal": bytes.maketrans(b',;"', b".  "),
              "other": bytes.maketrans(b',;"', b"   ")}


def _is_data_line(line):
    """Up to two leading labels, then three numbers: header lines and titles fail this."""
    fields = [f for f in _FIELD_SPLIT.split(line.replace(b'"', b"")) if f]
    for skip in range(3):
        if len(fields) >= skip + 3 and all(_NUMBER.fullmatch(f) for f in fields[skip:skip + 3]):
            return True
        if skip < len(fields) and _NUMBER.fullmatch(fields[skip]):
            return False
    return False


def _separator(line):
    """'1,5;2,5;3,5' and '1,5 2,5 3,5' use decimal commas; '1.5,2.5,3.5' separates with them."""
    fields = [f for f in _DECIMAL_SPLIT.split(line.replace(b'"', b"")) if f]
    numeric = [f for f in fields if re.search(rb"\d", f)]
    if (b"," in line and len(numeric) >= 3
            and all(_DECIMAL_COMMA.fullmatch(f) for f in numeric)):
        return "decimal"
    return ";" if b";" in line else "," if b"," in line else " "


def _split_fields(line, sep):
    line = line.replace(b'"', b"")
    if sep == "decimal":
        return [f.replace(b",", b".") for f in _DECIMAL_SPLIT.split(line.strip()) if f]
    if sep == " ":
        return line.split()
    fields = [f.strip() for f in line.split(sep.encode())]
    while fields and not fields[-1]:                    # '1,2,3,' from spreadsheets
        fields.pop()
    return fields


def _named_columns(header, sep, numeric):
    """Columns named x, y, z in the header line (e.g. CloudCompare's '//X,Y,Z,R,G,B')."""
    if header is None:
        return None
    names = [re.sub(r"[\[(].*$", "", f.decode("latin-1")).strip().lower()
             for f in _split_fields(header.lstrip(b"/#% \t"), sep)]
    if not all(c in names for c in "xyz"):
        return None
    cols = [names.index(c) for c in "xyz"]
    return cols if all(c < len(numeric) and numeric[c] for c in cols) else None


def _read_point_list(data, where):
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):          # "Unicode text" from Windows tools
        data = data.decode("utf-16").encode("latin-1", "replace")
    elif data[:3] == b"\xef\xbb\xbf":
        data = data[3:]
    pos, lineno, first, header = 0, 1, None, None
    while lineno <= _HEADER_SCAN_LINES and pos < len(data):
        end = data.find(b"\n", pos)
        end = len(data) if end < 0 else end
        line = data[pos:end].strip()
        if line:
            if not line.startswith((b"#", b"//")) and _is_data_line(line):
                first = line
                break
            header = line
        pos, lineno = end + 1, lineno + 1
    if first is None:
        raise InputError(where, f"no line with three numbers (x y z) in the first "
                                f"{lineno - 1} lines")
    sep = _separator(first)
    fields = _split_fields(first, sep)
    numeric = [bool(_NUMBER.fullmatch(f)) for f in fields]
    cols = _named_columns(header, sep, numeric) or [i for i, ok in enumerate(numeric) if ok][:3]
    if len(cols) < 3:
        raise InputError(where, f"line {lineno}: fewer than three numeric columns")
    body = data[pos:]
    if b"#" in body:
        body = re.sub(rb"#[^\n]*", b"", body)
    body = body.rstrip()
    if all(numeric):
        # Fast path: a plain numeric table, parsed in one go.
        flat = _numbers(body.translate(_TO_SPACES["decimal" if sep == "decimal" else "other"]),
                        where, "point list", first_line=lineno)
        nrows = body.count(b"\n") + 1
        if flat.size == len(fields) * nrows:
            return flat.reshape(nrows, len(fields))[:, cols], None
    # Labels, ragged rows or blank lines: line by line.
    need, toks = max(cols) + 1, []
    for i, line in enumerate(body.split(b"\n")):
        if not line.strip():
            continue
        parts = _split_fields(line, sep)
        if len(parts) < need:
            raise InputError(where, f"line {lineno + i}: {len(parts)} columns, "
                                    f"need {need} for x y z")
        for c in cols:
            if not _NUMBER.fullmatch(parts[c]):
                tok = parts[c][:40].decode("latin-1")
                raise InputError(where, f"point list, line {lineno + i}: {tok!r} is not a number")
            toks.append(parts[c])
    return _numbers(b" ".join(toks), where, "point list").reshape(-1, 3), None


# ------------------------------------------------------------------------------ PCD

_PCD_DATA = re.compile(rb"^[ \t]*DATA[ \t]+(\S+)[^\n]*(?:\n|$)", re.M | re.I)
_PCD_SIZES = {"F": (2, 4, 8), "I": (1, 2, 4, 8), "U": (1, 2, 4, 8)}


def _read_pcd(data, where):
    m = _PCD_DATA.search(data, 0, 1 << 20)
    if m is None:
        raise InputError(where, "bad PCD header: no 'DATA' line")
    kind = m.group(1).decode("latin-1").lower()
    head = {}
    for line in data[:m.start()].decode("latin-1").splitlines():
        parts = line.split("#", 1)[0].split()
        if parts:
            head[parts[0].upper()] = parts[1:]
    names = head.get("FIELDS")
    if not names:
        raise InputError(where, "bad PCD header: no 'FIELDS' line")
    k = len(names)

    def ints(key, default):
        vals = head.get(key, default)
        if len(vals) != k or not all(v.isdigit() for v in vals):
            raise InputError(where, f"bad PCD header: {key} needs {k} whole numbers, "
                                    f"one per field ({' '.join(names)})")
        return [int(v) for v in vals]

    counts = ints("COUNT", ["1"] * k)
    types = [t.upper() for t in head.get("TYPE", ["F"] * k)]
    if len(types) != k or any(t not in _PCD_SIZES for t in types):
        raise InputError(where, f"bad PCD header: TYPE needs {k} of F, I or U")
    sizes = ints("SIZE", ["4"] * k) if "SIZE" in head or kind != "ascii" else [8] * k
    for name, t, s in zip(names, types, sizes):
        if s not in _PCD_SIZES[t]:
            raise InputError(where, f"bad PCD header: field {name!r} has TYPE {t} SIZE {s}")
    if "POINTS" in head:
        n = _pcd_int(head["POINTS"], "POINTS", where)
    elif "WIDTH" in head and "HEIGHT" in head:
        n = _pcd_int(head["WIDTH"], "WIDTH", where) * _pcd_int(head["HEIGHT"], "HEIGHT", where)
    else:
        raise InputError(where, "bad PCD header: no 'POINTS' (or WIDTH and HEIGHT) line")
    missing = [c for c in "xyz" if c not in names]
    if missing:
        raise InputError(where, f"PCD has no {', '.join(missing)} field "
                                f"(FIELDS {' '.join(names)})")
    body = data[m.end():]
    if kind == "ascii":
        ncol = sum(counts)
        flat = _numbers(body, where, "PCD data", first_line=data.count(b"\n", 0, m.end()) + 1)
        if flat.size < n * ncol:
            raise InputError(where, f"truncated: header says {n} points, "
                                    f"file holds {flat.size // ncol}")
        if flat.size > n * ncol:
            raise InputError(where, f"PCD data holds {flat.size} numbers, header says "
                                    f"{n} points of {ncol}")
        table = flat.reshape(n, ncol)
        points = np.empty((n, 3))
        for j, c in enumerate("xyz"):
            i = names.index(c)                          # honour TYPE/SIZE, as binary does
            points[:, j] = table[:, sum(counts[:i])].astype(f"{types[i].lower()}{sizes[i]}")
        return points, None
    if kind == "binary":
        dt = np.dtype([(f"f{i}", f"<{t.lower()}{s}", (c,))
                       for i, (t, s, c) in enumerate(zip(types, sizes, counts))])
        have = len(body) // dt.itemsize if dt.itemsize else 0
        if have < n:
            raise InputError(where, f"truncated: header says {n} points, file holds {have}")
        arr = np.frombuffer(body, dt, n)
        points = np.empty((n, 3))
        for j, c in enumerate("xyz"):
            points[:, j] = arr[f"f{names.index(c)}"][:, 0]
        return points, None
    if kind == "binary_compressed":
        raise InputError(where, "binary_compressed PCD is not supported; save it as "
                                "binary or ascii PCD")
    raise InputError(where, f"bad PCD header: unknown DATA kind {kind!r}")


def _pcd_int(vals, key, where):
    """One whole number from a PCD header line."""
    if len(vals) != 1 or not vals[0].isdigit():
        raise InputError(where, f"bad PCD header: {key} needs one whole number")
    return int(vals[0])


_READERS = {".stl": _read_stl, ".ply": _read_ply, ".obj": _read_obj, ".pcd": _read_pcd,
            ".xyz": _read_point_list, ".asc": _read_point_list,
            ".csv": _read_point_list, ".txt": _read_point_list}
EXTENSIONS = tuple(sorted(_READERS))


# ---------------------------------------------------------------------------- writing

def _as_vertices(vertices, what="vertices"):
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"{what} must be an (N, 3) array, got shape {v.shape}")
    return np.ascontiguousarray(v)


def _as_faces(faces, n):
    f = np.asarray(faces)
    if f.size == 0:
        return np.zeros((0, 3), np.int64)
    if f.dtype.kind not in "iu" or f.ndim != 2 or f.shape[1] < 3:
        raise ValueError(f"faces must be an (M, k>=3) integer array, got {f.dtype} {f.shape}")
    if f.min() < 0 or f.max() >= n:
        raise ValueError(f"face indices must lie in 0..{n - 1}")
    return f.astype(np.int64)


def _write_rows(fh, row_fmt, columns, chunk=1 << 16):
    """printf-format text rows a block at a time; '%r' of a Python float is exact and shortest."""
    n = len(columns[0])
    for lo in range(0, n, chunk):
        cols = [c[lo:lo + chunk].tolist() for c in columns]
        flat = [x for row in zip(*cols) for x in row]
        fh.write(((row_fmt * len(cols[0])) % tuple(flat)).encode("ascii"))


def write_stl(path, vertices, faces, binary=True):
    """Write triangles (polygons are fanned); binary is float32, as the format requires."""
    v = _as_vertices(vertices)
    f = _as_faces(faces, len(v))
    if f.shape[1] > 3:
        f = _fan(np.full(len(f), f.shape[1]), f.reshape(-1))
    tri = v[f]
    with np.errstate(all="ignore"):                 # huge coordinates: normal is left 0
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(normal, axis=1, keepdims=True)
        normal = np.divide(normal, length, out=np.zeros_like(normal),
                           where=(length > 0) & np.isfinite(length))
    if binary:
        if len(f) >= 2 ** 32:
            raise ValueError("binary STL holds fewer than 2**32 triangles")
        rec = np.zeros(len(f), _STL_RECORD)
        rec["normal"] = normal
        rec["v"] = tri
        with atomic_open(path, "wb") as fh:
            fh.write(b"LastWorkbench binary STL".ljust(80, b" "))  # not 'solid': no ambiguity
            fh.write(struct.pack("<I", len(f)))
            fh.write(rec.tobytes())
        return
    facet = ("facet normal %r %r %r\n  outer loop\n" + "    vertex %r %r %r\n" * 3
             + "  endloop\nendfacet\n")
    cols = list(normal.T) + list(tri.reshape(-1, 9).T)
    with atomic_open(path, "wb") as fh:
        fh.write(b"solid lastworkbench\n")
        _write_rows(fh, facet, cols)
        fh.write(b"endsolid lastworkbench\n")


def _ply_column(name, values, n):
    """An extra vertex property in the narrowest PLY type that keeps its values."""
    if not name or any(ch.isspace() for ch in name):
        raise ValueError(f"PLY property name {name!r} must be one word")
    a = np.asarray(values)
    if a.shape != (n,):
        raise ValueError(f"vertex property {name!r} must have shape ({n},), got {a.shape}")
    kind, size = a.dtype.kind, a.dtype.itemsize
    if kind == "b":
        code = "u1"
    elif kind in "iu" and size <= 4:
        code = f"{kind}{size}"
    elif kind in "iu":
        lo, hi = (int(a.min()), int(a.max())) if n else (0, 0)
        if -2 ** 31 <= lo and hi < 2 ** 31:
            code = "i4"
        elif 0 <= lo and hi < 2 ** 32:
            code = "u4"
        else:
            raise ValueError(f"vertex property {name!r} does not fit PLY's 32-bit integers")
    elif kind == "f":
        code = "f4" if size <= 4 else "f8"
    else:
        raise ValueError(f"vertex property {name!r} has unsupported dtype {a.dtype}")
    return code, a.astype(code)


def write_ply(path, vertices, faces=None, binary=True, comments=(), extra_vertex_props=None):
    """Write a PLY mesh or point cloud (x y z as double, little-endian when binary).

    extra_vertex_props: {name: (N,) array} stored as further vertex properties, e.g. the
    scanner's per-point section index; read them back with read_ply_vertex_props().
    """
    v = _as_vertices(vertices)
    n = len(v)
    cols = [("x", "f8", v[:, 0]), ("y", "f8", v[:, 1]), ("z", "f8", v[:, 2])]
    for name, values in (extra_vertex_props or {}).items():
        if any(name == c[0] for c in cols):
            raise ValueError(f"vertex property {name!r} given twice")
        cols.append((name,) + _ply_column(name, values, n))
    f = None if faces is None else _as_faces(faces, n)
    if f is not None and f.shape[1] > 255:
        raise ValueError("PLY faces are written with a uchar corner count (at most 255)")
    if n >= 2 ** 31:
        raise ValueError("PLY int face indices address fewer than 2**31 vertices")
    head = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0"]
    for comment in comments:
        head += [f"comment {line}".rstrip() for line in str(comment).splitlines() or [""]]
    head.append(f"element vertex {n}")
    head += [f"property {_PLY_NAMES[code]} {name}" for name, code, _ in cols]
    if f is not None:
        head += [f"element face {len(f)}", "property list uchar int vertex_indices"]
    head.append("end_header")
    header = ("\n".join(head) + "\n").encode("utf-8")
    with atomic_open(path, "wb") as fh:
        fh.write(header)
        if binary:
            rows = np.empty(n, [(name, "<" + code) for name, code, _ in cols])
            for name, _, values in cols:
                rows[name] = values
            fh.write(rows.tobytes())
            if f is not None:
                k = f.shape[1]
                frows = np.empty(len(f), [("n", "u1"), ("i", "<i4", (k,))])
                frows["n"] = k
                frows["i"] = f
                fh.write(frows.tobytes())
        else:
            fmt = " ".join({"f8": "%r", "f4": "%.9g"}.get(code, "%d") for _, code, _ in cols)
            _write_rows(fh, fmt + "\n", [values for _, _, values in cols])
            if f is not None and len(f):
                k = f.shape[1]
                _write_rows(fh, f"{k}" + " %d" * k + "\n", list(f.T))


def write_obj(path, vertices, faces):
    """Write a Wavefront OBJ (v and f lines only; faces may be polygons or None)."""
    v = _as_vertices(vertices)
    f = None if faces is None else _as_faces(faces, len(v))
    with atomic_open(path, "wb") as fh:
        fh.write(b"# LastWorkbench OBJ\n")
        _write_rows(fh, "v %r %r %r\n", list(v.T))
        if f is not None and len(f):
            _write_rows(fh, "f" + " %d" * f.shape[1] + "\n", list((f + 1).T))


def write_xyz(path, points):
    """Write 'x y z' lines, the lowest common denominator of point-cloud tools."""
    p = _as_vertices(points, "points")
    with atomic_open(path, "wb") as fh:
        _write_rows(fh, "%r %r %r\n", list(p.T))


def write_pcd(path, points, binary=False):
    """Write a PCL point cloud with x y z as 8-byte floats (exact for float64 input)."""
    p = _as_vertices(points, "points")
    n = len(p)
    header = (f"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\n"
              f"SIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\n"
              f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n"
              f"DATA {'binary' if binary else 'ascii'}\n").encode("ascii")
    with atomic_open(path, "wb") as fh:
        fh.write(header)
        if binary:
            fh.write(p.astype("<f8").tobytes())
        else:
            _write_rows(fh, "%r %r %r\n", list(p.T))
