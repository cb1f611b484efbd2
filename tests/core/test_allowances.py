"""Shoe type rules: bundled data with sources, overrides, and one-line refusals of absurd values."""
import json

import pytest

from LastWorkbench.core.allowances import (GIRTHS, RULES, STYLE, ShoeType, list_shoe_types,
                                           load_shoe_type, shoe_types_dir)
from LastWorkbench.core.errors import InputError

BUNDLED = ("dress_oxford", "running", "work_boot")


def test_bundled_types_are_listed():
    assert set(BUNDLED) <= set(list_shoe_types())
    assert "grading" not in list_shoe_types()


@pytest.mark.parametrize("name", BUNDLED)
def test_every_value_has_a_source(name):
    st = load_shoe_type(name)
    assert isinstance(st, ShoeType) and st.name == name
    keys = [k for k in RULES if k != "min_clearance"] + [f"min_clearance.{r}" for r in st.min_clearance]
    keys += [f"style.{k}" for k in STYLE]
    for key in keys:
        src = st.sources[key]
        assert src.startswith("FIELD.md") or src.startswith("project choice") or "synthetic_foot" in src, (key, src)
        if src.startswith("project choice"):
            assert len(src) > len("project choice: ") + 10, f"{key}: a project choice needs its reason"


def test_types_differ_as_a_last_engineer_expects():
    run, dress, boot = (load_shoe_type(n) for n in ("running", "dress_oxford", "work_boot"))
    assert dress.toe_allowance > boot.toe_allowance > run.toe_allowance
    assert dress.heel_height > boot.heel_height > run.heel_height
    assert boot.top_height > run.top_height and boot.top_height > dress.top_height
    assert dress.style["toe_rounding"] < 2 < boot.style["toe_rounding"]
    assert dress.style["feather_edge_radius"] < run.style["feather_edge_radius"]
    assert boot.girth_allowance["ball"] > run.girth_allowance["ball"]
    # classic practice (FIELD.md): joint at full measure, waist/instep/heel two widths under
    assert dress.girth_allowance["ball"] == 0
    assert all(dress.girth_allowance[g] == pytest.approx(-12.7) for g in ("waist", "instep", "long_heel"))


def test_override_returns_a_new_validated_type():
    st = load_shoe_type("running")
    new = st.override({"toe_allowance": 12, "girth_allowance": {"ball": 3.0},
                       "style": {"toe_shape": "round", "bottom_width": {"ball": 0.9}}})
    assert (new.toe_allowance, new.girth_allowance["ball"], new.style["toe_shape"]) == (12.0, 3.0, "round")
    assert new.style["bottom_width"]["ball"] == 0.9 and new.style["bottom_width"]["heel"] == st.style["bottom_width"]["heel"]
    assert new.sources["toe_allowance"] == "override"
    assert st.toe_allowance == 14.0 and st.girth_allowance["ball"] == 0.0     # the original is untouched
    flat = st.override({"girth_allowance.waist": {"value": -6.35, "source": "customer asked"}})
    assert flat.girth_allowance["waist"] == -6.35 and flat.sources["girth_allowance.waist"] == "customer asked"
    assert flat.get("girth_allowance.waist") == -6.35 and flat.get("style.toe_shape") == "oblique"


@pytest.mark.parametrize("change, field", [
    ({"toe_allowance": -5}, "toe_allowance"),
    ({"toe_allowance": 200}, "toe_allowance"),
    ({"heel_height": 300}, "heel_height"),
    ({"girth_allowance": {"ball": 45}}, "girth_allowance.ball"),
    ({"girth_allowance": {"instep": "wide"}}, "girth_allowance.instep"),
    ({"style": {"toe_shape": "pointy"}}, "style.toe_shape"),
    ({"style": {"toe_turn": [0.8]}}, "style.toe_turn"),
    ({"min_clearance": {"toe_box": -1}}, "min_clearance.toe_box"),
    ({"sole_thickness": 3}, "sole_thickness"),
])
def test_absurd_overrides_are_refused_in_one_line(change, field):
    with pytest.raises(InputError) as exc:
        load_shoe_type("running").override(change)
    msg = str(exc.value)
    assert "\n" not in msg and field in msg


def _copy(tmp_path, name="running", **rules):
    with open(f"{shoe_types_dir()}/{name}.json") as fh:
        doc = json.load(fh)
    for k, v in rules.items():
        doc["rules"][k]["value"] = v
    path = tmp_path / f"{name}_custom.json"
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("value", [-5.0, 200.0])
def test_absurd_file_values_name_the_file_and_field(tmp_path, value):
    path = _copy(tmp_path, toe_allowance=value)
    with pytest.raises(InputError) as exc:
        load_shoe_type(str(path))
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg and "toe_allowance" in msg and f"{value:g}" in msg


def test_broken_files_and_unknown_names(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_shoe_type(str(bad))
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(InputError, match="not a shoe type file"):
        load_shoe_type(str(other))
    with pytest.raises(InputError, match="available: .*running"):
        load_shoe_type("sneaker")
    doc = json.loads(_copy(tmp_path).read_text())
    del doc["rules"]["toe_spring"]
    missing = tmp_path / "missing.json"
    missing.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="toe_spring: missing"):
        load_shoe_type(str(missing))


def test_file_form_round_trips(tmp_path):
    st = load_shoe_type("dress_oxford").override({"toe_spring": 6})
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(st.to_dict()))
    again = load_shoe_type(str(path))
    assert again == st and again.sources == st.sources
    assert set(again.girth_allowance) == set(GIRTHS)
    assert list_shoe_types(str(tmp_path)) == ["mine"]
