"""FreeCAD layer: document objects and conversions between the core and Part/Mesh/Points.

Importable from freecadcmd and from a plain Python after LastWorkbench.freecad_env;
nothing here needs the GUI (view providers are attached only when FreeCAD.GuiUp).
"""
