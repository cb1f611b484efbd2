"""The standard last database: build -> load -> select, determinism, the committed data."""
import json
import os

import numpy as np
import pytest

from LastWorkbench.core import lastdb
from LastWorkbench.core.errors import InputError
from LastWorkbench.core.lastmodel import TARGET_KEYS

from ..conftest import ROOT

COMMITTED = os.path.join(ROOT, "resources", "lastdb")
GIRTH_KEYS = ("ball_girth", "waist_girth", "instep_girth", "long_heel_girth", "short_heel_girth")


@pytest.fixture(scope="module")
def small_db(tmp_path_factory):
    out = tmp_path_factory.mktemp("lastdb")
    summary = lastdb.build_database(str(out), shoe_types=["running"], lengths=[255, 260],
                                    widths=["N", "M"], jobs=2)
    assert summary["lasts"] == 4 and summary["types"] == {"running": 4}
    return out


def test_build_writes_lasts_and_index(small_db):
    folder = small_db / "running"
    assert sorted(os.listdir(folder)) == ["255M.json", "255N.json", "260M.json", "260N.json", "index.json"]
    index = json.loads((folder / "index.json").read_text())
    assert index["format"] == "lastworkbench-lastdb-index" and index["rules"]["name"] == "running"
    for e in index["lasts"]:
        doc = json.loads((folder / e["file"]).read_text())
        assert doc["format"] == "lastworkbench-last" and doc["version"] == 1 and doc["units"] == "mm"
        for key, value in e["metadata"].items():
            assert doc["metadata"][key] == value, key
        s = doc["sections"][10]
        assert set(s) == {"z", "degree", "periodic", "knots", "mults", "poles", "weights"}
        assert len(s["knots"]) == len(s["poles"]) + 1 == len(s["mults"]) == len(s["weights"]) + 1
        assert all(len(p) == 3 and p[2] == s["z"] for p in s["poles"])
        assert all(round(v, 4) == v for p in s["poles"] for v in p)


def test_rebuilding_gives_identical_bytes(small_db, tmp_path):
    folder = tmp_path / "running"
    folder.mkdir()
    # a previous build listed 250M.json; a user put their own file beside it
    (folder / "index.json").write_text(json.dumps({"format": "lastworkbench-lastdb-index", "version": 1,
                                                   "lasts": [{"file": "250M.json", "metadata": {}}]}))
    (folder / "250M.json").write_text("{}")
    (folder / "mine.txt").write_text("keep")
    lastdb.build_database(str(tmp_path), shoe_types=["running"], lengths=[260], widths=["M"], jobs=1)
    assert (folder / "260M.json").read_bytes() == (small_db / "running" / "260M.json").read_bytes()
    assert sorted(os.listdir(folder)) == ["260M.json", "index.json", "mine.txt"]


def test_load_and_select_round_trip(small_db):
    db = lastdb.load_database(str(small_db))
    assert db.types() == ["running"] and len(db.entries) == 4
    # 258 + 14 - 5 = 267 mm: between the 255 (264) and 260 (269) lasts, nearer 260
    big = {e.label: e.metadata for e in db.entries}
    sel = lastdb.select_last({"foot_length": 258.0, "ball_girth": big["260N"]["ball_girth"] + 1.0},
                             "running", db=db)
    assert (sel.last.metadata["size"], sel.last.metadata["width"]) == (260, "N")
    assert sel.reasons[0].startswith("foot 258.0 mm + toe allowance 14.0 - heel allowance 5.0 -> "
                                     "last-bottom 267.0 mm: size 260 (")
    assert "-> width N (" in sel.reasons[1] and "girth allowance 0" in sel.reasons[1]
    assert [c["width"] for c in sel.candidates] == ["N", "M"]
    wide = lastdb.select_last({"foot_length": 262, "ball_girth": big["260M"]["ball_girth"],
                               "ball_width": big["260M"]["ball_width"]}, "running", db=db)
    assert wide.last.metadata["width"] == "M" and "ball width" in wide.reasons[2]
    assert len(wide.last.sections) > 50


def test_selection_applies_an_overridden_rule(small_db):
    from LastWorkbench.core.allowances import load_shoe_type
    db = lastdb.load_database(str(small_db))
    roomy = load_shoe_type("running").override({"girth_allowance": {"ball": 6.35}})
    g = db.of_type("running")[0].metadata
    sel = lastdb.select_last({"foot_length": 255, "ball_girth": 244.0}, roomy, db=db)
    assert "girth allowance +6.3" in sel.reasons[1] and sel.last.metadata["width"] == "M"
    assert g["size"] in (255, 260)


@pytest.mark.parametrize("length", [340.0, 200.0])
def test_foot_outside_the_range_names_it(small_db, length):
    with pytest.raises(InputError) as exc:
        lastdb.select_last({"foot_length": length, "ball_girth": 250}, "running", db_dir=str(small_db))
    assert str(exc.value) == f"foot length: {length:.1f} mm is outside the running database's 255-260 mm"


def test_selection_needs_the_foot_and_a_type(small_db):
    with pytest.raises(InputError, match="ball girth is required"):
        lastdb.select_last({"foot_length": 255}, "running", db_dir=str(small_db))
    with pytest.raises(InputError, match="no dress_oxford lasts"):
        lastdb.select_last({"foot_length": 255, "ball_girth": 250}, "dress_oxford", db_dir=str(small_db))


def _as_curves(doc):
    """A last's sections written as `lastwb fit` writes a scanned last."""
    return {"format": "lastworkbench-curves", "version": 1, "units": "mm", "source": "scan.stl",
            "sections": [dict(s, n_points=400, max_deviation=0.03) for s in doc["sections"]]}


def test_a_scanned_standard_last_joins_the_database(small_db, tmp_path):
    folder = tmp_path / "running"
    folder.mkdir()
    doc = json.loads((small_db / "running" / "260M.json").read_text())
    (folder / "my_last.json").write_text(json.dumps(_as_curves(doc)))
    with pytest.raises(InputError, match="my_last.meta.json"):
        lastdb.load_database(str(tmp_path))
    (folder / "my_last.meta.json").write_text(json.dumps(
        {"metadata": {"shoe_type": "running", "size": 260, "width": "M", "ball_girth": 251.0}}))
    db = lastdb.load_database(str(tmp_path))
    (e,) = db.entries
    assert e.kind == "scanned" and e.label == "260M"
    md = e.metadata
    assert md["ball_girth"] == 251.0                                # the last maker's own value
    for key in GIRTH_KEYS[1:] + ("ball_width", "heel_height", "cone_height"):   # the rest measured
        assert md[key] == pytest.approx(doc["metadata"][key], abs=0.05), key
    # without its landmarks the toe tip is estimated from the sections
    assert md["last_bottom_length"] == pytest.approx(doc["metadata"]["last_bottom_length"], abs=2.0)
    assert "ball_girth" not in md["measured_keys"] and "stick_length" in md["measured_keys"]
    sel = lastdb.select_last({"foot_length": 260, "ball_girth": 250}, "running", db=db)
    assert "scanned standard last (my_last.json)" in sel.reasons[-1]
    # a lastworkbench-last file dropped into a folder joins it too
    (folder / "copy.json").write_text(json.dumps(doc))
    assert {x.kind for x in lastdb.load_database(str(tmp_path)).entries} == {"scanned", "standard"}


def test_bad_last_files_are_one_line_errors(tmp_path):
    p = tmp_path / "x.json"
    for text, match in [("{", "not valid JSON"), (json.dumps({"format": "other"}), "not a last"),
                        (json.dumps({"format": "lastworkbench-last", "version": 1, "sections": []}),
                         "at least 4 sections")]:
        p.write_text(text)
        with pytest.raises(InputError, match=match) as exc:
            lastdb.load_last(str(p))
        assert "\n" not in str(exc.value)


# ----------------------------------------------------------------------- the committed data

def _committed(shoe_type):
    return json.loads(open(os.path.join(COMMITTED, shoe_type, "index.json")).read())


def test_committed_database_is_complete_and_small():
    total = 0
    for root, _, files in os.walk(COMMITTED):
        total += sum(os.path.getsize(os.path.join(root, f)) for f in files)
    assert total < 16e6
    for t in ("running", "dress_oxford", "work_boot"):
        idx = _committed(t)
        labels = {(e["metadata"]["size"], e["metadata"]["width"]) for e in idx["lasts"]}
        assert labels == {(L, w) for L in range(220, 301, 5) for w in ("N", "M", "W")}


@pytest.mark.parametrize("shoe_type", ["running", "dress_oxford", "work_boot"])
def test_every_committed_section_is_a_valid_closed_nurbs(shoe_type):
    """Stored knots survive their rounding: strictly increasing, as a periodic curve needs."""
    for e in _committed(shoe_type)["lasts"]:
        doc = json.load(open(os.path.join(COMMITTED, shoe_type, e["file"])))
        for s in doc["sections"]:
            assert np.diff(s["knots"]).min() >= 1e-3 - 1e-9, (e["file"], s["z"])
        last = lastdb.StandardLast.from_dict(doc)           # ClosedNurbs checks the knots
        assert len(last.sections) == len(doc["sections"])
        assert doc["metadata"]["max_deviation"] <= 1.05 * doc["metadata"]["tolerance"] + 1e-4


@pytest.mark.parametrize("shoe_type", ["running", "dress_oxford", "work_boot"])
def test_committed_grading_is_monotone(shoe_type):
    lasts = [e["metadata"] for e in _committed(shoe_type)["lasts"]]
    for w in ("N", "M", "W"):
        row = sorted((m for m in lasts if m["width"] == w), key=lambda m: m["size"])
        for key in ("stick_length", "last_bottom_length", "ball_width") + GIRTH_KEYS:
            v = [m[key] for m in row]
            assert all(b > a for a, b in zip(v, v[1:])), (w, key, v)
        # allometry (FIELD.md): graded, not scaled, so longer lasts are relatively slimmer
        ratio = [m["ball_girth"] / m["size"] for m in row]
        assert all(b < a for a, b in zip(ratio, ratio[1:]))
    for size in (220, 265, 300):
        at = {m["width"]: m for m in lasts if m["size"] == size}
        for key in ("ball_girth", "ball_width", "waist_girth"):
            assert at["N"][key] < at["M"][key] < at["W"][key]
    for m in lasts:
        for key in TARGET_KEYS:
            assert abs(m[key] - m["targets"][key]) < 0.5, (m["size"], m["width"], key)


@pytest.mark.parametrize("shoe_type, size, width", [("running", 265, "M"), ("dress_oxford", 220, "W")])
def test_committed_lasts_are_what_the_code_builds(shoe_type, size, width):
    """Code and data cannot drift: rebuild a sample and compare (bytes on the machine that
    built them; values and geometry within 1e-3 mm anywhere)."""
    from LastWorkbench.core.allowances import load_shoe_type
    idx = _committed(shoe_type)
    path = os.path.join(COMMITTED, shoe_type, lastdb.last_file_name(size, width))
    _, _, text, _, _ = lastdb._build_one((load_shoe_type(shoe_type), lastdb.load_grading(), size, width,
                                          idx["section_spacing"], idx["tolerance"]))
    committed = open(path, encoding="utf-8").read()
    if text == committed:
        return
    new, old = json.loads(text), json.loads(committed)
    for key in TARGET_KEYS + ("stick_length", "ball_width", "heel_height", "toe_spring", "cone_height"):
        assert new["metadata"][key] == pytest.approx(old["metadata"][key], abs=1e-3), key
    a = lastdb.StandardLast.from_dict(new)
    b = lastdb.StandardLast.from_dict(old)
    assert np.allclose(a.z, b.z)
    assert np.abs(a.rings(90) - b.rings(90)).max() < 1e-3
