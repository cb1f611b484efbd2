"""The scanner's linear stage: a Grbl-compatible controller over pyserial.

Grbl answers `ok` when a line is queued, not when the move ends, so every capture waits
for the status report (`?`) to say Idle (Horus never waits, and blocks forever on a
silent board).  Every read has a deadline, idempotent requests are retried a bounded
number of times, `error:N` and `ALARM:N` become one-line ScannerErrors, and on any failure,
cancel or exit the lasers are switched off and the stage stopped (feed hold, then soft
reset, which also makes Grbl drop its spindle and outputs): use the driver as a context
manager, or call safe_stop() in a finally.
"""
import re
import time

import serial

try:
    from termios import error as _TermiosError
except ImportError:                  # Windows: no termios
    class _TermiosError(Exception):
        pass

# what pyserial lets through when the device goes away under it
_IO_ERRORS = (serial.SerialException, OSError, _TermiosError)

from ..core.errors import LastWBError


class ScannerError(LastWBError):
    """The scanner hardware failed: no reply, a garbled reply, an alarm, a lost port."""


class AlarmError(ScannerError):
    pass


# A few Grbl 1.1 codes worth naming (grbl/doc/csv/error_codes_en_US.csv, alarm_codes_en_US.csv)
GRBL_ERRORS = {1: "G-code words consist of a letter and a value", 2: "numeric value format is not valid",
               3: "'$' statement is not valid", 9: "G-code locked out during alarm or jog state",
               15: "jog target exceeds machine travel", 20: "unsupported or invalid g-code command",
               22: "feed rate has not yet been set or is undefined"}
GRBL_ALARMS = {1: "hard limit triggered", 2: "soft limit: motion target exceeds machine travel",
               3: "reset while in motion", 4: "probe fail", 6: "homing fail: reset during homing",
               8: "homing fail: could not find the limit switch", 9: "homing fail: limit switch not found"}

_BANNER = re.compile(r"Grbl\s+(\d+)\.(\d+)([a-z]?)")
_STATUS = re.compile(r"^<([A-Za-z]+)(?::\d+)?[|,]MPos:([-\d.]+),([-\d.]+),([-\d.]+)")
_KNOWN = re.compile(r"^(ok|error:\d+|ALARM:\d+|<.*>|\[.*\]|Grbl .*|)$")


class GrblStage:
    """One Grbl board on a serial port (device path or a pyserial URL such as loop://)."""

    def __init__(self, port, serial_cfg, stage_cfg=None, units=(), log=None):
        self.port = str(port)
        self.cfg = dict(serial_cfg)
        self.stage_cfg = dict(stage_cfg or {})
        self.units = list(units)               # config unit dicts: laser_on / laser_off lines
        self.ser = None
        self.version = None
        self.log = log if log is not None else []
        self.lasers_on = set()
        self.failed = False

    # ------------------------------------------------------------------ low level
    def _fail(self, what, exc=None):
        self.failed = True
        raise ScannerError(self.port, what) from exc

    def open(self):
        try:
            self.ser = serial.serial_for_url(self.port, baudrate=int(self.cfg["baudrate"]),
                                             timeout=0.02, write_timeout=1.0)
        except _IO_ERRORS + (ValueError,) as exc:
            self._fail(f"cannot open the port ({exc})", exc)
        self.handshake()
        return self

    def _write(self, data):
        try:
            self.ser.write(data)
            self.ser.flush()
        except _IO_ERRORS as exc:
            self._fail("port vanished (write failed: the cable unplugged or the board "
                       "lost power?)", exc)

    def _readline(self, deadline):
        """One reply line, or None at the deadline; undecodable bytes are an error."""
        buf = b""
        while True:
            try:
                chunk = self.ser.read(1)
            except _IO_ERRORS as exc:
                self._fail("port vanished (read failed: the cable unplugged or the board "
                           "lost power?)", exc)
            if chunk:
                if chunk == b"\n":
                    try:
                        line = buf.decode("ascii").strip("\r ")
                    except UnicodeDecodeError:
                        raise _Garbled(buf) from None
                    if not _KNOWN.match(line):
                        raise _Garbled(buf)
                    self.log.append(("<", line))
                    return line
                buf += chunk
                if len(buf) > 512:
                    raise _Garbled(buf[:40])
            elif time.monotonic() > deadline:
                return None

    def handshake(self):
        """Ctrl-X resets Grbl, which answers with its banner: check the version."""
        timeout = float(self.cfg["handshake_timeout_s"])
        last = "no reply"
        for _ in range(int(self.cfg["retries"])):
            try:
                self.ser.reset_input_buffer()
            except _IO_ERRORS as exc:
                self._fail("port vanished during the handshake", exc)
            self._write(b"\x18")
            deadline = time.monotonic() + timeout
            while True:
                try:
                    line = self._readline(deadline)
                except _Garbled as g:
                    last = f"garbled reply {g.raw[:20]!r} (wrong baud rate?)"
                    time.sleep(0.05)
                    break
                if line is None:
                    break
                m = _BANNER.search(line)
                if m:
                    self.version = (int(m.group(1)), int(m.group(2)), m.group(3))
                    need = tuple(int(x) for x in str(self.cfg["min_version"]).split("."))
                    if self.version[:2] < need:
                        self._fail(f"Grbl {m.group(1)}.{m.group(2)} found, {self.cfg['min_version']} "
                                   f"or newer needed")
                    return self.version
        self._fail(f"handshake failed after {self.cfg['retries']} tries: {last} "
                   f"(is this a Grbl board at {self.cfg['baudrate']} baud?)")

    def command(self, line, timeout=None, retry=True):
        """Send one line and wait for its ok; error:/ALARM: raise.  Retries only when the
        line is idempotent (absolute moves, laser switches), as all of ours are."""
        timeout = float(self.cfg["read_timeout_s"] if timeout is None else timeout)
        tries = int(self.cfg["retries"]) if retry else 1
        last = "no reply"
        for _ in range(tries):
            self.log.append((">", line))
            self._write((line + "\n").encode("ascii"))
            deadline = time.monotonic() + timeout
            try:
                while True:
                    reply = self._readline(deadline)
                    if reply is None:
                        last = f"no reply to {line!r} within {timeout:g} s"
                        break
                    if reply == "ok":
                        return
                    self._check(reply, line)
            except _Garbled as g:
                last = f"garbled reply {g.raw[:20]!r} to {line!r}"
                self._drain()
        self._fail(f"{last} ({tries} tries)")

    def _drain(self):
        try:
            time.sleep(0.02)
            self.ser.reset_input_buffer()
        except _IO_ERRORS:
            pass

    def _check(self, reply, line):
        if reply.startswith("error:"):
            n = int(reply[6:])
            self.failed = True
            raise ScannerError(self.port, f"Grbl rejected {line!r}: error {n} "
                                          f"({GRBL_ERRORS.get(n, 'see the Grbl error table')})")
        if reply.startswith("ALARM:"):
            n = int(reply[6:])
            self.failed = True
            raise AlarmError(self.port, f"ALARM {n}: {GRBL_ALARMS.get(n, 'see the Grbl alarm table')}"
                                        f" (stage stopped; check it, then home again)")

    def status(self):
        """(state, x) from one `?` report; retried on silence or garbage."""
        timeout = float(self.cfg["read_timeout_s"])
        last = "no reply"
        for _ in range(int(self.cfg["retries"])):
            self._write(b"?")
            deadline = time.monotonic() + timeout
            try:
                while True:
                    reply = self._readline(deadline)
                    if reply is None:
                        last = f"no status reply within {timeout:g} s"
                        break
                    m = _STATUS.match(reply)
                    if m:
                        return m.group(1), float(m.group(2))
                    self._check(reply, "?")
            except _Garbled as g:
                last = f"garbled status reply {g.raw[:20]!r}"
                self._drain()
        self._fail(f"{last} ({self.cfg['retries']} tries)")

    def wait_idle(self, timeout):
        """Poll until Idle: a move has ended only then.  Alarm raises; so does the deadline."""
        deadline = time.monotonic() + float(timeout)
        while True:
            state, x = self.status()
            if state == "Idle":
                return x
            if state == "Alarm":
                self.failed = True
                raise AlarmError(self.port, "stage in Alarm state (a limit switch or a reset "
                                            "during motion); home it again")
            if time.monotonic() > deadline:
                self._fail(f"stage still '{state}' after {timeout:g} s")
            time.sleep(float(self.cfg["status_interval_s"]))

    # ------------------------------------------------------------------ stage and lasers
    def home(self):
        self.command("$H", timeout=float(self.cfg["homing_timeout_s"]), retry=False)
        return self.wait_idle(self.cfg["homing_timeout_s"])

    def move_to(self, x):
        """Absolute move along the stage axis; returns the reported position once Idle."""
        feed = float(self.stage_cfg.get("feed_mm_min", 3000))
        axis = self.stage_cfg.get("axis", "X")
        self.command(f"G90 G1 {axis}{x:.3f} F{feed:.0f}")
        at = self.wait_idle(self.cfg["move_timeout_s"])
        tol = float(self.stage_cfg.get("position_tolerance_mm", 0.01))
        if abs(at - x) > tol:
            self._fail(f"stage reports {at:.3f} mm after a move to {x:.3f} mm")
        return at

    def laser(self, unit, on):
        u = self.units[unit]
        self.command(u["laser_on"] if on else u["laser_off"])
        (self.lasers_on.add if on else self.lasers_on.discard)(unit)

    def all_lasers_off(self):
        """Every laser off, best effort (used on the way out; errors are swallowed)."""
        for i in range(len(self.units)):
            try:
                self.command(self.units[i]["laser_off"], timeout=0.5, retry=False)
                self.lasers_on.discard(i)
            except ScannerError:
                pass

    def safe_stop(self):
        """Lasers off and the stage stopped, whatever state the link is in."""
        if self.ser is None:
            return
        if not self.failed:
            self.all_lasers_off()
        for rt in (b"!", b"\x18"):                 # feed hold, then soft reset: kills outputs
            try:
                self.ser.write(rt)
                self.ser.flush()
                time.sleep(0.01)
            except _IO_ERRORS:
                break
        self.lasers_on.clear()

    def close(self):
        if self.ser is not None:
            try:
                self.ser.close()
            except _IO_ERRORS:
                pass
            self.ser = None

    def __enter__(self):
        if self.ser is None:
            self.open()
        return self

    def __exit__(self, exc_type, exc, tb):
        try:
            if exc_type is not None or self.failed:
                self.safe_stop()
            else:
                self.all_lasers_off()
        finally:
            self.close()
        return False


class _Garbled(Exception):
    def __init__(self, raw):
        super().__init__(repr(raw))
        self.raw = bytes(raw)
