"""The standard last database: graded lasts per shoe type, and picking one for a foot.

The paper picks "the standard last" for a foot by its length from a database (Shi et
al. 2009, section 5) before adapting it.  Here the database is the reproducible output
of lastmodel.construct_last over a grading (resources/shoe_types/grading.json), one
folder per shoe type:

  <db>/<shoe_type>/index.json        metadata of every last (fast selection)
  <db>/<shoe_type>/<size><width>.json  one lastworkbench-last file per last

A last maker's own scanned standard last joins a folder as a lastworkbench-last file,
or as a `lastwb fit` curves JSON with a sidecar <name>.meta.json (resources/lastdb/
README.md).  Selection follows FIELD.md's length rule (last-bottom length = foot length
+ toe allowance - heel allowance), then the nearest width by ball girth (and ball width
when the foot's is known).
"""
import json
import os
from dataclasses import dataclass, field

import numpy as np

from .allowances import ShoeType, load_shoe_type, list_shoe_types, shoe_types_dir
from .atomic import atomic_open
from .errors import InputError, LastWBError
from .lastmodel import StandardLast, construct_last, measure_last

LAST_FORMAT = "lastworkbench-last"
CURVES_FORMAT = "lastworkbench-curves"
INDEX_FORMAT = "lastworkbench-lastdb-index"
SIDECAR_SUFFIX = ".meta.json"
DEFAULT_SPACING = 3.0
DEFAULT_TOLERANCE = 0.05
DIGITS = 4


def default_db_dir():
    from LastWorkbench import RESOURCES
    return os.path.join(RESOURCES, "lastdb")


# ----------------------------------------------------------------------- grading

def load_grading(path=None):
    """The grading rules (resources/shoe_types/grading.json) as plain values."""
    path = path or os.path.join(shoe_types_dir(), "grading.json")
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except (OSError, ValueError) as exc:
        raise InputError(path, f"cannot read the grading rules ({exc})")
    if doc.get("format") != "lastworkbench-grading":
        raise InputError(path, "not a grading file (format must be 'lastworkbench-grading')")
    g = dict(doc)
    g["feature_fractions"] = {k: v for k, v in doc["feature_fractions"].items() if k != "source"}
    g["path"] = path
    return g


def _val(node):
    return node["value"] if isinstance(node, dict) and "value" in node else node


def graded_foot(grading, foot_length, width="M"):
    """The foot a graded last is made for: the base foot moved along the grading rates
    (cross-section girths 0.75 mm and ball width 0.236 mm per mm of length, so larger
    feet come out relatively slimmer, FIELD.md's allometry note; the heel girths, which
    run along the foot, in proportion to length), then `width` fittings away."""
    widths = _val(grading["widths"])
    if width not in widths:
        raise InputError("width", f"{width!r} is not a width of the grading ({', '.join(widths)})")
    k = widths[width]
    base = {key: _val(v) for key, v in grading["base_foot"].items()}
    dl = float(foot_length) - base["foot_length"]
    g_rate, w_rate = _val(grading["girth_per_mm"]), _val(grading["width_per_mm"])
    g_step, w_step = _val(grading["width_girth_step"]), _val(grading["width_ball_width_step"])
    heel_f = _val(grading["width_heel_factor"])
    foot = {"foot_length": float(foot_length)}
    for gname in ("ball_girth", "waist_girth", "instep_girth"):
        foot[gname] = base[gname] + g_rate * dl + g_step * k
    heel_rate = _val(grading["heel_girth_per_mm"])
    for gname in ("long_heel", "short_heel"):
        foot[gname + "_girth"] = base[gname + "_girth"] + heel_rate[gname] * dl + heel_f * g_step * k
    foot["ball_width"] = base["ball_width"] + w_rate * dl + w_step * k
    foot["heel_width"] = base["heel_width"] * foot["ball_width"] / base["ball_width"]
    return {key: round(v, 6) for key, v in foot.items()}


def grading_lengths(grading):
    first, last, step = _val(grading["lengths"])
    return list(range(int(first), int(last) + 1, int(step)))


# ----------------------------------------------------------------------- files

def _num(x):
    v = round(float(x), DIGITS)
    if v == int(v) and abs(v) < 1e15:
        return int(v)
    return v


def _compact(doc):
    """Numbers rounded to 1e-4 mm, integral ones without '.0' (smaller, same value)."""
    if isinstance(doc, dict):
        return {k: _compact(v) for k, v in doc.items()}
    if isinstance(doc, (list, tuple)):
        return [_compact(v) for v in doc]
    if isinstance(doc, np.ndarray):
        return [_compact(v) for v in doc.tolist()]
    if isinstance(doc, bool) or doc is None or isinstance(doc, str):
        return doc
    if isinstance(doc, (int, np.integer)):
        return int(doc)
    if isinstance(doc, (float, np.floating)):
        return _num(doc)
    return doc


def last_document(last):
    """The lastworkbench-last document of a StandardLast (compact numbers)."""
    doc = last.to_dict(DIGITS)
    for s in doc["sections"]:
        for k in ("knots", "poles", "weights"):
            s[k] = _compact(s[k])
        s["z"] = _num(s["z"])
    doc["metadata"] = _compact(doc["metadata"])
    return doc


def dumps_last(doc):
    """One line per metadata item and per section: readable, diffable and small."""
    lines = ["{"]
    for k, v in doc.items():
        if k == "metadata":
            items = [f"  {json.dumps(mk)}: {json.dumps(mv)}" for mk, mv in v.items()]
            lines.append(' "metadata": {\n' + ",\n".join(items) + "\n },")
        elif k != "sections":
            lines.append(f" {json.dumps(k)}: {json.dumps(v)},")
    secs = ",\n".join(json.dumps(s, separators=(",", ":")) for s in doc["sections"])
    lines.append(f' "sections": [\n{secs}\n ]')
    return "\n".join(lines) + "\n}\n"


def write_last(last, path):
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(dumps_last(last_document(last)))


def _read_json(path):
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except json.JSONDecodeError as exc:
        raise InputError(path, f"not valid JSON ({exc.msg} at line {exc.lineno})")
    except OSError as exc:
        raise InputError(path, exc.strerror or str(exc))


def sidecar_path(curves_path):
    base = curves_path[:-5] if curves_path.endswith(".json") else curves_path
    return base + SIDECAR_SUFFIX


def _check_sections(doc, path):
    secs = doc.get("sections")
    if not isinstance(secs, list) or len(secs) < 4:
        raise InputError(path, "needs at least 4 sections")
    for i, s in enumerate(secs):
        missing = [k for k in ("z", "degree", "knots", "mults", "poles", "weights") if k not in s]
        if missing:
            raise InputError(path, f"section {i}: missing {', '.join(missing)}")
        if not s.get("periodic", True):
            raise InputError(path, f"section {i}: not periodic (a closed section is)")
    z = [float(s["z"]) for s in secs]
    if any(b <= a for a, b in zip(z, z[1:])):
        raise InputError(path, "sections must be ordered by increasing z")
    if doc.get("units", "mm") != "mm":
        raise InputError(path, f"units {doc.get('units')!r}: lasts are stored in mm")


REQUIRED_USER_METADATA = ("size", "width")


def load_last(path, grading=None):
    """A StandardLast from a lastworkbench-last file, or from a `lastwb fit` curves JSON
    with its sidecar <name>.meta.json ({"metadata": {...}}).  For a scanned last, every
    measurement the sidecar does not give is measured on the geometry (the landmark
    planes placed by its size and the grading's feature fractions)."""
    path = os.fspath(path)
    doc = _read_json(path)
    fmt = doc.get("format") if isinstance(doc, dict) else None
    if fmt == LAST_FORMAT:
        if doc.get("version") != 1:
            raise InputError(path, f"unsupported version {doc.get('version')!r} (this build reads 1)")
        _check_sections(doc, path)
        return StandardLast.from_dict(doc, source=path)
    if fmt == CURVES_FORMAT:
        _check_sections(doc, path)
        side = sidecar_path(path)
        if not os.path.exists(side):
            raise InputError(path, f"a scanned last needs its sidecar {os.path.basename(side)} "
                                   f"with size, width and shoe type (resources/lastdb/README.md)")
        meta = _read_json(side)
        md = meta.get("metadata", meta) if isinstance(meta, dict) else None
        if not isinstance(md, dict):
            raise InputError(side, "expected {\"metadata\": {...}}")
        missing = [k for k in REQUIRED_USER_METADATA if k not in md]
        if missing:
            raise InputError(side, f"metadata: missing {', '.join(missing)}")
        last = StandardLast.from_dict({"sections": doc["sections"], "metadata": dict(md)}, source=path)
        _complete_user_metadata(last, grading or load_grading(), side)
        return last
    raise InputError(path, f"not a last (format {fmt!r}; expected {LAST_FORMAT!r} or {CURVES_FORMAT!r})")


def _complete_user_metadata(last, grading, where):
    md = last.metadata
    md.setdefault("side", "right")
    md.setdefault("size_system", grading.get("size_system", "mondopoint"))
    md["source"] = "scanned"
    try:
        size = float(md["size"])
    except (TypeError, ValueError):
        raise InputError(where, f"metadata.size {md['size']!r} is not a foot length in mm")
    ha = md.get("heel_allowance")
    if ha is None and md.get("shoe_type") in list_shoe_types():
        ha = load_shoe_type(md["shoe_type"]).heel_allowance
    md.setdefault("foot", {"foot_length": size})
    md.setdefault("feature_fractions", grading["feature_fractions"] | {
        "ball": 0.5 * (grading["feature_fractions"]["D"] + grading["feature_fractions"]["E"])})
    md.setdefault("heel_allowance", 5.0 if ha is None else ha)
    measured = measure_last(last)
    got = []
    for k, v in measured["measurements"].items():
        if k not in md:
            md[k] = v
            got.append(k)
    md.setdefault("landmarks", measured["landmarks"])
    md["measured_keys"] = got


# ----------------------------------------------------------------------- building

def _build_one(job):
    st, grading, length, width, spacing, tolerance = job
    foot = graded_foot(grading, length, width)
    try:
        last = construct_last(foot, st, grading, size=length, width=width, spacing=spacing,
                              tolerance=tolerance, where=f"{st.name} {length}{width}")
    except LastWBError as exc:        # crosses the process boundary as plain data
        return length, width, None, (type(exc).__name__, exc.where, exc.problem), None
    return length, width, dumps_last(last_document(last)), last.metadata, last.timings_s


def _raise_failed(res):
    if res[2] is None:
        kind, where, problem = res[3]
        raise (InputError if kind == "InputError" else LastWBError)(where, problem)


def last_file_name(size, width):
    return f"{int(round(float(size)))}{width}.json"


def build_database(out_dir=None, shoe_types=None, lengths=None, widths=None, spacing=DEFAULT_SPACING,
                   tolerance=DEFAULT_TOLERANCE, grading=None, jobs=1, progress=None):
    """Build (or rebuild) graded lasts into out_dir/<shoe_type>/, with an index.json each.

    Deterministic: every last is built on its own from its rules, so building twice (in
    any order, with any number of jobs) writes the same bytes.  Files a previous build
    listed and this one does not make are removed; anything else (a user's own last) is
    left alone.  Returns a summary dict."""
    out_dir = out_dir or default_db_dir()
    grading = grading or load_grading()
    names = list(shoe_types or list_shoe_types())
    types = [n if isinstance(n, ShoeType) else load_shoe_type(n) for n in names]
    lengths = list(lengths if lengths is not None else grading_lengths(grading))
    widths = list(widths if widths is not None else _val(grading["widths"]))
    for L in lengths:
        if not 150 <= float(L) <= 350:
            raise InputError("lengths", f"{L} mm is not an adult foot length (150-350 mm)")
    jobs_list = [(st, grading, L, w, spacing, tolerance) for st in types for L in lengths for w in widths]
    old = {st.name: _index_files(os.path.join(out_dir, st.name)) for st in types}
    metadata = {}
    summary = {"out": out_dir, "lasts": 0, "bytes": 0, "types": {}}

    def store(i, res):
        """Each last is written as soon as it is built: a late failure keeps the others."""
        _raise_failed(res)
        st = jobs_list[i][0]
        folder = os.path.join(out_dir, st.name)
        os.makedirs(folder, exist_ok=True)
        length, width, text, md, _ = res
        with atomic_open(os.path.join(folder, last_file_name(length, width)), "w", encoding="utf-8") as fh:
            fh.write(text)
        metadata[(st.name, length, width)] = md
        summary["bytes"] += len(text.encode())
        if progress:
            progress(i + 1, len(jobs_list), f"{st.name} {length}{width}")

    if jobs > 1 and len(jobs_list) > 1:
        import multiprocessing as mp
        with mp.get_context("fork").Pool(min(jobs, len(jobs_list))) as pool:
            for i, res in enumerate(pool.imap(_build_one, jobs_list, chunksize=1)):
                store(i, res)
    else:
        for i, job in enumerate(jobs_list):
            store(i, _build_one(job))
    for st in types:
        folder = os.path.join(out_dir, st.name)
        entries = [{"file": last_file_name(L, w), "metadata": _compact(_index_metadata(metadata[(st.name, L, w)]))}
                   for L in lengths for w in widths]
        for fn in old[st.name] - {e["file"] for e in entries}:
            p = os.path.join(folder, fn)
            if os.path.exists(p):
                os.remove(p)
        index = {"format": INDEX_FORMAT, "version": 1, "shoe_type": st.name,
                 "built_by": "lastwb lastdb build", "size_system": grading.get("size_system", "mondopoint"),
                 "lengths": lengths, "widths": widths, "section_spacing": spacing, "tolerance": tolerance,
                 "rules": st.to_dict(), "grading": {k: grading[k] for k in
                                                    ("lengths", "girth_per_mm", "heel_girth_per_mm",
                                                     "width_per_mm", "widths", "width_girth_step",
                                                     "width_ball_width_step", "width_heel_factor",
                                                     "top_height")},
                 "lasts": entries}
        text = json.dumps(index, indent=1) + "\n"
        with atomic_open(os.path.join(folder, "index.json"), "w", encoding="utf-8") as fh:
            fh.write(text)
        summary["bytes"] += len(text.encode())
        summary["lasts"] += len(entries)
        summary["types"][st.name] = len(entries)
    return summary


def _index_metadata(md):
    """What selection and listing need; the rest stays in the last's own file."""
    skip = ("landmarks", "construction", "feature_fractions", "style", "girth_allowance")
    return {k: v for k, v in md.items() if k not in skip}


def _index_files(folder):
    p = os.path.join(folder, "index.json")
    if not os.path.exists(p):
        return set()
    try:
        doc = _read_json(p)
        return {e["file"] for e in doc.get("lasts", [])}
    except (LastWBError, KeyError, TypeError):
        return set()


# ----------------------------------------------------------------------- loading

@dataclass
class LastEntry:
    shoe_type: str
    path: str
    metadata: dict
    kind: str = "standard"          # "standard" (built) | "scanned" (a last maker's own)

    @property
    def label(self):
        return f"{_size_label(self.metadata.get('size'))}{self.metadata.get('width') or ''}"

    def load(self):
        return load_last(self.path)


def _size_label(size):
    try:
        v = float(size)
    except (TypeError, ValueError):
        return str(size)
    return f"{v:g}"


@dataclass
class LastDatabase:
    root: str
    entries: list = field(default_factory=list)

    def types(self):
        return sorted({e.shoe_type for e in self.entries})

    def of_type(self, shoe_type):
        return [e for e in self.entries if e.shoe_type == shoe_type]


def _folder_entries(folder, shoe_type, grading):
    entries = []
    listed = set()
    p = os.path.join(folder, "index.json")
    if os.path.exists(p):
        doc = _read_json(p)
        if doc.get("format") != INDEX_FORMAT:
            raise InputError(p, f"not a last database index (format must be {INDEX_FORMAT!r})")
        for e in doc.get("lasts", []):
            path = os.path.join(folder, e["file"])
            if not os.path.exists(path):
                raise InputError(p, f"lists {e['file']}, which is missing; rebuild with `lastwb lastdb build`")
            entries.append(LastEntry(doc.get("shoe_type", shoe_type), path, e["metadata"]))
            listed.add(e["file"])
    for fn in sorted(os.listdir(folder)):
        if (not fn.endswith(".json") or fn in listed or fn == "index.json"
                or fn.endswith(SIDECAR_SUFFIX)):
            continue
        path = os.path.join(folder, fn)
        doc = _read_json(path)
        fmt = doc.get("format") if isinstance(doc, dict) else None
        if fmt not in (LAST_FORMAT, CURVES_FORMAT):
            continue
        last = load_last(path, grading)
        md = last.metadata
        entries.append(LastEntry(md.get("shoe_type", shoe_type), path,
                                 _index_metadata(md), "scanned" if fmt == CURVES_FORMAT else "standard"))
    return entries


def load_database(db_dir=None, grading=None):
    """Every last under db_dir (the root with one folder per shoe type, or one such folder)."""
    root = os.fspath(db_dir or default_db_dir())
    if not os.path.isdir(root):
        raise InputError(root, "no such last database folder")
    grading = grading or load_grading()
    db = LastDatabase(root)
    subdirs = sorted(d for d in os.listdir(root) if os.path.isdir(os.path.join(root, d)))
    own = _folder_entries(root, os.path.basename(os.path.normpath(root)), grading)
    db.entries.extend(own)
    for d in subdirs:
        db.entries.extend(_folder_entries(os.path.join(root, d), d, grading))
    return db


# ----------------------------------------------------------------------- selection

@dataclass
class Selection:
    last: StandardLast
    reasons: list
    candidates: list
    entry: LastEntry = None


def select_last(foot_measurements, shoe_type, db_dir=None, db=None):
    """The standard last for a foot: size by the length rule, then the nearest width.

    foot_measurements: foot_length and ball_girth (mm), ball_width optional.
    shoe_type: a name or a ShoeType (its allowances, possibly overridden by a job)."""
    st = shoe_type if isinstance(shoe_type, ShoeType) else load_shoe_type(shoe_type)
    foot = dict(foot_measurements)
    for k in ("foot_length", "ball_girth"):
        if foot.get(k) is None:
            raise InputError("foot", f"{k.replace('_', ' ')} is required to pick a last")
        if not isinstance(foot[k], (int, float)) or not foot[k] > 0:
            raise InputError("foot", f"{k.replace('_', ' ')} must be a positive number of mm, got {foot[k]!r}")
    db = db or load_database(db_dir)
    entries = db.of_type(st.name)
    if not entries:
        raise InputError(db.root, f"no {st.name} lasts in the database (types: {', '.join(db.types()) or 'none'})")
    L = float(foot["foot_length"])
    sizes = sorted({float(e.metadata["size"]) for e in entries})
    step = min(np.diff(sizes)) if len(sizes) > 1 else 5.0
    if not sizes[0] - 0.5 * step <= L <= sizes[-1] + 0.5 * step:
        raise InputError("foot length", f"{L:.1f} mm is outside the {st.name} database's "
                                        f"{sizes[0]:g}-{sizes[-1]:g} mm")
    target = L + st.toe_allowance - st.heel_allowance
    by_size = {}
    for e in entries:
        by_size.setdefault(float(e.metadata["size"]), []).append(e)

    def bottom(size):
        return float(np.mean([e.metadata["last_bottom_length"] for e in by_size[size]]))

    size = min(sizes, key=lambda s: (abs(bottom(s) - target), s))
    reasons = [f"foot {L:.1f} mm + toe allowance {st.toe_allowance:.1f} - heel allowance "
               f"{st.heel_allowance:.1f} -> last-bottom {target:.1f} mm: size {size:g} "
               f"({bottom(size):.1f} mm)"]
    ga = st.girth_allowance["ball"]
    g_target = float(foot["ball_girth"]) + ga
    w_target = None
    if foot.get("ball_width") is not None:
        w_target = float(foot["ball_width"]) + st.ball_width_allowance
    cands = []
    for e in by_size[size]:
        md = e.metadata
        dg = md["ball_girth"] - g_target
        score = abs(dg) / 6.35
        dw = None
        if w_target is not None and md.get("ball_width") is not None:
            dw = md["ball_width"] - w_target
            score += 0.5 * abs(dw) / 2.0
        cands.append((score, e, dg, dw))
    cands.sort(key=lambda t: (t[0], t[1].label))
    score, best, dg, dw = cands[0]
    md = best.metadata
    if abs(ga) > 1e-9:
        girth_txt = (f"ball girth {foot['ball_girth']:.1f} mm + girth allowance {ga:+.1f} -> "
                     f"{g_target:.1f} mm: width {md.get('width')} ({md['ball_girth']:.1f} mm)")
    else:
        girth_txt = (f"ball girth {foot['ball_girth']:.1f} mm -> width {md.get('width')} "
                     f"({md['ball_girth']:.1f} mm, girth allowance 0)")
    reasons.append(girth_txt)
    if dw is not None:
        reasons.append(f"ball width {foot['ball_width']:.1f} mm + allowance {st.ball_width_allowance:+.1f} -> "
                       f"{w_target:.1f} mm; width {md.get('width')} has {md['ball_width']:.1f} mm")
    if best.kind == "scanned":
        reasons.append(f"a scanned standard last ({os.path.basename(best.path)})")
    candidates = [{"file": os.path.basename(e.path), "size": e.metadata.get("size"),
                   "width": e.metadata.get("width"), "ball_girth": e.metadata.get("ball_girth"),
                   "ball_width": e.metadata.get("ball_width"),
                   "last_bottom_length": e.metadata.get("last_bottom_length"), "score": round(s, 4)}
                  for s, e, _, _ in cands]
    return Selection(best.load(), reasons, candidates, best)
