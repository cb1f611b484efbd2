"""A virtual Grbl controller on a pseudo-terminal: the scanner driver talks to it through a
real device path (/dev/pts/N) with serial.Serial(path), exactly as to a board on USB.

It models what the driver must cope with: the banner on open and on Ctrl-X, `ok` when a
line is queued (not when the move ends), motion that takes time (status Run, then Idle),
homing, the alarm lock, `error:N` for bad lines, the realtime `?`, `!`, `~` and Ctrl-X,
the laser outputs (M3/M5 spindle, M62/M63 digital outputs), and faults injected on
purpose: no reply, garbled replies, an ALARM mid-scan, the port vanishing.  It records the
laser state so tests can check the laser was switched off.  Grbl itself kills the spindle
and outputs on a reset or an alarm; the model does the same.
"""
import os
import re
import select
import threading
import time
import tty

BANNER = "Grbl {version} ['$' for help]"
_WORD = re.compile(r"([A-Z])([-+]?\d*\.?\d+)")


class VirtualGrbl:
    """Start with start() (or as a context manager); self.path is the serial device."""

    def __init__(self, version="1.1h", move_time_s=0.005, home_time_s=0.01, faults=None,
                 travel_mm=300.0, homing_required=True):
        self.version = version
        self.move_time_s = float(move_time_s)
        self.home_time_s = float(home_time_s)
        self.faults = dict(faults or {})
        self.travel = float(travel_mm)
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self.lock = threading.RLock()
        self.state = "Alarm" if homing_required else "Idle"
        self.homed = False
        self.x = 0.0
        self.motion = None                  # (start, target, t0, duration)
        self.queue = []
        self.outputs = {}                   # M62/M63 port -> bool
        self.spindle = False                # M3/M5
        self.laser_log = []                 # (time, what, on)
        self.lines = []                     # every line received
        self.moves = 0
        self.vanished = False
        self._stop = threading.Event()
        self._thread = None
        self._buf = b""
        self._mute = False
        self._garble = False

    # -------------------------------------------------------------- public, for tests/sim
    def start(self):
        self._thread = threading.Thread(target=self._run, name="virtual-grbl", daemon=True)
        self._thread.start()
        return self

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    def close(self):
        self._stop.set()
        if self._thread:
            self._thread.join(2.0)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self.master = self.slave = -1

    def position(self):
        """Where the carriage physically is now (mm), moving or not."""
        with self.lock:
            self._advance()
            if self.motion:
                a, b, t0, dur = self.motion
                f = min(1.0, (time.monotonic() - t0) / dur) if dur > 0 else 1.0
                return a + (b - a) * f
            return self.x

    def laser_is_on(self, port):
        with self.lock:
            return bool(self.outputs.get(int(port), False))

    def any_laser_on(self):
        with self.lock:
            return self.spindle or any(self.outputs.values())

    def vanish(self):
        """The USB cable is pulled: the device disappears under the driver."""
        with self.lock:
            self.vanished = True
            self._all_off("port vanished")      # a USB-powered board loses power
            for fd in (self.master, self.slave):
                try:
                    os.close(fd)
                except OSError:
                    pass
            self.master = self.slave = -1
        self._stop.set()

    # -------------------------------------------------------------- the controller loop
    def _run(self):
        while not self._stop.is_set():
            try:
                r, _, _ = select.select([self.master], [], [], 0.005)
            except (OSError, ValueError):
                return
            with self.lock:
                self._advance()
            if not r:
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            if not data:
                continue
            self._feed(data)

    def _send(self, text):
        if self._mute or self.master < 0:
            return
        raw = (text + "\r\n").encode("ascii")
        if self._garble:
            raw = bytes((b ^ 0xA5) for b in raw[:-2]) + b"\r\n"
        try:
            os.write(self.master, raw)
        except OSError:
            pass

    def _feed(self, data):
        for ch in data:
            b = bytes([ch])
            if b == b"?":
                self._realtime_status()
            elif b == b"!":
                with self.lock:
                    if self.state in ("Run", "Jog"):
                        self._hold()
            elif b == b"~":
                with self.lock:
                    if self.state == "Hold":
                        self._resume()
            elif b == b"\x18":
                self._reset()
            elif b in (b"\n", b"\r"):
                line, self._buf = self._buf.decode("ascii", "replace").strip(), b""
                if line:
                    self._line(line)
            else:
                self._buf += b

    def _realtime_status(self):
        if self._mute:
            return
        with self.lock:
            x = self.position()
            self._send(f"<{self.state}|MPos:{x:.3f},0.000,0.000|FS:0,0>")

    def _reset(self):
        with self.lock:
            moving = self.motion is not None or self.queue
            if moving:
                self.x = self.position()
            self.motion, self.queue = None, []
            self._all_off("soft reset")
            if moving:
                self.state, self.homed = "Alarm", False
                self._send("ALARM:3")
            elif self.state != "Alarm":
                self.state = "Idle"
            self._buf = b""
            self._send("")
            self._send(BANNER.format(version=self.version))
            if self.state == "Alarm":
                self._send("[MSG:'$H'|'$X' to unlock]")

    def _all_off(self, why):
        now = time.monotonic()
        for p in list(self.outputs):
            if self.outputs[p]:
                self.laser_log.append((now, f"P{p}", False, why))
            self.outputs[p] = False
        if self.spindle:
            self.laser_log.append((now, "M3", False, why))
        self.spindle = False

    def _hold(self):
        x = self.position()
        a, b, t0, dur = self.motion
        self.motion = None
        self.queue.insert(0, b)
        self.x = x
        self.state = "Hold"

    def _resume(self):
        self.state = "Idle"
        self._advance()

    def _advance(self):
        """Finish moves whose time is up and start queued ones."""
        now = time.monotonic()
        while True:
            if self.motion:
                a, b, t0, dur = self.motion
                if now - t0 < dur:
                    self.state = "Run" if self.state not in ("Alarm", "Hold") else self.state
                    return
                self.x, self.motion = b, None
                if self.state == "Run":
                    self.state = "Idle"
            if self.queue and self.state in ("Idle", "Run"):
                b = self.queue.pop(0)
                dur = self.move_time_s * (1 + abs(b - self.x) / 50.0)
                self.motion = (self.x, b, now, dur)
                self.state = "Run"
                continue
            return

    def _fault_check(self):
        f = self.faults
        n = len(self.lines)
        if "no_reply_after" in f and n > f["no_reply_after"]:
            self._mute = True
        if "garble_after" in f and n > f["garble_after"]:
            self._garble = True

    def _line(self, line):
        self.lines.append(line)
        self._fault_check()
        if self._mute:
            return
        u = line.upper().replace(" ", "")
        with self.lock:
            if u == "$H":
                self.state = "Home"
                self.motion = None
                self.queue = []
                time.sleep(self.home_time_s)
                self.x, self.homed, self.state = 0.0, True, "Idle"
                self._send("ok")
                return
            if u == "$X":
                if self.state == "Alarm":
                    self.state = "Idle"
                self._send("[MSG:Caution: Unlocked]")
                self._send("ok")
                return
            if u == "$I":
                self._send(f"[VER:{self.version}.20190825:]")
                self._send("[OPT:V,15,128]")
                self._send("ok")
                return
            if u.startswith("$"):
                self._send("ok")
                return
            if self.state == "Alarm":
                self._send("error:9")          # G-code locked out during alarm or jog state
                return
            words = _WORD.findall(u)
            if not words or "".join(a + b for a, b in words) != u:
                self._send("error:20" if words else "error:1")
                return
            g = [float(v) for k, v in words if k == "G"]
            m = [float(v) for k, v in words if k == "M"]
            vals = {k: float(v) for k, v in words if k not in "GM"}
            if any(x not in (0, 1, 90, 21, 4) for x in g) or any(x not in (3, 5, 62, 63) for x in m):
                self._send("error:20")         # unsupported or invalid g-code command
                return
            if "X" in vals:
                if not 0 <= vals["X"] <= self.travel:
                    self._send("error:15")     # travel exceeded
                    return
                self.queue.append(vals["X"])
                self.moves += 1
                self._advance()
                f = self.faults
                if f.get("alarm_after_moves") is not None and self.moves > f["alarm_after_moves"]:
                    self._send("ok")
                    self._alarm(1)
                    return
                if f.get("vanish_after_moves") is not None and self.moves > f["vanish_after_moves"]:
                    self.vanish()
                    return
            now = time.monotonic()
            for code in m:
                if code == 3:
                    self.spindle = True
                    self.laser_log.append((now, "M3", True, line))
                elif code == 5:
                    self.spindle = False
                    self.laser_log.append((now, "M3", False, line))
                elif code in (62, 63):
                    p = int(vals.get("P", 0))
                    self.outputs[p] = code == 62
                    self.laser_log.append((now, f"P{p}", code == 62, line))
            self._send("ok")

    def _alarm(self, code):
        self.x = self.position()
        self.motion, self.queue = None, []
        self.state, self.homed = "Alarm", False
        self._all_off(f"ALARM:{code}")
        self._send(f"ALARM:{code}")
