"""`lastwb lastdb build | list | select`: outputs, exit status, one-line errors."""
import json
import os

import pytest

from LastWorkbench.cli import main as cli_main

from .conftest import ROOT

MODULE = "LastWorkbench.cli.lastdb"
COMMITTED = os.path.join(ROOT, "resources", "lastdb")


@pytest.fixture
def lastwb(monkeypatch, capsys):
    """main() with the lastdb subcommand registered (the lead adds it to SUBCOMMANDS)."""
    if MODULE not in cli_main.SUBCOMMANDS:
        monkeypatch.setattr(cli_main, "SUBCOMMANDS", cli_main.SUBCOMMANDS + [MODULE])

    def run(*args):
        rc = cli_main.main([str(a) for a in args])
        out, err = capsys.readouterr()
        return rc, out, err
    return run


def test_list_the_bundled_database(lastwb):
    rc, out, err = lastwb("lastdb", "list")
    assert rc == 0, err
    lines = out.strip().splitlines()
    assert [ln.split(":")[0] for ln in lines] == ["dress_oxford", "running", "work_boot"]
    assert all("51 lasts, sizes 220-300 mm, widths M N W" in ln for ln in lines)


def test_select_prints_the_reasons(lastwb):
    rc, out, _ = lastwb("lastdb", "select", "--shoe-type", "running", "--foot-length", 265,
                        "--ball-girth", 250)
    assert rc == 0
    assert out.startswith("running 265M: ") and "foot 265.0 mm + toe allowance 14.0 - heel allowance 5.0" in out
    rc, out, _ = lastwb("lastdb", "select", "--shoe-type", "dress_oxford", "--foot-length", 248,
                        "--ball-girth", 240, "--ball-width", 95, "--json")
    doc = json.loads(out)
    assert rc == 0 and doc["metadata"]["shoe_type"] == "dress_oxford" and doc["metadata"]["size"] == 250
    assert os.path.exists(doc["file"]) and len(doc["reasons"]) == 3 and doc["candidates"][0]["score"] >= 0


@pytest.mark.parametrize("args, message", [
    (("select", "--shoe-type", "running", "--foot-length", 340, "--ball-girth", 250),
     "lastwb: error: foot length: 340.0 mm is outside the running database's 220-300 mm"),
    (("select", "--shoe-type", "sneaker", "--foot-length", 265, "--ball-girth", 250),
     "lastwb: error: shoe type: unknown shoe type 'sneaker'"),
    (("build", "--lengths", "250,big"), "lastwb: error: --lengths"),
    (("build", "--spacing", "0.1"), "lastwb: error: --spacing"),
    (("list", "--db", "/nonexistent/db"), "lastwb: error: /nonexistent/db: no such last database folder"),
])
def test_bad_input_is_one_line_and_exit_2(lastwb, args, message):
    rc, out, err = lastwb("lastdb", *args)
    assert rc == 2 and out == ""
    assert err.startswith(message) and err.count("\n") == 1


def test_build_a_small_database(lastwb, tmp_path):
    rc, out, err = lastwb("lastdb", "build", "--out", tmp_path, "--shoe-type", "work_boot",
                          "--lengths", 250, "--widths", "M", "--jobs", 1)
    assert rc == 0, err
    assert "work_boot: 1 lasts" in out and (tmp_path / "work_boot" / "250M.json").exists()
    rc, out, _ = lastwb("lastdb", "list", "--db", tmp_path)
    assert rc == 0 and out.startswith("work_boot: 1 lasts, sizes 250-250 mm, widths M")
    rc, out, _ = lastwb("lastdb", "select", "--shoe-type", "work_boot", "--foot-length", 251,
                        "--ball-girth", 250, "--db", tmp_path)
    assert rc == 0 and "work_boot 250M" in out
