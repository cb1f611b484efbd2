"""Task panel of Last_Fit: the fit parameters, then OK fits (or refits) the sections.

The same panel edits an existing Fit (double-click on it in the tree).  The work is
done by commands.run_fit / commands.refit, which tests call without this panel.
"""
import FreeCAD
import FreeCADGui
from LastWorkbench.gui.qt import QtCore, QtGui

from LastWorkbench.core.errors import LastWBError
from LastWorkbench.document.fit_feature import PARAMETRIZATIONS, UNITS
from LastWorkbench.gui.commands import icon, refit, report_error, run_fit
from LastWorkbench.gui.qt import as_int as _as_int, enum as _enum

DEFAULTS = {"Tolerance": 0.05, "Spacing": 2.0, "Degree": 3, "Units": "auto",
            "Parametrization": "chord"}


def _spin(value, low, high, step, decimals, suffix, tip):
    box = QtGui.QDoubleSpinBox()
    box.setRange(low, high)
    box.setDecimals(decimals)
    box.setSingleStep(step)
    box.setSuffix(suffix)
    box.setValue(value)
    box.setToolTip(tip)
    return box


class TaskFit:
    """Fit parameters for a new Fit of `source`, or for the existing `fit`."""

    def __init__(self, doc, source, fit=None):
        self.doc = doc
        self.source = source
        self.fit = fit
        values = dict(DEFAULTS)
        from LastWorkbench.gui.commands import PREFS
        params = FreeCAD.ParamGet(PREFS)
        values["Tolerance"] = params.GetFloat("FitTolerance", DEFAULTS["Tolerance"])
        values["Spacing"] = params.GetFloat("FitSpacing", DEFAULTS["Spacing"])
        if fit is not None:
            values.update(Tolerance=fit.Tolerance.Value, Spacing=fit.Spacing.Value,
                          Degree=fit.Degree, Units=fit.Units,
                          Parametrization=fit.Parametrization)

        self.form = QtGui.QWidget()
        self.form.setWindowTitle("Fit sections" if fit is None else f"Edit {fit.Label}")
        self.form.setWindowIcon(QtGui.QIcon(icon("Last_Fit")))
        layout = QtGui.QFormLayout(self.form)

        name = source.Label if source is not None else "(no scan)"
        self.scan_label = QtGui.QLabel(f"<b>{name}</b>")
        layout.addRow("Scan:", self.scan_label)

        self.tolerance = _spin(
            values["Tolerance"], 0.001, 5.0, 0.01, 3, " mm",
            "How far any girth ring may stray from the scan. 0.05 mm is well inside "
            "scanner noise; raise it for rough phone scans to get fewer poles.")
        layout.addRow("Tolerance:", self.tolerance)

        self.spacing = _spin(
            values["Spacing"], 0.2, 50.0, 0.5, 2, " mm",
            "Distance between cross-sections from heel to toe. 2 mm follows the instep "
            "and toe spring closely; 5-10 mm is enough for a quick look.")
        layout.addRow("Spacing:", self.spacing)

        self.degree = QtGui.QSpinBox()
        self.degree.setRange(2, 5)
        self.degree.setValue(int(values["Degree"]))
        self.degree.setToolTip("Degree of each NURBS ring. 3 (cubic) is what CAD and CAM "
                               "expect; higher is smoother but rings overshoot on sharp "
                               "feather edges.")
        layout.addRow("Degree:", self.degree)

        self.units = QtGui.QComboBox()
        self.units.addItems(UNITS)
        self.units.setCurrentIndex(UNITS.index(values["Units"]) if values["Units"] in UNITS else 0)
        self.units.setToolTip("Units of the scan file. 'auto' decides from the foot length "
                              "(a foot is 150-350 mm long), which is right for nearly every "
                              "scanner export.")
        layout.addRow("Scan units:", self.units)

        self.parametrization = QtGui.QComboBox()
        self.parametrization.addItems(PARAMETRIZATIONS)
        if values["Parametrization"] in PARAMETRIZATIONS:
            self.parametrization.setCurrentIndex(PARAMETRIZATIONS.index(values["Parametrization"]))
        self.parametrization.setToolTip("How points are spaced along each ring: chord length "
                                        "(default) or centripetal (steadier around a tight "
                                        "heel curve).")
        layout.addRow("Parameters:", self.parametrization)

        hint = QtGui.QLabel("Sections are cut perpendicular to the heel-to-toe axis; the rings "
                            "appear in blue over the scan.")
        hint.setWordWrap(True)
        hint.setAlignment(_enum(QtCore.Qt, "AlignmentFlag", "AlignLeft"))
        layout.addRow(hint)

    def values(self):
        return {"Tolerance": self.tolerance.value(), "Spacing": self.spacing.value(),
                "Degree": self.degree.value(), "Units": self.units.currentText(),
                "Parametrization": self.parametrization.currentText()}

    # ---------------------------------------------------------------- task dialog API

    def getStandardButtons(self):
        box = QtGui.QDialogButtonBox
        return (_as_int(_enum(box, "StandardButton", "Ok"))
                | _as_int(_enum(box, "StandardButton", "Cancel")))

    def accept(self):
        params = self.values()
        QtGui.QApplication.setOverrideCursor(_enum(QtCore.Qt, "CursorShape", "WaitCursor"))
        try:
            if self.fit is None:
                fit = run_fit(self.doc, self.source, **params)
            else:
                fit = refit(self.fit, **params)
        except LastWBError as exc:
            QtGui.QApplication.restoreOverrideCursor()
            report_error(exc, "Fit")
            return False            # keep the panel open: change a value and try again
        QtGui.QApplication.restoreOverrideCursor()
        FreeCAD.Console.PrintMessage(
            f"Last: {fit.Label}: {len(fit.SectionZ)} sections, max deviation "
            f"{fit.MaxDeviation.Value:.3f} mm\n")
        self._close()
        return True

    def reject(self):
        self._close()
        return True

    def _close(self):
        gdoc = FreeCADGui.getDocument(self.doc.Name)
        if self.fit is not None and gdoc is not None and gdoc.getInEdit() is not None:
            gdoc.resetEdit()        # unsetEdit of the view provider closes the panel
        else:
            FreeCADGui.Control.closeDialog()
