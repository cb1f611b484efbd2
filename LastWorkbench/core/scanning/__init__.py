"""Light-section scanning maths: stripe centres, triangulation, calibration, the simulator's
renderer.  Pure numpy/scipy/OpenCV: no FreeCAD and no serial port in here (Horus splits
its engine the same way), so every piece runs in tests and on the simulator unchanged."""
