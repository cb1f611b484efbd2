"""What differs between the Qt5 (PySide2) and Qt6 (PySide6) builds behind FreeCAD's
`PySide` shim, in one place: scoped enums, flags as ints, exec vs exec_."""
from PySide import QtCore, QtGui  # noqa: F401  (re-exported for the panels)


def enum(owner, group, name):
    """A Qt enum value by its scoped name (PySide6) or its old flat name (PySide2)."""
    scoped = getattr(owner, group, None)
    if scoped is not None and hasattr(scoped, name):
        return getattr(scoped, name)
    return getattr(owner, name)


def as_int(flag):
    try:
        return int(flag)
    except TypeError:       # PySide6 enum.Flag
        return flag.value


def run_dialog(dialog):
    """dialog.exec() on Qt6, exec_() on Qt5 (PySide2 has both; PySide6 dropped exec_)."""
    run = getattr(dialog, "exec", None) or getattr(dialog, "exec_")
    return run()


def buttons(*names):
    """Standard task-panel buttons as the int FreeCAD's task dialog expects."""
    box = QtGui.QDialogButtonBox
    value = 0
    for name in names:
        value |= as_int(enum(box, "StandardButton", name))
    return value


def pump():
    QtGui.QApplication.processEvents()
