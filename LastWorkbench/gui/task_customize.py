"""Task panel of Last_Customize: shoe type, standard last, allowance overrides; OK runs
Customize with a progress bar, and Cancel (the panel's, or Esc on FreeCAD's status-bar
bar) stops it between stages, leaving the document as it was.

The work is command_pipeline.run_customize, which tests call without this panel.
"""
import FreeCAD
from LastWorkbench.gui.qt import QtCore, QtGui

from LastWorkbench.core.errors import LastWBError
from LastWorkbench.gui.commands import PREFS, icon, report_error
from LastWorkbench.gui.qt import buttons, enum

# the overrides offered here (any rule can be set in the CustomLast's Allowances later)
ALLOWANCES = (
    ("toe_allowance", "Toe allowance", 0.0, 40.0,
     "Room in front of the longest toe: the last-bottom length is the foot length plus this "
     "(minus the heel allowance)."),
    ("girth_allowance.ball", "Ball girth allowance", -15.0, 15.0,
     "Ball (joint) girth of the last minus the foot's: negative for a snug running or dress "
     "shoe, positive for a roomy boot."),
    ("girth_allowance.instep", "Instep girth allowance", -15.0, 15.0,
     "Instep girth of the last minus the foot's."),
)


def shoe_type_defaults(name):
    """{rule: mm} of a shoe type for the overrides offered here."""
    from LastWorkbench.core.allowances import load_shoe_type
    try:
        st = load_shoe_type(name)
    except LastWBError:
        return {}
    return {"toe_allowance": float(st.toe_allowance),
            "girth_allowance.ball": float(st.girth_allowance.get("ball", 0.0)),
            "girth_allowance.instep": float(st.girth_allowance.get("instep", 0.0))}


class TaskCustomize:
    def __init__(self, doc, scan):
        from LastWorkbench.document.standard_last_feature import shoe_types
        self.doc, self.scan = doc, scan
        self.running = False
        self.cancel_asked = False
        self.custom = None
        self.form = QtGui.QWidget()
        self.form.setWindowTitle("Customize last")
        self.form.setWindowIcon(QtGui.QIcon(icon("Last_Customize")))
        layout = QtGui.QFormLayout(self.form)
        layout.addRow("Foot:", QtGui.QLabel(f"<b>{scan.Label}</b>"))

        self.shoe_type = QtGui.QComboBox()
        self.shoe_type.addItems(shoe_types())
        default = FreeCAD.ParamGet(PREFS).GetString("DefaultShoeType", "running")
        if default in shoe_types():
            self.shoe_type.setCurrentIndex(shoe_types().index(default))
        self.shoe_type.setToolTip("The kind of shoe: its allowances, its style (toe shape, heel "
                                  "height, toe spring) and its series of standard lasts.")
        layout.addRow("Shoe type:", self.shoe_type)

        self.last = QtGui.QComboBox()
        self.last.setToolTip("The standard last to start from: auto picks it by foot length "
                             "with the toe allowance and by ball girth; or choose a size and "
                             "width (e.g. 265M) of the series.")
        layout.addRow("Standard last:", self.last)

        self.spins = {}
        for key, label, low, high, tip in ALLOWANCES:
            box = QtGui.QDoubleSpinBox()
            box.setRange(low, high)
            box.setDecimals(1)
            box.setSingleStep(0.5)
            box.setSuffix(" mm")
            box.setToolTip(tip)
            self.spins[key] = box
            layout.addRow(label + ":", box)

        self.progress = QtGui.QProgressBar()
        self.progress.setRange(0, 8)
        self.progress.setValue(0)
        self.progress.setToolTip("Fit, segment and measure the foot, the standard last, 4.1 "
                                 "scaling and 4.2 room, 4.3 skinning, clearance")
        layout.addRow("Progress:", self.progress)
        self.status = QtGui.QLabel("OK starts; Cancel stops between stages (about 20 s in all).")
        self.status.setWordWrap(True)
        self.status.setAlignment(enum(QtCore.Qt, "AlignmentFlag", "AlignLeft"))
        layout.addRow(self.status)

        self.shoe_type.currentIndexChanged.connect(self._shoe_type_changed)
        self._shoe_type_changed()

    def _shoe_type_changed(self, *args):
        from LastWorkbench.document.standard_last_feature import last_names
        name = self.shoe_type.currentText()
        self.last.clear()
        self.last.addItems(last_names(name))
        for key, value in shoe_type_defaults(name).items():
            self.spins[key].setValue(value)

    def values(self):
        """(shoe type, last name, {rule: mm} that differ from the shoe type's defaults)."""
        shoe = self.shoe_type.currentText()
        defaults = shoe_type_defaults(shoe)
        changed = {k: round(box.value(), 3) for k, box in self.spins.items()
                   if abs(box.value() - defaults.get(k, box.value())) > 1e-6}
        return shoe, self.last.currentText() or "auto", changed

    # ---------------------------------------------------------------- progress and cancel

    def on_progress(self, done, total, stage):
        self.progress.setMaximum(max(int(total), 1))
        self.progress.setValue(min(int(done), int(total)))
        if stage and stage != "start":
            self.status.setText(f"Done: {stage.replace('_', ' ')}")
        QtGui.QApplication.processEvents()      # the Cancel button is clicked in here
        return self.cancel_asked

    # ---------------------------------------------------------------- task dialog API

    # FreeCAD's task view closes the panel when accept()/reject() return True; closing it
    # from inside them as well would delete it under the task view after a Cancel clicked
    # during the run (a nested reject), which crashes FreeCAD 0.20.
    def getStandardButtons(self):
        return buttons("Ok", "Cancel")

    def accept(self):
        if self.running:
            return False
        from LastWorkbench.gui.command_pipeline import run_customize
        shoe, last, allowances = self.values()
        self.running, self.cancel_asked = True, False
        self.status.setText("Customizing...")
        QtGui.QApplication.setOverrideCursor(enum(QtCore.Qt, "CursorShape", "WaitCursor"))
        try:
            self.custom = run_customize(self.doc, self.scan, shoe, last, allowances,
                                        progress=self.on_progress)
        except LastWBError as exc:
            QtGui.QApplication.restoreOverrideCursor()
            self.running = False
            if "cancelled" in str(exc):
                FreeCAD.Console.PrintMessage("Last: Customize cancelled; the document is unchanged\n")
                return True
            report_error(exc, "Customize")
            self.status.setText(str(exc))
            return False        # keep the panel open: change a value and try again
        QtGui.QApplication.restoreOverrideCursor()
        self.running = False
        FreeCAD.Console.PrintMessage(
            f"Last: {self.custom.Label} from {self.custom.Base.ChosenLast}; smallest room "
            f"{self.custom.MinClearance:.1f} mm\n")
        return True

    def reject(self):
        if self.running:        # clicked during the run (processed in on_progress)
            self.cancel_asked = True
            self.status.setText("Cancelling after this stage...")
            return False
        return True

