"""What differs between the Qt5 (PySide2) and Qt6 (PySide6) builds of FreeCAD, in one
place: which binding, scoped enums, flags as ints, exec vs exec_.

FreeCAD ships a `PySide` shim (src/Ext/PySide): over PySide2 in 0.20 and in the Qt5
builds of 1.x, over PySide6 in the Qt6 builds (1.0 and later), its QtGui holding the
QtWidgets classes too, and `PySide.__version_info__` the real binding's.  Outside such a
shim (a FreeCAD build or a Python without it) the real binding is imported and QtGui
merged with QtWidgets the way the shim does, so the panels' `QtGui.QWidget` still works.
The panels import QtCore and QtGui from here, never from PySide directly.
"""
import importlib
import types

BINDINGS = ("PySide", "PySide6", "PySide2")     # FreeCAD's shim first


def load_bindings(names=BINDINGS):
    """(QtCore, QtGui, binding name, Qt major version) from the first binding that
    imports; raises ImportError naming all of them when none does."""
    problems = []
    for name in names:
        try:
            core = importlib.import_module(name + ".QtCore")
            gui = importlib.import_module(name + ".QtGui")
        except ImportError as exc:
            problems.append(f"{name}: {exc}")
            continue
        top = importlib.import_module(name)
        if not hasattr(gui, "QWidget"):              # a real binding: widgets apart
            try:
                widgets = importlib.import_module(name + ".QtWidgets")
            except ImportError as exc:
                problems.append(f"{name}: {exc}")
                continue
            merged = types.ModuleType(f"{name}.QtGui+QtWidgets")
            for module in (gui, widgets):
                merged.__dict__.update({k: v for k, v in vars(module).items() if not k.startswith("__")})
            gui = merged
        return core, gui, name, qt_major(top, core, name)
    raise ImportError("no Qt binding for the panels (" + "; ".join(problems) + ")")


def qt_major(top, core, name):
    """5 or 6: the binding's own version (the shim re-exports it), else Qt's."""
    info = getattr(top, "__version_info__", None)
    if info:
        return 6 if int(info[0]) >= 6 else 5
    if name.endswith("6"):
        return 6
    if name.endswith("2"):
        return 5
    version = getattr(core, "qVersion", lambda: "5")()
    return 6 if str(version).startswith("6") else 5


QtCore, QtGui, BINDING, QT_MAJOR = load_bindings()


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
