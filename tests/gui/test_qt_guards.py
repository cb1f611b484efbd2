"""gui/qt.py's guards for the Qt5 and Qt6 builds of FreeCAD, with fake bindings: no
display needed.  FreeCAD's `PySide` shim over PySide2 (0.20, Qt5 builds of 1.x) or
PySide6 (Qt6 builds of 1.x: QtGui holds the widgets, __version_info__ is PySide6's);
without the shim, the real binding with QtWidgets merged into QtGui."""
import sys
import types

import pytest

qt = pytest.importorskip("LastWorkbench.gui.qt", reason="no Qt binding in this Python")


def fake(name, **attrs):
    m = types.ModuleType(name)
    m.__dict__.update(attrs)
    return m


class Widget:
    pass


class Action:
    pass


def install(monkeypatch, modules, missing=()):
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)
    for name in missing:
        monkeypatch.setitem(sys.modules, name, None)          # import -> ImportError


@pytest.mark.parametrize("version, major", [((5, 15, 8), 5), ((6, 7, 2), 6)])
def test_freecad_shim(monkeypatch, version, major):
    core = fake("PySide.QtCore", qVersion=lambda: "x")
    gui = fake("PySide.QtGui", QWidget=Widget, QAction=Action)
    install(monkeypatch, {"PySide": fake("PySide", __version_info__=version),
                          "PySide.QtCore": core, "PySide.QtGui": gui})
    got_core, got_gui, name, got_major = qt.load_bindings()
    assert (got_core, got_gui, name, got_major) == (core, gui, "PySide", major)


def test_pyside6_without_shim_merges_widgets(monkeypatch):
    gui = fake("PySide6.QtGui", QAction=Action)                  # Qt6: QAction is in QtGui
    widgets = fake("PySide6.QtWidgets", QWidget=Widget)
    install(monkeypatch, {"PySide6": fake("PySide6", __version_info__=(6, 5, 0)),
                          "PySide6.QtCore": fake("PySide6.QtCore"), "PySide6.QtGui": gui,
                          "PySide6.QtWidgets": widgets}, missing=["PySide", "PySide.QtCore"])
    core, merged, name, major = qt.load_bindings()
    assert name == "PySide6" and major == 6
    assert merged.QWidget is Widget and merged.QAction is Action


def test_pyside2_without_shim(monkeypatch):
    install(monkeypatch, {"PySide2": fake("PySide2"), "PySide2.QtCore": fake("PySide2.QtCore"),
                          "PySide2.QtGui": fake("PySide2.QtGui"),
                          "PySide2.QtWidgets": fake("PySide2.QtWidgets", QWidget=Widget)},
            missing=["PySide", "PySide.QtCore", "PySide6", "PySide6.QtCore"])
    _, gui, name, major = qt.load_bindings()
    assert (name, major) == ("PySide2", 5) and gui.QWidget is Widget


def test_no_binding_says_which_were_tried(monkeypatch):
    install(monkeypatch, {}, missing=["PySide", "PySide.QtCore", "PySide6", "PySide6.QtCore",
                                      "PySide2", "PySide2.QtCore"])
    with pytest.raises(ImportError, match="PySide: .*PySide6: .*PySide2: "):
        qt.load_bindings()


def test_enum_flag_and_exec():
    import enum

    class Scoped:                    # PySide6: QDialogButtonBox.StandardButton.Ok, enum.Flag
        class StandardButton(enum.Flag):
            Ok = 0x400
            Cancel = 0x400000

    class Flat:                      # PySide2: QDialogButtonBox.Ok, an int-like
        Ok, Cancel = 0x400, 0x400000

    assert qt.enum(Scoped, "StandardButton", "Ok") is Scoped.StandardButton.Ok
    assert qt.enum(Flat, "StandardButton", "Ok") == 0x400
    assert qt.as_int(Scoped.StandardButton.Ok | Scoped.StandardButton.Cancel) == 0x400400
    assert qt.as_int(Flat.Ok | Flat.Cancel) == 0x400400

    class Qt6Dialog:
        def exec(self):
            return "exec"

    class Qt5Dialog:
        def exec_(self):
            return "exec_"
    assert qt.run_dialog(Qt6Dialog()) == "exec" and qt.run_dialog(Qt5Dialog()) == "exec_"


def test_this_freecad_binding():
    """Here: Debian's FreeCAD 0.20 with PySide2 (the shim inside FreeCAD, PySide2 outside)."""
    assert qt.QT_MAJOR in (5, 6) and qt.BINDING in qt.BINDINGS
    assert hasattr(qt.QtGui, "QWidget") and hasattr(qt.QtGui, "QDialogButtonBox")
    assert qt.buttons("Ok", "Cancel") == 0x400400
