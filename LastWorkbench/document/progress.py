"""Progress and cancel for long recomputes (Customize takes seconds to tens of seconds).

FreeCAD's own progress indicator (the status-bar bar in the GUI; Esc aborts it) when the
build has one, plus listeners the GUI registers (a task panel's bar and Cancel button).
Document code stays GUI-free: it only calls Progress.step().
"""
import FreeCAD

from LastWorkbench.core.errors import LastWBError

LISTENERS = []        # callables(done, total, message) -> True to cancel


class Cancelled(LastWBError):
    pass


def listen(fn):
    """Register fn(done, total, message) (returns True to cancel); returns an unregister."""
    LISTENERS.append(fn)
    return lambda: LISTENERS.remove(fn) if fn in LISTENERS else None


class Progress:
    def __init__(self, where, label, total):
        self.where, self.label, self.total = where, label, max(int(total), 1)
        self.bar = None

    def __enter__(self):
        try:
            self.bar = FreeCAD.Base.ProgressIndicator()
            self.bar.start(self.label, self.total)
        except Exception:       # console builds without a progress indicator
            self.bar = None
        self.step(0, self.total, "start")
        return self

    def step(self, done, total=None, message=""):
        """Called by the core between stages; raises Cancelled when the user cancels."""
        if self.bar is not None and done:
            try:
                self.bar.next(True)             # True: Esc may abort
            except RuntimeError:
                self.bar = None
                raise Cancelled(self.where, "cancelled by the user")
        for fn in list(LISTENERS):
            if fn(done, total or self.total, message):
                raise Cancelled(self.where, "cancelled by the user")

    __call__ = step

    def __exit__(self, *exc):
        if self.bar is not None:
            try:
                self.bar.stop()
            except Exception:
                pass
        return False
