"""Cameras: OpenCV VideoCapture by index or URL, and the simulator's rendered camera.

A capture is a laser-on / laser-off frame pair per camera of a unit (its laser switched on
once for all of them); their difference cancels ambient light (stripe.laser_difference).  A camera that returns no frame raises CameraError at once
rather than handing an empty image to the stripe finder.
"""
import cv2
import numpy as np

from ..core.errors import LastWBError


class CameraError(LastWBError):
    """A camera could not be opened or returned no frame."""


class OpenCVCamera:
    """A real camera. source: device index (int or digit string) or a URL / file name."""

    def __init__(self, source, exposure=None, size=None, discard=1):
        self.name = f"camera {source}"
        src = int(source) if isinstance(source, str) and source.isdigit() else source
        self.cap = cv2.VideoCapture(src)
        if not self.cap.isOpened():
            raise CameraError(self.name, "cannot open the camera (wrong index or URL?)")
        if size:
            self.cap.set(cv2.CAP_PROP_FRAME_WIDTH, int(size[0]))
            self.cap.set(cv2.CAP_PROP_FRAME_HEIGHT, int(size[1]))
        if exposure is not None:
            self.cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 0.25)      # manual exposure (V4L2)
            self.cap.set(cv2.CAP_PROP_EXPOSURE, float(exposure))
        self.discard = int(discard)

    def grab(self):
        """One fresh frame: stale buffered frames are discarded first (the laser changed)."""
        for _ in range(self.discard):
            self.cap.grab()
        ok, frame = self.cap.read()
        if not ok or frame is None or frame.size == 0:
            raise CameraError(self.name, "returned no frame (unplugged or busy?)")
        return frame

    def close(self):
        self.cap.release()


class SimulatedCamera:
    """Camera k of the simulator: renders what it would see now.

    The carriage position and the laser states come from the virtual controller (the
    simulated physics), not from the driver, so a driver that did not wait for Idle
    would get frames taken mid-move.  fail_after: return no frame from that frame on.
    """

    def __init__(self, scene, controller, k, units, fail_after=None):
        self.scene, self.controller, self.k = scene, controller, k
        self.name = f"simulated camera {k}"
        self.units = units
        self.frames = 0
        self.fail_after = fail_after

    def grab(self):
        self.frames += 1
        if self.fail_after is not None and self.frames > self.fail_after:
            raise CameraError(self.name, "returned no frame (unplugged or busy?)")
        x = self.controller.position()
        on = [j for j, u in enumerate(self.units) if _laser_port_on(self.controller, u)]
        return self.scene.frame(self.k, x, on)

    def close(self):
        pass


def _laser_port_on(controller, unit):
    """Whether the unit's laser output is on, read from its on-command (M62 Pn or M3)."""
    cmd = unit["laser_on"].upper().replace(" ", "")
    if cmd.startswith("M62P"):
        return controller.laser_is_on(int(float(cmd[4:])))
    if cmd.startswith("M3"):
        return controller.spindle
    return False


def capture_unit(stage, cameras, unit, settle_s=0.0):
    """(laser-on, laser-off) frames of each of one unit's cameras, taken together (the
    cameras of a unit see the same sheet); the laser is off again when this returns or
    raises."""
    import time
    try:
        stage.laser(unit, True)
        if settle_s:
            time.sleep(settle_s)
        ons = [cam.grab() for cam in cameras]
    finally:
        if not stage.failed:
            stage.laser(unit, False)
    offs = [cam.grab() for cam in cameras]
    for cam, on, off in zip(cameras, ons, offs):
        if np.shape(on) != np.shape(off):
            raise CameraError(cam.name, f"frame size changed between laser on {np.shape(on)} "
                                        f"and off {np.shape(off)}")
    return list(zip(ons, offs))


def capture_pair(stage, camera, unit, settle_s=0.0):
    """(laser-on, laser-off) frames of one camera of a unit."""
    return capture_unit(stage, [camera], unit, settle_s)[0]
