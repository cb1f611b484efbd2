"""Task panel of Last_Scan: the scanner's port and cameras, or a mesh to simulate with;
OK scans with a progress bar, Cancel stops the scan (the document keeps no partial cloud)."""
import os

import FreeCAD
from LastWorkbench.gui.qt import QtCore, QtGui

from LastWorkbench import RESOURCES
from LastWorkbench.core.errors import LastWBError
from LastWorkbench.gui.command_scan import DEFAULT_CONFIG, after_scan, run_scan_into
from LastWorkbench.gui.commands import PREFS, icon, report_error, scan_file_filter
from LastWorkbench.gui.qt import buttons, enum

SAMPLE = os.path.join(RESOURCES, "samples", "foot_right.stl")


def scanner_cfg(path):
    """The scanner config at path, or None when it cannot be read."""
    from LastWorkbench.gui.command_scan import scanner_config
    try:
        return scanner_config(path)
    except (LastWBError, OSError, KeyError, TypeError, ValueError):
        return None


def camera_hint(cfg):
    """(placeholder, tooltip) of the Cameras field: the config's cameras (8 in the default,
    two per unit)."""
    if cfg is None:
        return ("from the scanner config",
                "Cameras, comma separated in the scanner config's order: OpenCV indices or "
                "stream URLs; empty takes the config's")
    from LastWorkbench.core.scanning.config import camera_summary
    srcs = ",".join(str(c["source"]) for c in cfg["cameras"])
    return (f"from the scanner config: {srcs}",
            f"The scanner's {camera_summary(cfg)}. Comma separated, one per camera in that "
            f"order (unit 0 first): OpenCV indices or stream URLs; empty takes the config's")


def serial_ports():
    """The serial ports pyserial sees (the scanner's turntable/laser controller)."""
    try:
        from serial.tools import list_ports
        return [p.device for p in list_ports.comports()]
    except Exception:       # pyserial missing or no permission to list
        return []


class TaskScan:
    def __init__(self, doc):
        self.doc = doc
        self.running = False
        self.cancel_asked = False
        self.points = None
        params = FreeCAD.ParamGet(PREFS)
        self.form = QtGui.QWidget()
        self.form.setWindowTitle("Scan foot")
        self.form.setWindowIcon(QtGui.QIcon(icon("Last_Scan")))
        layout = QtGui.QFormLayout(self.form)

        self.config = QtGui.QLineEdit(params.GetString("ScannerConfig", DEFAULT_CONFIG))
        self.config.setToolTip("The scanner's configuration: cameras, calibration, laser, plate "
                               "(resources/scanners/*.json)")
        layout.addRow("Scanner:", self.config)

        self.port = QtGui.QComboBox()
        self.port.setEditable(True)
        self.port.addItems(serial_ports() or ["/dev/ttyUSB0"])
        self.port.setToolTip("Serial port of the stage's controller (grbl), which also "
                             "switches the lasers")
        layout.addRow("Port:", self.port)

        self.cameras = QtGui.QLineEdit(params.GetString("ScannerCameras", ""))
        layout.addRow("Cameras:", self.cameras)
        self.config.editingFinished.connect(self._camera_hint)
        self._camera_hint()

        self.calibration = QtGui.QLineEdit(params.GetString("ScannerCalibration", ""))
        self.calibration.setPlaceholderText("lastwb calibrate writes it")
        self.calibration.setToolTip("The calibration file of the real scanner (the simulator "
                                    "calibrates itself)")
        layout.addRow("Calibration:", self.calibration)

        self.spacing = QtGui.QDoubleSpinBox()
        self.spacing.setRange(0.1, 20.0)        # what the scanner config accepts
        self.spacing.setDecimals(1)
        self.spacing.setSuffix(" mm")
        self.spacing.setValue(params.GetFloat("ScannerSpacing", 2.0))
        self.spacing.setToolTip("Stage step between laser sections along the foot: 2 mm follows "
                                "the toes; 10 mm is a quick look")
        layout.addRow("Section spacing:", self.spacing)

        self.simulate = QtGui.QCheckBox("Simulate with a mesh (no scanner)")
        self.simulate.setChecked(params.GetBool("ScannerSimulate", True))
        self.simulate.setToolTip("Render the laser line over a mesh of a foot instead of "
                                 "reading the cameras: for trying the workbench out")
        layout.addRow(self.simulate)
        self.mesh = QtGui.QLineEdit(params.GetString("ScannerMesh", SAMPLE))
        self.mesh.setToolTip("The foot mesh the simulation scans")
        browse = QtGui.QPushButton("...")
        browse.clicked.connect(self._browse)
        row = QtGui.QHBoxLayout()
        row.addWidget(self.mesh)
        row.addWidget(browse)
        layout.addRow("Mesh:", row)

        self.progress = QtGui.QProgressBar()
        self.progress.setRange(0, 100)
        self.progress.setValue(0)
        layout.addRow("Progress:", self.progress)
        self.status = QtGui.QLabel("OK starts the scan; Cancel stops it.")
        self.status.setWordWrap(True)
        self.status.setAlignment(enum(QtCore.Qt, "AlignmentFlag", "AlignLeft"))
        layout.addRow(self.status)
        self.simulate.toggled.connect(self._mode)
        self._mode()

    def _camera_hint(self, *args):
        """The Cameras field follows the config's cameras (their count and order)."""
        self.scanner = scanner_cfg(self.config.text())
        hint, tip = camera_hint(self.scanner)
        self.cameras.setPlaceholderText(hint)
        self.cameras.setToolTip(tip)

    def camera_problem(self):
        """Why the cameras typed do not fit the config (None when they do, or none typed)."""
        v = self.values()
        if v["cameras"] is None or self.scanner is None:
            return None
        from LastWorkbench.core.scanning.config import check_camera_sources
        try:
            check_camera_sources(self.scanner, v["cameras"], "Cameras")
        except LastWBError as exc:
            return str(exc)
        return None

    def _mode(self, *args):
        sim = self.simulate.isChecked()
        self.mesh.setEnabled(sim)
        for w in (self.port, self.cameras, self.calibration):
            w.setEnabled(not sim)

    def _browse(self):
        path, _ = QtGui.QFileDialog.getOpenFileName(self.form, "Foot mesh to scan", self.mesh.text(),
                                                    scan_file_filter())
        if path:
            self.mesh.setText(path)

    def values(self):
        sim = self.simulate.isChecked()
        cams = [c.strip() for c in self.cameras.text().split(",") if c.strip()]
        cams = [int(c) if c.isdigit() else c for c in cams]
        return {"config": self.config.text(), "source": "simulate" if sim else self.port.currentText(),
                "mesh_path": self.mesh.text() if sim else None, "spacing": self.spacing.value(),
                "cameras": None if sim or not cams else cams,
                "calibration": None if sim else (self.calibration.text().strip() or None)}

    def on_progress(self, *args):
        """Whatever run_scan reports: (fraction), (done, total) or (done, total, message)."""
        done, total, message = (list(args) + [None, None, None])[:3]
        try:
            if total:
                value = 100.0 * float(done) / float(total)
            else:
                value = float(done) * (100.0 if float(done) <= 1.0 else 1.0)
            self.progress.setValue(int(max(0.0, min(100.0, value))))
        except (TypeError, ValueError):
            pass
        if message:
            self.status.setText(str(message))
        QtGui.QApplication.processEvents()      # the Cancel button is clicked in here
        return self.cancel_asked

    def is_cancelled(self):
        QtGui.QApplication.processEvents()
        return self.cancel_asked

    # FreeCAD's task view closes the panel when accept()/reject() return True; closing it
    # from inside them as well would delete it under the task view after a Cancel clicked
    # during the run (a nested reject), which crashes FreeCAD 0.20.
    def getStandardButtons(self):
        return buttons("Ok", "Cancel")

    def accept(self):
        if self.running:
            return False
        self._camera_hint()
        problem = self.camera_problem()
        if problem:
            report_error(problem, "Scan")
            self.status.setText(problem)
            return False
        v = self.values()
        params = FreeCAD.ParamGet(PREFS)
        params.SetString("ScannerConfig", v["config"])
        params.SetBool("ScannerSimulate", v["source"] == "simulate")
        params.SetString("ScannerCameras", self.cameras.text())
        params.SetString("ScannerCalibration", self.calibration.text())
        params.SetFloat("ScannerSpacing", v["spacing"])
        if v["mesh_path"]:
            params.SetString("ScannerMesh", v["mesh_path"])
        self.running, self.cancel_asked = True, False
        self.status.setText("Scanning...")
        try:
            self.points = run_scan_into(self.doc, v["config"], source=v["source"],
                                        mesh_path=v["mesh_path"], progress=self.on_progress,
                                        cancel=self.is_cancelled, spacing=v["spacing"],
                                        cameras=v["cameras"], calibration=v["calibration"])
        except LastWBError as exc:
            self.running = False
            if self.cancel_asked or "cancel" in str(exc).lower():
                FreeCAD.Console.PrintMessage("Last: scan cancelled; the document is unchanged\n")
                return True
            report_error(exc, "Scan")
            self.status.setText(str(exc))
            return False
        self.running = False
        after_scan(self.points)
        return True

    def reject(self):
        if self.running:
            self.cancel_asked = True
            self.status.setText("Cancelling...")
            return False
        return True
