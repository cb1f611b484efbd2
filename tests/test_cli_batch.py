"""`lastwb batch` as a user runs it: a local cluster and a real Dask scheduler on loopback,
one bad scan among good ones, resume, the summary CSV."""
import csv
import json
import os
import shutil
import socket
import subprocess
import sys
import time

import pytest

from .conftest import ROOT, SAMPLES

LASTWB = os.path.join(ROOT, "bin", "lastwb")
SAMPLE = os.path.join(SAMPLES, "foot_right.stl")
OUTPUTS = ("report.json", "report.png", "last.step", "last.FCStd")


def run(*args, timeout=400, env=None):
    return subprocess.run([LASTWB, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env)


def summary(out):
    with open(out / "summary.csv", newline="") as fh:
        return {r["file"]: r for r in csv.DictReader(fh)}


def scans_dir(tmp_path, good=1):
    d = tmp_path / "scans"
    d.mkdir()
    for i in range(good):
        shutil.copy(SAMPLE, d / f"foot{i + 1}.stl")
    with open(SAMPLE, "rb") as src:
        (d / "broken.stl").write_bytes(src.read(5000))   # truncated binary STL
    (d / "notes.md").write_text("not a scan: ignored\n")
    return d


@pytest.fixture(scope="module")
def measured():
    """The sample's own measurements by `lastwb measure`, to check the summary against."""
    proc = run("measure", SAMPLE, "--json")
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)["values"]


def check_good_row(row, out, measured):
    assert row["status"] == "ok", row
    assert row["error"] == ""
    job = out / os.path.splitext(row["file"])[0]
    assert all((job / f).stat().st_size > 0 for f in OUTPUTS)
    rep = json.loads((job / "report.json").read_text())
    assert rep["foot"]["foot_length"] == pytest.approx(float(row["foot_length"]))
    # the batch ran the same code as `lastwb measure` / `customize` on the same file
    assert float(row["foot_length"]) == pytest.approx(measured["foot_length"], abs=0.05)
    assert float(row["foot_ball_girth"]) == pytest.approx(measured["ball_girth"], abs=0.05)
    assert float(row["last_bottom_length"]) == pytest.approx(rep["last"]["last_bottom_length"])
    assert row["solid_valid"] == "True"
    stages = [float(row[f"time_{s}_s"]) for s in ("fit", "segment_measure", "scale_modify")]
    assert all(t > 0 for t in stages) and sum(stages) < float(row["time_customize_s"])


def test_local_cluster_one_bad_scan_resume(tmp_path, measured):
    scans, out = scans_dir(tmp_path), tmp_path / "out"
    proc = run("batch", scans, "--shoe-type", "running", "--out", out, "--workers", 2)
    assert proc.returncode == 1, proc.stderr           # some scan failed
    assert "Traceback" not in proc.stderr
    rows = summary(out)
    assert list(rows) == ["broken.stl", "foot1.stl"]   # name order, notes.md ignored
    check_good_row(rows["foot1.stl"], out, measured)
    bad = rows["broken.stl"]
    assert bad["status"] == "error" and "truncated" in bad["error"] and "\n" not in bad["error"]
    assert not any((out / "broken").iterdir())         # nothing half-made for the bad scan
    assert "1 error, 1 ok" in proc.stdout

    # resume: the finished job is skipped (its files untouched), the bad one is tried again
    stamp = {f: (out / "foot1" / f).stat().st_mtime_ns for f in OUTPUTS}
    proc = run("batch", scans, "--shoe-type", "running", "--out", out, "--workers", 2)
    assert proc.returncode == 1
    rows2 = summary(out)
    assert rows2["foot1.stl"]["status"] == "skipped"
    assert rows2["foot1.stl"]["foot_length"] == rows["foot1.stl"]["foot_length"]
    assert rows2["broken.stl"]["status"] == "error"
    assert stamp == {f: (out / "foot1" / f).stat().st_mtime_ns for f in OUTPUTS}

    # --toolpath on finished jobs runs only `lastwb toolpath`, with the batch's settings;
    # a last it cannot read is that job's error (the customize outputs stay)
    from LastWorkbench.batch import toolpath_available
    if toolpath_available():
        with open(out / "foot1" / "last.step", "r+b") as fh:
            fh.truncate(300)
        stamp["last.step"] = (out / "foot1" / "last.step").stat().st_mtime_ns
        proc = run("batch", scans, "--shoe-type", "running", "--out", out, "--workers", 1,
                   "--toolpath", "--tool-diameter", 8, "--scallop", 0.05)
        rows3 = summary(out)
        row = rows3["foot1.stl"]
        assert row["status"] == "error" and row["error"].startswith("toolpath: "), row
        assert "last.step" in row["error"] and float(row["time_toolpath_s"]) > 0
        assert row["time_customize_s"] == "" and row["foot_length"] == rows["foot1.stl"]["foot_length"]
        assert not (out / "foot1" / "last.ngc").exists()
        assert stamp == {f: (out / "foot1" / f).stat().st_mtime_ns for f in OUTPUTS}



def test_only_a_complete_report_marks_a_job_done(tmp_path):
    """A half-written or foreign report.json does not count as finished (the job reruns)."""
    from LastWorkbench.batch import read_report
    job = tmp_path / "job"
    job.mkdir()
    assert read_report(job) is None
    (job / "report.json").write_text('{"format": "lastworkbench-customize-report", "shoe_type"')
    assert read_report(job) is None
    (job / "report.json").write_text('{"format": "something-else"}')
    assert read_report(job) is None
    (job / "report.json").write_text(json.dumps({"format": "lastworkbench-customize-report",
                                                 "shoe_type": {"name": "running"}}))
    assert read_report(job, "running") is not None
    assert read_report(job, "work_boot") is None       # another shoe type: not this job's


def test_a_crash_or_hang_is_one_job_status(tmp_path):
    """What isolates the jobs: a segfault is 'crashed', a hang is killed with what it
    started ('timeout'), a traceback is 'failed' with its last line; the caller goes on."""
    from LastWorkbench.batch import run_process
    py = sys.executable
    status, error, _ = run_process([py, "-c", "import os, signal; os.kill(os.getpid(), signal.SIGSEGV)"],
                                   "customize", 30)
    assert (status, error) == ("crashed", "customize: killed by SIGSEGV")
    pid_file = tmp_path / "child.pid"
    hang = (f"import subprocess, sys, time; c = subprocess.Popen([sys.executable, '-c', "
            f"'import time; time.sleep(120)']); open({str(pid_file)!r}, 'w').write(str(c.pid)); "
            f"time.sleep(120)")
    t0 = time.monotonic()
    status, error, took = run_process([py, "-c", hang], "toolpath", 3)
    assert status == "timeout" and error == "toolpath: no result after 3 s (killed)"
    assert took < 20 and time.monotonic() - t0 < 20
    child = int(pid_file.read_text())
    for _ in range(50):                                  # the grandchild went too
        if not os.path.exists(f"/proc/{child}") or open(f"/proc/{child}/stat").read().split()[2] == "Z":
            break
        time.sleep(0.1)
    else:
        raise AssertionError(f"process {child} survived the timeout")
    status, error, _ = run_process([py, "-c", "raise RuntimeError('a bug')"], "customize", 30)
    assert status == "failed" and error == "customize: exit status 1: RuntimeError: a bug"
    status, error, _ = run_process([py, "-c", "import sys; print('lastwb: error: x.stl: empty', "
                                    "file=sys.stderr); sys.exit(2)"], "customize", 30)
    assert (status, error) == ("error", "x.stl: empty")


def test_toolpath_option(tmp_path):
    """--toolpath runs `lastwb toolpath` per job; without that subcommand it stops at once."""
    from LastWorkbench.batch import toolpath_available
    scans, out = scans_dir(tmp_path, good=0), tmp_path / "out"
    if toolpath_available():
        pytest.skip("lastwb toolpath is registered: the local-cluster test runs it in a batch")
    t0 = time.monotonic()
    proc = run("batch", scans, "--shoe-type", "running", "--out", out, "--toolpath", timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert proc.stderr.startswith("lastwb: error: --toolpath:") and "toolpath" in proc.stderr
    assert not out.exists() and time.monotonic() - t0 < 30


@pytest.mark.parametrize("args, fragment", [
    (["--shoe-type", "sandal"], "unknown shoe type"),
    (["--shoe-type", "running", "--toolpath", "--scallop", "4"], "--scallop"),
    (["--shoe-type", "running", "--toolpath", "--post", "haas"], "--post"),
    (["--shoe-type", "running", "--workers", "0"], "--workers"),
    (["--shoe-type", "running", "--timeout", "-1"], "--timeout"),
])
def test_bad_batch_arguments(tmp_path, args, fragment):
    scans, out = scans_dir(tmp_path, good=0), tmp_path / "out"
    proc = run("batch", scans, *args, "--out", out, timeout=60)
    assert proc.returncode == 2 and fragment in proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert not out.exists()


def test_empty_folder_and_unreachable_scheduler(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    proc = run("batch", empty, "--shoe-type", "running", "--out", tmp_path / "o", timeout=60)
    assert proc.returncode == 2 and "no scan files" in proc.stderr
    port = _free_port()
    proc = run("batch", scans_dir(tmp_path, good=0), "--shoe-type", "running", "--out",
               tmp_path / "o2", "--scheduler", f"tcp://127.0.0.1:{port}", timeout=90)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("lastwb: error: --scheduler: cannot reach")
    assert "Traceback" not in proc.stderr


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster(tmp_path):
    """`dask-scheduler` and two `dask-worker`s (1 thread each) on loopback, as on a farm."""
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, PYTHONPATH=ROOT)
    # what the dask-scheduler and dask-worker scripts run, under this interpreter
    py = [sys.executable, "-m"]
    procs = [subprocess.Popen(py + ["distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                    "--port", str(port), "--no-dashboard"],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              cwd=tmp_path)]
    try:
        _wait_port(port, 30)
        for i in range(2):
            procs.append(subprocess.Popen(
                py + ["distributed.cli.dask_worker", addr, "--nthreads", "1", "--nworkers", "1",
                            "--host", "127.0.0.1", "--no-dashboard", "--no-nanny", "--name", f"w{i}",
                            "--local-directory", str(tmp_path / f"w{i}")],
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path))
        from distributed import Client
        with Client(addr, timeout="20s") as c:
            c.wait_for_workers(2, timeout=60)
            workers = set(c.scheduler_info()["workers"])
        yield addr, workers
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs[::-1]:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def _wait_port(port, timeout):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            time.sleep(0.2)
    raise AssertionError(f"no Dask scheduler on port {port} after {timeout} s")


def test_scheduler_two_workers(tmp_path, dask_cluster, measured):
    addr, workers = dask_cluster
    scans, out = scans_dir(tmp_path), tmp_path / "out"
    (scans / "cut.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 500\n"
                                    b"property float x\nproperty float y\nproperty float z\n"
                                    b"end_header\n1 2 3\n4 5 6\n")   # truncated ascii PLY
    proc = run("batch", scans, "--shoe-type", "running", "--out", out, "--scheduler", addr)
    assert proc.returncode == 1, proc.stderr
    rows = summary(out)
    assert list(rows) == ["broken.stl", "cut.ply", "foot1.stl"]
    check_good_row(rows["foot1.stl"], out, measured)
    assert rows["broken.stl"]["status"] == rows["cut.ply"]["status"] == "error"
    assert "truncated" in rows["cut.ply"]["error"]
    used = {r["worker"] for r in rows.values()}
    assert used <= workers and len(used) == 2          # the jobs were spread over both workers


def test_the_scheduler_process_does_not_import_freecad(tmp_path):
    """The batch's own process plans and collects; FreeCAD runs only in the jobs."""
    scans, out = scans_dir(tmp_path, good=0), tmp_path / "out"
    code = ("import sys; from LastWorkbench.cli.main import main; rc = main(['batch', %r, "
            "'--shoe-type', 'running', '--out', %r, '--workers', '1']); "
            "print(rc, 'FreeCAD' in sys.modules, 'Part' in sys.modules)" % (str(scans), str(out)))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          cwd=ROOT, env=dict(os.environ, PYTHONPATH=ROOT))
    assert proc.stdout.split()[-3:] == ["1", "False", "False"], proc.stdout + proc.stderr
    assert summary(out)["broken.stl"]["status"] == "error"
