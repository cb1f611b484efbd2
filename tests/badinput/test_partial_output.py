"""A failure after some outputs are written leaves none of them (customize, fit)."""
import argparse
import json
import sys
import types

import pytest

from LastWorkbench.cli import customize as cli_customize
from LastWorkbench.core.atomic import atomic_open
from LastWorkbench.core.errors import LastWBError


def _args(out, **kw):
    base = dict(foot="foot.stl", shoe_type="running", last=None, last_db=None, allowances=None,
                constraints=None, out=str(out))
    base.update(kw)
    return argparse.Namespace(**base)


@pytest.fixture
def fake_pipeline(monkeypatch):
    """customize() returns at once; the FreeCAD layer writes last.step, then fails."""
    result = types.SimpleNamespace(notes=[], report={"format": "lastworkbench-customize-report"})
    monkeypatch.setattr("LastWorkbench.core.customize.customize", lambda *a, **k: result)
    doc = types.ModuleType("fake_doc")

    def write_outputs(res, out):
        with atomic_open(f"{out}/last.step", "w") as fh:
            fh.write("ISO-10303-21;\n")
        raise LastWBError("custom last", "the solid is not valid")
    doc.write_outputs = write_outputs
    monkeypatch.setitem(sys.modules, "fake_doc", doc)
    monkeypatch.setattr(cli_customize, "DOC_MODULE", "fake_doc")
    monkeypatch.setattr(cli_customize.importlib.util, "find_spec", lambda name: True)


def test_customize_failing_midway_leaves_nothing(tmp_path, fake_pipeline):
    out = tmp_path / "job"
    with pytest.raises(LastWBError):
        cli_customize.cmd_customize(_args(out))
    assert not out.exists()                          # the folder it made is gone too


def test_customize_failing_midway_withdraws_an_old_report(tmp_path, fake_pipeline):
    """A rerun into a finished folder that fails half-way: the old report.json must not
    vouch for the new, partial set (lastwb batch would take the job as done)."""
    out = tmp_path / "job"
    out.mkdir()
    (out / "report.json").write_text(json.dumps({"format": "lastworkbench-customize-report"}))
    (out / "notes.txt").write_text("the user's own file\n")
    with pytest.raises(LastWBError):
        cli_customize.cmd_customize(_args(out))
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_customize_failing_before_writing_keeps_an_old_result(tmp_path, monkeypatch):
    def refuse(*a, **k):
        raise LastWBError("foot.stl", "empty file (0 bytes)")
    monkeypatch.setattr("LastWorkbench.core.customize.customize", refuse)
    out = tmp_path / "job"
    out.mkdir()
    (out / "report.json").write_text("{}")
    with pytest.raises(LastWBError):
        cli_customize.cmd_customize(_args(out))
    assert (out / "report.json").read_text() == "{}"  # nothing of this run to take back
