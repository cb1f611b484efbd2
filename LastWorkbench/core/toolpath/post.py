"""Posts: a Toolpath to G-code for LinuxCNC, grblHAL (4 axes) and Fanuc-style controls.

Machines are data (resources/machines/*.json, fields in its README.md): the axis letters
and mapping, travel, spindle, feeds, rapid rates, clamp stubs, blank, and the dialect.
Feeds with the A axis turning are a rotary machine's trap: LinuxCNC's G94 counts only
the XYZ length (a pure rotary move is in deg/min), so the LinuxCNC and grblHAL posts
use G93 inverse time (each G1 takes 1/F minutes and carries its own F); a control
without G93 gets G94 with a per-move F that counts degrees as if they were mm (the
usual Fanuc convention), which gives the same time per move.  A is in degrees and
unwrapped (the helix turns A monotonically through many revolutions).
"""
import json
import os

import numpy as np

from ..errors import InputError
from .strategy import FEED, RAPID

MACHINE_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__))))), "resources", "machines")
POSTS = {"linuxcnc": "last_lathe_linuxcnc", "grblhal": "grblhal_4axis", "fanuc": "fanuc_style"}
REQUIRED = ("post", "axes", "feeds", "rapid", "dialect")


def available():
    names = sorted(os.path.splitext(n)[0] for n in os.listdir(MACHINE_DIR) if n.endswith(".json"))
    return sorted(POSTS) + [n for n in names if n not in POSTS.values()]


def load_machine(name_or_path):
    """A machine dict from a post name (linuxcnc, grblhal, fanuc), a machine file name in
    resources/machines, or a path to a JSON file."""
    key = str(name_or_path)
    if os.path.isfile(key):
        path = key
    else:
        stem = POSTS.get(key, key)
        path = os.path.join(MACHINE_DIR, stem + ".json")
        if not os.path.isfile(path):
            raise InputError("--post", f"unknown post or machine {key!r} (have: {', '.join(available())})")
    try:
        with open(path, encoding="utf-8") as fh:
            m = json.load(fh)
    except (OSError, ValueError) as exc:
        raise InputError(path, f"cannot read the machine file ({exc})")
    if not isinstance(m, dict):
        raise InputError(path, "a machine file is a JSON object")
    missing = [k for k in REQUIRED if k not in m]
    if missing:
        raise InputError(path, f"missing {', '.join(missing)}")
    if m["post"] not in POSTS:
        raise InputError(path, f"unknown post dialect {m['post']!r} (have: {', '.join(sorted(POSTS))})")
    m.setdefault("name", os.path.splitext(os.path.basename(path))[0])
    m["_path"] = path
    return m


# -- move timing (the cycle time and the feed words share it) ---------------------------

def move_table(toolpath, machine):
    """Arrays over the moves: kind, machine words (axial, radial tip, A) and duration in
    minutes.  A feed move lasts its tip path length / feed (tip speed relative to the
    part, the circumferential part at the mean tip radius), and never less than the
    rotary axis allows; a rapid lasts its slowest axis."""
    mv = np.array(toolpath.moves(), float)
    kind, a, z, R, feed = mv.T
    r = toolpath.tool.radius
    ax = machine["axes"]
    X = ax["axial"].get("sign", 1) * z + ax["axial"].get("offset", 0.0)
    tip = R - r
    Zr = ax["radial"].get("sign", 1) * tip + ax["radial"].get("offset", 0.0)
    A = ax["rotary"].get("sign", 1) * a
    dX, dZ, dA = np.diff(X, prepend=X[0]), np.diff(Zr, prepend=Zr[0]), np.diff(A, prepend=A[0])
    tip_mean = np.maximum(0.5 * (tip + np.r_[tip[0], tip[:-1]]), 0.0)
    arc = np.radians(np.abs(dA)) * tip_mean
    length = np.sqrt(dX ** 2 + dZ ** 2 + arc ** 2)
    rot_max = float(machine.get("max_rotary_feed") or machine["rapid"]["rotary"])
    with np.errstate(divide="ignore", invalid="ignore"):
        t_feed = np.maximum(length / np.where(feed > 0, feed, np.inf), np.abs(dA) / rot_max)
    lin, rot = float(machine["rapid"]["linear"]), float(machine["rapid"]["rotary"])
    t_rapid = np.maximum(np.maximum(np.abs(dX), np.abs(dZ)) / lin, np.abs(dA) / rot)
    t = np.where(kind == RAPID, t_rapid, t_feed)
    t[0] = 0.0 if kind[0] == FEED else t_rapid[0]
    return {"kind": kind.astype(int), "X": X, "Z": Zr, "A": A, "dX": dX, "dZ": dZ, "dA": dA,
            "t": np.nan_to_num(t), "feed": feed}


def check_travel(table, machine):
    tr = machine.get("travel", {})
    for key, name in (("X", "axial"), ("Z", "radial")):
        lim = tr.get(name)
        if lim:
            lo, hi = float(table[key].min()), float(table[key].max())
            if lo < lim[0] - 1e-9 or hi > lim[1] + 1e-9:
                letter = machine["axes"][name]["letter"]
                raise InputError("machine", f"{letter} runs {lo:.1f}..{hi:.1f} mm, beyond the travel "
                                            f"{lim[0]}..{lim[1]} of {machine['name']}")


def cycle_time_s(toolpath, machine):
    return float(move_table(toolpath, machine)["t"].sum() * 60.0)


# -- G-code -----------------------------------------------------------------------------

def _num(x, dec):
    s = f"{x:.{dec}f}"
    if "." in s:
        s = s.rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def blocks(toolpath, machine):
    """The program as (words, comment) blocks, words a list of (letter, value or code)."""
    d = machine["dialect"]
    dec = int(d.get("decimals", 4))
    ax = machine["axes"]
    LX, LZ, LA = ax["axial"]["letter"], ax["radial"]["letter"], ax["rotary"]["letter"]
    tab = move_table(toolpath, machine)
    check_travel(tab, machine)
    tool_no = int(machine.get("tool_number", 1))
    sp = machine.get("spindle", {})
    rpm = float(sp.get("rpm", 12000))
    if sp.get("max_rpm") and rpm > sp["max_rpm"]:
        raise InputError("machine", f"spindle {rpm} rpm is above the machine's {sp['max_rpm']} rpm")
    out = []
    tool = toolpath.tool
    out.append(([], f"LastWorkbench rotary toolpath for {machine['name']}"))
    out.append(([], f"tool T{tool_no}: {tool.diameter:g} mm ball end; scallop "
                    f"{toolpath.params.get('scallop', 0):g} mm"))
    out.append(([("G", "21"), ("G", "90"), ("G", "17"), ("G", "40")] +
                ([("G", "49")] if d.get("tool_length_offset") else []) + [("G", "94")], None))
    if d.get("path_tolerance"):
        out.append(([("G", "64"), ("P", _num(d["path_tolerance"], dec))], None))
    if d.get("tool_change"):
        out.append(([("T", str(tool_no)), ("M", "6")], None))
    if d.get("tool_length_offset"):
        out.append(([("G", "43"), ("H", str(tool_no))], None))
    out.append(([("S", _num(rpm, 0)), ("M", "3")], None))
    inverse = bool(d.get("inverse_time"))
    combined = bool(d.get("combined_feed"))
    mode = "G94"
    last = {}
    op = None
    k_pass = 0
    n = len(tab["kind"])
    for i in range(n):
        kind = tab["kind"][i]
        words = []
        pos = {LX: tab["X"][i], LZ: tab["Z"][i], LA: tab["A"][i]}
        if kind == RAPID:
            comment = None
            if i + 1 < n and tab["kind"][i + 1] == FEED and (i == 0 or tab["kind"][i - 1] == RAPID):
                comment = f"{toolpath.passes[k_pass].op} pass {k_pass + 1}"
                k_pass += 1
            if mode != "G94" and inverse:
                out.append(([("G", "94")], None))
                mode = "G94"
            moved = [(L, pos[L]) for L in (LZ, LX, LA) if L not in last or
                     _num(pos[L], dec) != _num(last[L], dec)]
            if not moved:
                continue
            if LZ in dict(moved) and len(moved) > 1:
                # up: retract first, then across; down: across first, then in
                up = last.get(LZ, -np.inf) < pos[LZ]
                first = [m for m in moved if (m[0] == LZ) == up]
                moved = [m for m in moved if (m[0] == LZ) != up]
                out.append(([("G", "0")] + [(L, _num(v, dec)) for L, v in first], comment))
                comment = None
            out.append(([("G", "0")] + [(L, _num(v, dec)) for L, v in moved], comment))
            last.update(pos)
            continue
        moved = [(L, pos[L]) for L in (LX, LZ, LA) if _num(pos[L], dec) != _num(last.get(L, np.nan), dec)]
        if not moved:
            continue
        t = max(tab["t"][i], 1e-9)
        rotary = any(L == LA for L, _ in moved)
        if inverse and rotary:
            if mode != "G93":
                out.append(([("G", "93")], None))
                mode = "G93"
            fword = _num(1.0 / t, dec)
        elif combined:
            dist = np.sqrt(tab["dX"][i] ** 2 + tab["dZ"][i] ** 2 + tab["dA"][i] ** 2)
            fword = _num(dist / t, max(dec - 2, 1))
        else:
            if mode != "G94":
                out.append(([("G", "94")], None))
                mode = "G94"
            fword = _num(tab["feed"][i], 1)
        words = [("G", "1")] + [(L, _num(v, dec)) for L, v in moved] + [("F", fword)]
        out.append((words, None))
        last.update(pos)
    if mode != "G94":
        out.append(([("G", "94")], None))
    out.append(([("M", "5")], None))
    if d.get("home_at_end"):
        out.append(([("raw", d["home_at_end"])], None))
    out.append(([("M", d.get("end", "M2").lstrip("M"))], None))
    return out


def gcode(toolpath, machine):
    """The program text."""
    d = machine["dialect"]
    lines = []
    if d.get("percent_delimiters"):
        lines.append("%")
    if d.get("program_number") is not None:
        lines.append(f"O{int(d['program_number']):04d} (LASTWB)")
    nline = 0
    for words, comment in blocks(toolpath, machine):
        text = " ".join(v if L == "raw" else f"{L}{v}" for L, v in words)
        if comment:
            text = (text + " " if text else "") + f"({comment.replace('(', '[').replace(')', ']')})"
        if d.get("line_numbers") and words:
            nline += 10
            text = f"N{nline} " + text
        lines.append(text)
    if d.get("percent_delimiters"):
        lines.append("%")
    return "\n".join(lines) + "\n"


def count_moves(text):
    """G0/G1 blocks in a program (modal G words are written on every move here)."""
    import re
    return sum(1 for ln in text.splitlines() if re.search(r"(^|\s)G[01](\s|$)", ln.split("(")[0]))
