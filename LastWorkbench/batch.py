"""Batch customize: a folder of foot scans through `lastwb customize` (and `toolpath`) on Dask.

A custom-shoe service customizes hundreds of feet a day, and one bad scan must not cost
the others.  Each job runs `python -m LastWorkbench.cli customize --foot SCAN --shoe-type T
--out OUT/<stem>/` in a subprocess of a Dask worker, i.e. exactly the code a user runs,
because only a separate process turns a segfault in FreeCAD/OCCT into one 'crashed' row
(an in-process crash would kill the worker and Dask would retry the scan on the next
worker, killing it too), lets a hung job be killed at its timeout, and keeps FreeCAD's
documents and OCCT's memory from piling up over hundreds of jobs.  The price, FreeCAD's
import per job, is about 1 s of a 10-30 s job.  Dask (LocalCluster by default, or a
scheduler address) spreads the jobs over processes and machines; the scheduler process
(this module) imports neither FreeCAD nor the geometry core.

Resumable: a job whose folder holds a complete report.json (written atomically by
customize, after last.step and last.FCStd) for the same shoe type is skipped; with
--toolpath, a job that has its report but no complete toolpath (last.ngc, and last.json
written after it) only runs the toolpath.  The summary
CSV (one row per scan, in name order) is rewritten atomically as jobs finish.

On a real cluster, the workers must import the same LastWorkbench (PYTHONPATH) and see
the scan and output folders under the same paths (a shared filesystem).
"""
import csv
import json
import logging
import os
import signal
import subprocess
import sys
import time

from LastWorkbench.core.atomic import atomic_open
from LastWorkbench.core.errors import LastWBError

REPORT_FORMAT = "lastworkbench-customize-report"
SCAN_EXTENSIONS = (".stl", ".ply", ".obj", ".xyz", ".asc", ".csv", ".txt", ".pcd",   # core/scanio
                   ".fcstd")                                                        # cli/scanfile
SUMMARY = "summary.csv"
JOB_TIMEOUT_S = 900.0
STAGES = ("fit", "segment_measure", "standard_last", "scale_modify", "skin", "measure")
FOOT_KEYS = ("foot_length", "ball_girth", "ball_width", "waist_girth", "instep_girth",
             "long_heel_girth", "short_heel_girth", "heel_width", "instep_height", "toe_height")
LAST_KEYS = ("last_bottom_length", "stick_length", "ball_girth", "ball_width", "waist_girth",
             "instep_girth", "heel_width", "toe_spring", "heel_height")
COLUMNS = (["file", "status", "error", "side", "standard_last"]
           + [f"foot_{k}" if not k.startswith("foot_") else k for k in FOOT_KEYS]
           + [f"last_{k}" if not k.startswith("last_") else k for k in LAST_KEYS]
           + ["max_target_deviation", "clearance_min", "solid_valid", "volume_cm3"]
           + [f"time_{s}_s" for s in STAGES] + ["time_customize_s", "time_toolpath_s", "time_job_s",
                                                 "worker", "out_dir"])
# status values: ok (done now), skipped (done before), error (the input: exit 2, one line),
# failed (a bug: another exit status), crashed (killed by a signal), timeout, lost (the Dask
# worker died or the job could not run), not run (the batch was interrupted)
FAILED = ("error", "failed", "crashed", "timeout", "lost", "not run")


# ------------------------------------------------------------------ jobs (on the workers)

def _package_root():
    return os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _job_env():
    env = dict(os.environ)
    root = _package_root()
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    # one core per job: n workers already use the n cores; BLAS threads would oversubscribe
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    return env


def _run_cli(argv, timeout):
    """(status, error, seconds) of `python -m LastWorkbench.cli ARGV`."""
    return run_process([sys.executable, "-m", "LastWorkbench.cli", *argv], argv[0], timeout)


def run_process(cmd, stage, timeout):
    """(status, error, seconds) of a job's process, run in its own session so that a
    timeout kills it and whatever it started; a signal (a segfault in OCCT) is a
    'crashed' status, not the end of the batch."""
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, env=_job_env(), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, errors="replace",
                            start_new_session=True)
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        proc.communicate()
        return "timeout", f"{stage}: no result after {timeout:g} s (killed)", time.monotonic() - t0
    dt = time.monotonic() - t0
    rc = proc.returncode
    if rc == 0:
        return "ok", "", dt
    lines = [ln.strip() for ln in err.splitlines() if ln.strip()]
    if rc < 0:
        try:
            sig = signal.Signals(-rc).name
        except ValueError:
            sig = f"signal {-rc}"
        return "crashed", f"{stage}: killed by {sig}", dt
    errors = [ln for ln in lines if ln.startswith("lastwb: error: ")]
    if rc == 2 and errors:
        return "error", errors[-1][len("lastwb: error: "):], dt
    last = lines[-1] if lines else "no message"
    return "failed", f"{stage}: exit status {rc}: {last[:300]}", dt


def _kill_group(proc):
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        proc.kill()


def read_report(out_dir, shoe_type=None):
    """The job's report.json if it is complete (and for this shoe type), else None."""
    path = os.path.join(out_dir, "report.json")
    try:
        with open(path, encoding="utf-8") as fh:
            rep = json.load(fh)
    except (OSError, ValueError):
        return None
    if not isinstance(rep, dict) or rep.get("format") != REPORT_FORMAT:
        return None
    if shoe_type is not None and (rep.get("shoe_type") or {}).get("name") != shoe_type:
        return None
    return rep


def toolpath_done(out_dir):
    """`lastwb toolpath --out last.ngc` writes last_map.png, last.ngc, then last.json."""
    try:
        with open(os.path.join(out_dir, "last.json"), encoding="utf-8") as fh:
            json.load(fh)
    except (OSError, ValueError):
        return False
    return os.path.isfile(os.path.join(out_dir, "last.ngc"))


def run_job(job):
    """One scan: customize (unless its report is there) then, if asked, the toolpath.
    Runs on a Dask worker; returns the summary row (a dict of COLUMNS)."""
    t0 = time.monotonic()
    out = job["out_dir"]
    row = {"file": job["file"], "out_dir": out, "worker": _worker_name()}
    rep = read_report(out, job["shoe_type_name"])
    if rep is None:
        try:
            os.makedirs(out, exist_ok=True)
        except OSError as exc:
            row.update(status="error", error=f"{out}: cannot create the folder "
                                             f"({exc.strerror or exc})")
            return _finish(row, t0)
        argv = ["customize", "--foot", job["scan"], "--shoe-type", job["shoe_type"], "--out", out]
        for opt in ("last_db", "allowances", "last"):
            if job.get(opt):
                argv += [f"--{opt.replace('_', '-')}", job[opt]]
        status, error, dt = _run_cli(argv, job["timeout"])
        row["time_customize_s"] = round(dt, 2)
        if status != "ok":
            row.update(status=status, error=error)
            return _finish(row, t0)
        rep = read_report(out)
        if rep is None:
            row.update(status="failed", error="customize: exit 0 but no complete report.json")
            return _finish(row, t0)
        row["status"] = "ok"
    else:
        row["status"] = "skipped"
    row.update(report_columns(rep))
    tp = job.get("toolpath")
    if tp and not toolpath_done(out):
        argv = ["toolpath", "--last", os.path.join(out, "last.step"),
                "--tool-diameter", str(tp["tool_diameter"]), "--scallop", str(tp["scallop"]),
                "--post", tp["post"], "--out", os.path.join(out, "last.ngc"),
                "--jobs", "1"]          # the batch's workers already use the cores
        status, error, dt = _run_cli(argv, job["timeout"])
        row["time_toolpath_s"] = round(dt, 2)
        if status != "ok":
            row.update(status=status, error=error if error.startswith("toolpath") else f"toolpath: {error}")
        elif row["status"] == "skipped":
            row["status"] = "ok"         # something was done now
    return _finish(row, t0)


def _worker_name():
    """The Dask worker's address (which machine ran the job), else this host's name."""
    try:
        from distributed import get_worker
        return get_worker().address
    except (ImportError, ValueError):
        import socket
        return socket.gethostname()


def _finish(row, t0):
    row["time_job_s"] = round(time.monotonic() - t0, 2)
    return row


def report_columns(rep):
    """The summary's measurement and timing columns from a customize report.json."""
    foot, last = rep.get("foot") or {}, rep.get("last") or {}
    std = rep.get("standard_last") or {}
    cols = {"side": rep.get("side", ""),
            "standard_last": f"{std.get('size', '')}{std.get('width', '')}" or os.path.basename(
                str(std.get("source", "")))}
    for k in FOOT_KEYS:
        cols[k if k.startswith("foot_") else f"foot_{k}"] = foot.get(k)
    for k in LAST_KEYS:
        cols[k if k.startswith("last_") else f"last_{k}"] = last.get(k)
    dev = [abs(v) for v in (rep.get("deviation") or {}).values() if isinstance(v, (int, float))]
    cols["max_target_deviation"] = round(max(dev), 2) if dev else None
    cols["clearance_min"] = (rep.get("clearance") or {}).get("min")
    solid = rep.get("solid") or {}
    cols["solid_valid"] = solid.get("valid")
    if isinstance(solid.get("volume_mm3"), (int, float)):
        cols["volume_cm3"] = round(solid["volume_mm3"] / 1000.0, 1)
    for s in STAGES:
        cols[f"time_{s}_s"] = (rep.get("timings_s") or {}).get(s)
    return cols


# ------------------------------------------------------------- the batch (scheduler side)

def find_scans(scans_dir, skip=()):
    """Scan files directly in the folder, by name; (path, job folder name) pairs.  Two scans
    with the same stem (foot.stl, foot.ply) get folders named after the whole file name.
    skip: paths that are not scans (our own summary.csv when the folders are the same)."""
    if not os.path.isdir(scans_dir):
        raise LastWBError(scans_dir, "no such folder of scans" if not os.path.exists(scans_dir)
                          else "is a file; give the folder of scans")
    try:
        names = sorted(os.listdir(scans_dir))
    except OSError as exc:
        raise LastWBError(scans_dir, f"cannot list the folder ({exc.strerror or exc})")
    files = [n for n in names if os.path.splitext(n)[1].lower() in SCAN_EXTENSIONS
             and not n.startswith(".") and os.path.isfile(os.path.join(scans_dir, n))
             and os.path.abspath(os.path.join(scans_dir, n)) not in skip]
    if not files:
        raise LastWBError(scans_dir, f"no scan files ({' '.join(SCAN_EXTENSIONS)}) in the folder")
    stems = [os.path.splitext(n)[0] for n in files]
    out = []
    for n, s in zip(files, stems):
        folder = s if stems.count(s) == 1 else n.replace(".", "_")
        out.append((os.path.join(os.path.abspath(scans_dir), n), folder))
    return out


def toolpath_available():
    """Whether this build registers `lastwb toolpath` (another stage, issue 7)."""
    from LastWorkbench.cli import main
    if "LastWorkbench.cli.toolpath" not in main.SUBCOMMANDS:
        return False
    import importlib.util
    return importlib.util.find_spec("LastWorkbench.cli.toolpath") is not None


def write_summary(path, rows):
    with atomic_open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore", restval="")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})


def _client(scheduler, workers):
    """(Client, cluster or None): the given scheduler, or a LocalCluster of processes with
    one thread each (each job is a subprocess anyway; threads would only queue)."""
    from distributed import Client, LocalCluster
    if scheduler:
        _probe(scheduler)
        try:
            return Client(scheduler, timeout="15s", set_as_default=False), None
        except (OSError, TimeoutError) as exc:
            raise LastWBError("--scheduler", f"cannot reach the Dask scheduler at {scheduler} ({exc})")
        except ValueError as exc:
            raise LastWBError("--scheduler", f"{scheduler!r} is not a scheduler address ({exc})")
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None, silence_logs=logging.ERROR,
                           memory_limit=0)
    return Client(cluster, set_as_default=False), cluster


def _probe(address):
    """Fail at once on a tcp:// address nothing listens on (Client would retry for 15 s)."""
    import socket
    from urllib.parse import urlsplit
    try:
        u = urlsplit(address if "://" in address else f"tcp://{address}")
        host, port = u.hostname, u.port
    except ValueError as exc:
        raise LastWBError("--scheduler", f"{address!r} is not a scheduler address ({exc})")
    if u.scheme != "tcp" or not host or not port:
        return                      # tls://, ucx://...: Client says what is wrong
    try:
        socket.create_connection((host, port), timeout=10).close()
    except OSError as exc:
        raise LastWBError("--scheduler", f"cannot reach the Dask scheduler at {address} "
                                         f"({exc.strerror or exc})")


def run_batch(scans_dir, out_dir, shoe_type, *, scheduler=None, workers=None, toolpath=None,
              last_db=None, last=None, allowances=None, timeout=JOB_TIMEOUT_S, progress=None,
              log=None):
    """Run every scan; returns the rows (one per scan, in name order) and the summary path.

    toolpath: None, or {"tool_diameter", "scallop", "post"} for `lastwb toolpath`.
    log(row): called as each job ends (the CLI prints one line per job)."""
    if toolpath:
        _check_toolpath(toolpath)
    if timeout is not None and not timeout > 0:
        raise LastWBError("--timeout", f"{timeout} s must be positive")
    if workers is not None and workers < 1:
        raise LastWBError("--workers", f"{workers} must be at least 1")
    st_name = _check_shoe_type(shoe_type, allowances)
    scans = find_scans(scans_dir, skip={os.path.abspath(os.path.join(out_dir, SUMMARY))})
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise LastWBError(out_dir, "--out must be a folder, and this is a file")
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as exc:
        raise LastWBError(out_dir, f"cannot create the output folder ({exc.strerror or exc})")
    out_dir = os.path.abspath(out_dir)
    summary = os.path.join(out_dir, SUMMARY)
    absolute = lambda p: os.path.abspath(p) if p and os.path.exists(p) else p    # noqa: E731
    jobs, rows = [], {}
    for scan, folder in scans:
        job = {"scan": scan, "file": os.path.basename(scan), "out_dir": os.path.join(out_dir, folder),
               "shoe_type": absolute(shoe_type), "shoe_type_name": st_name, "timeout": timeout,
               "last_db": absolute(last_db), "last": absolute(last),
               "allowances": absolute(allowances), "toolpath": toolpath}
        rep = read_report(job["out_dir"], st_name)
        if rep is not None and (not toolpath or toolpath_done(job["out_dir"])):
            rows[scan] = {"file": job["file"], "status": "skipped", "out_dir": job["out_dir"],
                          **report_columns(rep)}
        else:
            rows[scan] = {"file": job["file"], "status": "not run", "out_dir": job["out_dir"]}
            jobs.append(job)
    ordered = lambda: [rows[s] for s, _ in scans]                                 # noqa: E731
    total, done = len(scans), len(scans) - len(jobs)
    for s, _ in scans:
        if rows[s]["status"] == "skipped" and log:
            log(rows[s])
    if progress:
        progress(done, total, "resumed" if done else "")
    if not jobs:
        write_summary(summary, ordered())
        return ordered(), summary
    client = cluster = None
    futures = []
    try:
        client, cluster = _client(scheduler, workers or min(len(jobs), os.cpu_count() or 1))
        from distributed import as_completed
        by_key = {}
        for job in jobs:
            fut = client.submit(run_job, job, key=f"lastwb-{os.path.basename(job['out_dir'])}-"
                                                  f"{os.urandom(4).hex()}", pure=False, retries=0)
            by_key[fut.key] = job
            futures.append(fut)
        for fut in as_completed(futures, loop=client.loop):
            job = by_key[fut.key]
            if fut.status == "finished":
                row = fut.result()
            else:
                exc = fut.exception() if fut.status == "error" else None
                row = {"file": job["file"], "out_dir": job["out_dir"], "status": "lost",
                       "error": f"the Dask job did not finish ({type(exc).__name__ if exc else fut.status}"
                                f"{': ' + ' '.join(str(exc).split())[:200] if exc and str(exc) else ''})"}
            rows[job["scan"]] = row
            done += 1
            write_summary(summary, ordered())
            if log:
                log(row)
            if progress:
                progress(done, total, f"{row['file']} {row['status']}")
    finally:
        for fut in futures:
            if not fut.done():
                fut.cancel()
        write_summary(summary, ordered())
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    return ordered(), summary


def _check_toolpath(tp):
    """Once, before any job: the subcommand is there and its settings are sane (rather than
    every job failing the same way after its customize)."""
    if not toolpath_available():
        raise LastWBError("--toolpath", "this build has no `lastwb toolpath` subcommand "
                                        "(LastWorkbench/cli/toolpath.py is not registered in "
                                        "cli/main.py SUBCOMMANDS)")
    d, h = tp["tool_diameter"], tp["scallop"]
    if not d > 0:
        raise LastWBError("--tool-diameter", f"must be > 0 mm (got {d:g})")
    if not 0 < h < d / 2:
        raise LastWBError("--scallop", f"{h:g} mm must be > 0 and below the ball radius {d / 2:g} mm")
    from LastWorkbench.core.toolpath.post import load_machine
    load_machine(tp["post"])


def _check_shoe_type(shoe_type, allowances):
    """The shoe type's name, with the overrides checked once here rather than failing
    in every job (core/allowances is plain Python: no FreeCAD, no geometry)."""
    from LastWorkbench.core.allowances import load_shoe_type
    st = load_shoe_type(shoe_type)
    if allowances:
        from LastWorkbench.core.customize import _shoe_type
        _shoe_type(st, allowances)
    return st.name
