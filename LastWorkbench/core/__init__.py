"""Pure numpy/scipy core of LastWorkbench: no FreeCAD import anywhere below here."""
