"""The workbench's page in Edit > Preferences: default shoe type, fit tolerances, the
clearance colours, the milling machine, and the folders.

A Python page (FreeCADGui.addPreferencePage(class, group), accepted since 0.17 and by
1.x): the shoe types and machines come from resources/, which a static .ui file cannot
list.  Values live in User parameter:BaseApp/Preferences/Mod/LastWorkbench.
"""
import glob
import os

import FreeCAD
from LastWorkbench.gui.qt import QtGui

from LastWorkbench import RESOURCES
from LastWorkbench.gui.commands import PREFS

GROUP = "Last"
# (key, label, kind, default, extra, tooltip); kind: shoe, float, machine, folder
FIELDS = (
    ("DefaultShoeType", "Default shoe type", "shoe", "running", None,
     "The shoe type Customize starts with"),
    ("FitTolerance", "Section fit tolerance", "float", 0.05, (0.001, 5.0, 3, " mm"),
     "How far a fitted girth ring may stray from the scan"),
    ("FitSpacing", "Section spacing", "float", 2.0, (0.2, 50.0, 2, " mm"),
     "Distance between cross-sections from heel to toe"),
    ("ClearanceHigh", "Loose above", "float", 10.0, (1.0, 50.0, 1, " mm"),
     "Room shown blue on the clearance map"),
    ("ClearanceLow", "Squeeze below", "float", 3.0, (0.5, 20.0, 1, " mm"),
     "Negative room shown deepest red on the clearance map"),
    ("Machine", "Last mill", "machine", "", None,
     "The milling machine's post-processor and limits (resources/machines/*.json)"),
    ("ToolDiameter", "Ball-end cutter", "float", 6.0, (0.5, 50.0, 1, " mm"),
     "Diameter of the ball-end cutter that finishes the last"),
    ("ToolpathScallop", "Scallop height", "float", 0.02, (0.001, 2.0, 3, " mm"),
     "Largest ridge left between passes: the stepover follows from it and the cutter"),
    ("ScanDir", "Scan folder", "folder", "", None, "Where Import and Scan look first"),
    ("OutputDir", "Output folder", "folder", "", None, "Where STEP, G-code and reports go"),
    ("LastDatabase", "Last database", "folder", "", None,
     "Your own standard last database (empty: the bundled resources/lastdb)"),
)


def machines():
    found = sorted(os.path.splitext(os.path.basename(p))[0]
                   for p in glob.glob(os.path.join(RESOURCES, "machines", "*.json")))
    return found or ["(none installed)"]


class PreferencesPage:
    def __init__(self, parent=None):
        from LastWorkbench.document.standard_last_feature import shoe_types
        self.form = QtGui.QWidget(parent)
        self.form.setWindowTitle("Last")
        layout = QtGui.QFormLayout(self.form)
        self.widgets = {}
        for key, label, kind, default, extra, tip in FIELDS:
            if kind in ("shoe", "machine"):
                w = QtGui.QComboBox()
                w.addItems(shoe_types() if kind == "shoe" else machines())
            elif kind == "float":
                w = QtGui.QDoubleSpinBox()
                low, high, decimals, suffix = extra
                w.setRange(low, high)
                w.setDecimals(decimals)
                w.setSuffix(suffix)
            else:
                w = QtGui.QLineEdit()
                w.setPlaceholderText("(default)")
            w.setToolTip(tip)
            self.widgets[key] = (kind, default, w)
            layout.addRow(label + ":", w)

    def loadSettings(self):
        params = FreeCAD.ParamGet(PREFS)
        for key, (kind, default, w) in self.widgets.items():
            if kind == "float":
                w.setValue(params.GetFloat(key, float(default)))
            elif kind in ("shoe", "machine"):
                i = w.findText(params.GetString(key, str(default)))
                w.setCurrentIndex(max(i, 0))
            else:
                w.setText(params.GetString(key, str(default)))

    def saveSettings(self):
        params = FreeCAD.ParamGet(PREFS)
        for key, (kind, default, w) in self.widgets.items():
            if kind == "float":
                params.SetFloat(key, float(w.value()))
            elif kind in ("shoe", "machine"):
                params.SetString(key, w.currentText())
            else:
                params.SetString(key, w.text().strip())


def register():
    import FreeCADGui
    from LastWorkbench import ICONS
    FreeCADGui.addIconPath(ICONS)      # the group's icon: preferences-last.svg
    FreeCADGui.addPreferencePage(PreferencesPage, GROUP)
