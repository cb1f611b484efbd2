"""The Grbl driver against the virtual controller on a pseudo-terminal (a real /dev/pts path)."""
import os
import time

import numpy as np
import pytest

from LastWorkbench.core.scanning.config import load_config
from LastWorkbench.scanner.driver import AlarmError, GrblStage, ScannerError
from LastWorkbench.scanner.virtual_grbl import VirtualGrbl

CFG = load_config()
FAST = {**CFG["serial"], "read_timeout_s": 0.3, "handshake_timeout_s": 0.3, "retries": 2}


def stage_for(vg, **over):
    return GrblStage(vg.path, {**FAST, **over}, CFG["stage"], CFG["units"])


def test_pty_is_a_real_device_and_handshake_checks_version():
    with VirtualGrbl() as vg:
        assert vg.path.startswith("/dev/") and os.path.exists(vg.path)
        with stage_for(vg) as st:
            assert st.version[:2] == (1, 1)
    with VirtualGrbl(version="0.9j") as vg:
        with pytest.raises(ScannerError, match=r"Grbl 0\.9 found, 1\.1 or newer needed"):
            stage_for(vg).open()


def test_homing_then_moves_wait_for_idle():
    with VirtualGrbl(move_time_s=0.15) as vg:
        with stage_for(vg) as st:
            with pytest.raises(ScannerError, match="error 9"):      # locked until homed
                st.move_to(10.0)
            st.failed = False
            st.home()
            assert vg.homed
            t = time.monotonic()
            at = st.move_to(42.0)
            took = time.monotonic() - t
            assert took >= 0.15                    # ok came at once; Idle only at the end
            assert at == pytest.approx(42.0) and vg.position() == pytest.approx(42.0)
            assert vg.state == "Idle"


def test_error_reply_is_a_clear_error():
    with VirtualGrbl() as vg:
        with stage_for(vg) as st:
            st.home()
            with pytest.raises(ScannerError, match=r"error 15 \(jog target exceeds machine travel\)"):
                st.move_to(5000.0)


def test_laser_commands_reach_the_outputs_and_exit_turns_them_off():
    with VirtualGrbl() as vg:
        with stage_for(vg) as st:
            st.home()
            st.laser(2, True)
            assert vg.laser_is_on(2)
        assert not vg.any_laser_on()


def test_laser_off_on_exception_inside_the_block():
    with VirtualGrbl() as vg:
        with pytest.raises(RuntimeError):
            with stage_for(vg) as st:
                st.home()
                st.laser(1, True)
                raise RuntimeError("user code failed")
        assert not vg.any_laser_on()


def test_no_reply_times_out_bounded():
    with VirtualGrbl(faults={"no_reply_after": 1}) as vg:
        st = stage_for(vg)
        with st:
            st.home()                              # line 1 answered
            t = time.monotonic()
            with pytest.raises(ScannerError, match="no reply"):
                st.move_to(10.0)
            assert time.monotonic() - t < 3.0      # bounded: timeout x retries


def test_garbled_reply():
    with VirtualGrbl(faults={"garble_after": 1}) as vg:
        with stage_for(vg) as st:
            st.home()
            with pytest.raises(ScannerError, match="garbled"):
                st.move_to(10.0)


def test_garbled_handshake_is_reported():
    with VirtualGrbl(faults={"garble_after": -1}) as vg:
        vg._garble = True
        with pytest.raises(ScannerError, match="handshake failed.*garbled"):
            stage_for(vg).open()


def test_silent_port_handshake_fails_fast():
    with VirtualGrbl() as vg:
        vg._mute = True
        t = time.monotonic()
        with pytest.raises(ScannerError, match="handshake failed after 2 tries: no reply"):
            stage_for(vg).open()
        assert time.monotonic() - t < 2.0


def test_alarm_mid_move():
    with VirtualGrbl(move_time_s=0.05, faults={"alarm_after_moves": 1}) as vg:
        with pytest.raises(AlarmError, match="ALARM 1: hard limit"):
            with stage_for(vg) as st:
                st.home()
                st.move_to(10.0)
                st.laser(0, True)
                st.move_to(20.0)
        assert not vg.any_laser_on()


def test_port_vanishing():
    with VirtualGrbl(faults={"vanish_after_moves": 1}) as vg:
        with pytest.raises(ScannerError, match="port vanished"):
            with stage_for(vg) as st:
                st.home()
                st.move_to(10.0)
                st.move_to(20.0)
        assert not vg.any_laser_on()


def test_cannot_open_missing_port():
    with pytest.raises(ScannerError, match="cannot open the port"):
        GrblStage("/dev/does-not-exist-lastwb", FAST, CFG["stage"], CFG["units"]).open()
