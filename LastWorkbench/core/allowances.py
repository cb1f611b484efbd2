"""Shoe types: the allowance rules and style of a last, loaded from resources/shoe_types.

The rules are data (one JSON per shoe type, every value with its source) because a
last engineer tunes them per customer, factory and season; a job overrides any of
them (ShoeType.override) without touching the files.  Each value in a file is
{"value": v, "unit": ..., "source": "FIELD.md: ..." | "project choice: ..."}; the
loader keeps the sources so a report can say where a number came from.

Allowances are last minus foot (mm): a girth allowance of -6.35 makes the last's
girth one width (FIELD.md: 6.35 mm) under the foot's.  The bounds below only refuse
values no last could have (a typo, a wrong unit), not unusual designs.
"""
import copy
import json
import os
from dataclasses import dataclass, field

from .errors import InputError

FORMAT = "lastworkbench-shoe-type"
GIRTHS = ("ball", "waist", "instep", "long_heel", "short_heel")
TOE_SHAPES = ("round", "oblique", "square", "almond", "pointed")
CLEARANCE_REGIONS = ("toe_box", "ball", "heel")

# flat key -> (kind, low, high, what it is); kind: num | choice | pair | fractions | regions
RULES = {
    "toe_allowance": ("num", 0.0, 80.0, "mm the last's toe extends past the foot's"),
    "heel_allowance": ("num", 0.0, 20.0, "mm the last's seat back lies ahead of the foot's heel point"),
    "heel_height": ("num", 0.0, 120.0, "mm of the heel seat over the ground"),
    "toe_spring": ("num", 0.0, 40.0, "mm of the toe tip over the ground"),
    **{f"girth_allowance.{g}": ("num", -30.0, 30.0, f"mm last minus foot {g.replace('_', ' ')} girth")
       for g in GIRTHS},
    "ball_width_allowance": ("num", -15.0, 15.0, "mm last minus foot ball width"),
    "min_clearance": ("regions", 0.0, 15.0, "mm the foot must stay inside the last, per region"),
    "top_height": ("num", 50.0, 250.0, "mm of the cone top over the heel seat, for the base foot length"),
}
STYLE = {
    "toe_shape": ("choice", TOE_SHAPES, None, "toe outline"),
    "toe_rounding": ("num", 1.0, 5.0, "superellipse exponent of the toe outline"),
    "toe_tip_offset": ("num", -0.3, 0.5, "toe tip, ball widths medial of the long axis"),
    "toe_height": ("num", 8.0, 50.0, "mm of the last over its bottom at the foot's toe tip"),
    "toe_end_length": ("num", 5.0, 80.0, "mm over which the toe rounds down to the tip"),
    "toe_turn": ("pair", 0.6, 0.98, "foot-length fractions where the outline turns into the toe"),
    "feather_edge_radius": ("num", 0.2, 8.0, "mm rounding of the feather edge"),
    "cone_edge_radius": ("num", 0.2, 10.0, "mm rounding of the cone edge"),
    "bottom_crown": ("num", 0.0, 8.0, "mm of the feather edge over the bottom centre"),
    "bottom_width": ("fractions", 0.3, 1.0, "feather half width over widest half width"),
    "heel_convexity_height": ("num", 5.0, 45.0, "mm of the heel curve's rearmost point over the seat"),
    "heel_lean": ("num", 0.0, 40.0, "mm the heel curve leans forward up to the cone"),
    "seat_length": ("num", 0.1, 0.35, "foot-length fraction of the flat heel seat"),
    "cone_front": ("num", 0.2, 0.45, "foot-length fraction of the cone top's front"),
    "cone_dome": ("num", 0.5, 20.0, "mm of the body's apex over the cone cut"),
    "dorsum_fullness": ("num", 1.5, 4.0, "superellipse exponent of the upper section"),
    "toe_box_fullness": ("num", 1.5, 4.0, "superellipse exponent of the toe box section"),
}
BOTTOM_WIDTH_KEYS = ("heel", "waist_medial", "waist_lateral", "ball", "toe")


def shoe_types_dir():
    from LastWorkbench import RESOURCES
    return os.path.join(RESOURCES, "shoe_types")


@dataclass(frozen=True)
class ShoeType:
    """One shoe type's rules (mm) and style; `sources` maps each flat key to its source."""
    name: str
    description: str
    toe_allowance: float
    heel_allowance: float
    heel_height: float
    toe_spring: float
    girth_allowance: dict
    ball_width_allowance: float
    min_clearance: dict
    top_height: float
    style: dict
    sources: dict = field(default_factory=dict, compare=False)
    path: str = field(default="", compare=False)

    def get(self, key):
        """Value of a flat key such as 'girth_allowance.ball' or 'style.toe_shape'."""
        head, _, tail = key.partition(".")
        if head == "style":
            return self.style[tail]
        value = getattr(self, head)
        return value[tail] if tail else value

    def override(self, changes, source="override"):
        """A new ShoeType with some rules replaced; validated like a file.

        changes: nested like the file ({"girth_allowance": {"ball": 3}, "style":
        {"toe_shape": "round"}}) or flat ({"girth_allowance.ball": 3}); values plain or
        {"value": v, "source": s}."""
        doc = self.to_dict()
        for key, value in _flatten_changes(changes):
            src = source
            if isinstance(value, dict) and "value" in value:
                src, value = value.get("source", source), value["value"]
            section, name = ("style", key[6:]) if key.startswith("style.") else ("rules", key)
            old = doc[section].get(name, {}).get("value") if "." not in name else None
            if isinstance(old, dict) and isinstance(value, dict):
                value = {**old, **value}          # a partial style.bottom_width
            if section == "rules" and name not in RULES and not name.startswith("min_clearance."):
                raise InputError("override", f"unknown rule {key!r}; known: {', '.join(sorted(RULES))}, style.*")
            if section == "style" and name not in STYLE:
                raise InputError("override", f"unknown style {key!r}; known: "
                                             f"{', '.join('style.' + k for k in sorted(STYLE))}")
            _set(doc[section], name, {"value": value, "source": src})
        return _from_doc(doc, self.path or self.name, where_prefix=f"{self.name} override")

    def to_dict(self):
        """The file form (format lastworkbench-shoe-type) with the sources."""
        def wrap(key, v):
            return {"value": copy.deepcopy(v), "source": self.sources.get(key, "")}
        rules = {k: wrap(k, self.get(k)) for k in RULES if "." not in k}
        rules["girth_allowance"] = {g: wrap(f"girth_allowance.{g}", self.girth_allowance[g]) for g in GIRTHS}
        rules["min_clearance"] = {r: wrap(f"min_clearance.{r}", v) for r, v in self.min_clearance.items()}
        style = {k: wrap(f"style.{k}", v) for k, v in self.style.items()}
        return {"format": FORMAT, "version": 1, "name": self.name, "description": self.description,
                "rules": rules, "style": style}

    def summary(self):
        g = self.girth_allowance
        return (f"{self.name}: toe allowance {self.toe_allowance:g} mm, heel allowance "
                f"{self.heel_allowance:g} mm, heel height {self.heel_height:g} mm, toe spring "
                f"{self.toe_spring:g} mm, girths " + ", ".join(f"{k} {g[k]:+g}" for k in GIRTHS)
                + f", ball width {self.ball_width_allowance:+g} mm, {self.style['toe_shape']} toe")


def _flatten_changes(changes, prefix=""):
    """(flat key, value) pairs; 'style', 'girth_allowance' and 'min_clearance' nest."""
    if not isinstance(changes, dict):
        raise InputError("override", f"expected a dict of rules, got {type(changes).__name__}")
    for k, v in changes.items():
        key = f"{prefix}{k}"
        if key in ("style", "girth_allowance", "min_clearance") and isinstance(v, dict) and "value" not in v:
            yield from _flatten_changes(v, key + ".")
        else:
            yield key, v


def _set(section, name, item):
    head, _, tail = name.partition(".")
    if tail:
        section.setdefault(head, {})[tail] = item
    else:
        section[head] = item


def _value(where, node, key):
    if not isinstance(node, dict) or "value" not in node:
        raise InputError(where, f"{key}: expected {{\"value\": ..., \"source\": ...}}")
    return node["value"], str(node.get("source", ""))


def _number(where, key, v, lo, hi, what):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v:
        raise InputError(where, f"{key}: expected a number ({what}), got {v!r}")
    if not lo <= v <= hi:
        raise InputError(where, f"{key} = {v:g} is outside {lo:g}..{hi:g} ({what})")
    return float(v)


def _check(where, key, spec, v):
    kind, lo, hi, what = spec
    if kind == "num":
        return _number(where, key, v, lo, hi, what)
    if kind == "choice":
        if v not in lo:
            raise InputError(where, f"{key} = {v!r} is not one of {', '.join(lo)}")
        return v
    if kind == "pair":
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise InputError(where, f"{key}: expected [medial, lateral] ({what}), got {v!r}")
        return [_number(where, key, x, lo, hi, what) for x in v]
    if kind == "fractions":
        if not isinstance(v, dict) or set(v) != set(BOTTOM_WIDTH_KEYS):
            raise InputError(where, f"{key}: expected {{{', '.join(BOTTOM_WIDTH_KEYS)}}}, got {v!r}")
        return {k: _number(where, f"{key}.{k}", v[k], lo, hi, what) for k in BOTTOM_WIDTH_KEYS}
    raise AssertionError(kind)


def _from_doc(doc, path, where_prefix=None):
    where = where_prefix or path
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InputError(where, f"not a shoe type file (format must be {FORMAT!r})")
    if doc.get("version") != 1:
        raise InputError(where, f"unsupported version {doc.get('version')!r} (this build reads 1)")
    name = doc.get("name")
    if not isinstance(name, str) or not name.strip():
        raise InputError(where, "name: missing")
    rules, style = doc.get("rules"), doc.get("style")
    if not isinstance(rules, dict) or not isinstance(style, dict):
        raise InputError(where, "needs 'rules' and 'style' objects")
    sources, out = {}, {}
    for key, spec in RULES.items():
        head, _, tail = key.partition(".")
        if spec[0] == "regions":
            node = rules.get(head, {})
            if not isinstance(node, dict):
                raise InputError(where, f"{head}: expected an object of regions")
            regions = {}
            for region, item in node.items():
                if region not in CLEARANCE_REGIONS:
                    raise InputError(where, f"{head}.{region}: unknown region; known: {', '.join(CLEARANCE_REGIONS)}")
                v, src = _value(where, item, f"{head}.{region}")
                regions[region] = _number(where, f"{head}.{region}", v, spec[1], spec[2], spec[3])
                sources[f"{head}.{region}"] = src
            out[head] = regions
            continue
        node = rules.get(head)
        if tail:
            node = node.get(tail) if isinstance(node, dict) else None
        if node is None:
            raise InputError(where, f"{key}: missing rule ({spec[3]})")
        v, src = _value(where, node, key)
        val = _check(where, key, spec, v)
        sources[key] = src
        if tail:
            out.setdefault(head, {})[tail] = val
        else:
            out[head] = val
    extra = set(rules) - {k.partition(".")[0] for k in RULES}
    if extra:
        raise InputError(where, f"unknown rule {sorted(extra)[0]!r}; known: {', '.join(sorted(RULES))}")
    st = {}
    for key, spec in STYLE.items():
        if key not in style:
            raise InputError(where, f"style.{key}: missing ({spec[3]})")
        v, src = _value(where, style[key], f"style.{key}")
        st[key] = _check(where, f"style.{key}", spec, v)
        sources[f"style.{key}"] = src
    extra = set(style) - set(STYLE)
    if extra:
        raise InputError(where, f"unknown style {sorted(extra)[0]!r}; known: {', '.join(sorted(STYLE))}")
    if st["heel_convexity_height"] >= out["top_height"] - 20:
        raise InputError(where, f"style.heel_convexity_height = {st['heel_convexity_height']:g} must be "
                                f"at least 20 mm under the cone (top_height {out['top_height']:g})")
    return ShoeType(name=name, description=str(doc.get("description", "")), style=st,
                    sources=sources, path=path if os.path.exists(str(path)) else "", **out)


def _resolve(name_or_path, folder=None):
    s = os.fspath(name_or_path)
    if s.endswith(".json") or os.sep in s or (os.altsep and os.altsep in s):
        return s
    return os.path.join(folder or shoe_types_dir(), f"{s}.json")


def load_shoe_type(name_or_path, folder=None):
    """ShoeType from a bundled name ('running') or a JSON file path."""
    path = _resolve(name_or_path, folder)
    if not os.path.exists(path):
        if path != os.fspath(name_or_path):
            known = ", ".join(list_shoe_types(folder)) or "none"
            raise InputError("shoe type", f"unknown shoe type {name_or_path!r}; available: {known}")
        raise InputError(path, "no such file")
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except json.JSONDecodeError as exc:
        raise InputError(path, f"not valid JSON ({exc.msg} at line {exc.lineno})")
    except OSError as exc:
        raise InputError(path, exc.strerror or str(exc))
    return _from_doc(doc, path)


def list_shoe_types(folder=None):
    """Names of the shoe type files in the folder (bundled ones by default), sorted."""
    folder = folder or shoe_types_dir()
    names = []
    for fn in sorted(os.listdir(folder)) if os.path.isdir(folder) else []:
        if not fn.endswith(".json"):
            continue
        try:
            with open(os.path.join(folder, fn), encoding="utf-8") as fh:
                if json.load(fh).get("format") == FORMAT:
                    names.append(fn[:-5])
        except (OSError, ValueError, AttributeError):
            continue
    return names
