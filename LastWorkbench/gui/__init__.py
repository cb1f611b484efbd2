"""GUI layer of LastWorkbench: commands, view providers and task panels.

Imported only when FreeCAD.GuiUp (from InitGui.py and from document objects that
attach a view provider); nothing here runs in freecadcmd or the CLI.
"""
