# LastWorkbench: runs at FreeCAD start-up, console and GUI alike (exec'd: no __file__).
# Kept thin: the code lives in the LastWorkbench package next to this file.
import FreeCAD

FreeCAD.addImportType("Foot or last scan (*.xyz *.csv)", "LastWorkbench.document.scan_import")
