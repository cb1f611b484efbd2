"""Each hardware fault during a simulated scan: a clear error, the laser off, the sections
scanned so far kept and the result marked incomplete.  Small scans (a few sections)."""
import threading

import numpy as np
import pytest

from LastWorkbench.scanner.session import run_scan

from .conftest import FOOT

POS = np.arange(150.0, 160.1, 2.0)          # 6 sections across the forefoot


def scan(cfg, cal, faults=None, **kw):
    fast = dict(cfg)
    fast["serial"] = {**cfg["serial"], "read_timeout_s": 0.3, "handshake_timeout_s": 0.3,
                      "retries": 2}
    return run_scan(fast, mesh_path=FOOT, calibration=cal, faults=faults, positions=POS, **kw)


def test_clean_small_scan(cfg, sim_calibration):
    r = scan(cfg, sim_calibration)
    assert r.complete and r.error is None
    assert len(r.sections) == len(POS) and all(len(s.points) > 500 for s in r.sections)
    # both cameras of every unit (ahead of and behind its sheet) see the forefoot
    assert all(set(np.unique(s.cameras)) == set(range(len(cfg["cameras"]))) for s in r.sections)
    assert all(s.closed for s in r.sections)
    vg = r.controller
    assert not vg.any_laser_on()
    # every unit's laser was switched on once per section and off again
    on = [e for e in vg.laser_log if e[2]]
    assert len(on) == len(cfg["units"]) * len(POS)


@pytest.mark.parametrize("faults,message", [
    ({"no_reply_after": 30}, "no reply"),
    ({"garble_after": 30}, "garbled"),
    ({"alarm_after_moves": 4}, "ALARM 1: hard limit"),
    ({"vanish_after_moves": 4}, "port vanished"),
    ({"camera_no_frame_after": 7}, "simulated camera 0: returned no frame"),
])
def test_fault_keeps_sections_and_switches_laser_off(cfg, sim_calibration, faults, message):
    r = scan(cfg, sim_calibration, faults)
    assert not r.complete
    assert message in r.error
    assert any("incomplete" in n and message in n for n in r.notes)
    assert 1 <= len(r.sections) < len(POS)            # what was scanned is kept
    assert all(len(s.points) > 500 for s in r.sections)
    assert len(r.points) == sum(len(s.points) for s in r.sections)
    assert not r.controller.any_laser_on()             # the virtual board's outputs


def test_cancel_stops_with_sections_kept(cfg, sim_calibration):
    ev = threading.Event()
    done = []

    def progress(i, n, msg):
        done.append(i)
        if i >= 3:
            ev.set()
    r = scan(cfg, sim_calibration, progress=progress, cancel=ev)
    assert not r.complete and "cancelled after 3 of 6 sections" in r.error
    assert len(r.sections) == 3
    assert not r.controller.any_laser_on()
