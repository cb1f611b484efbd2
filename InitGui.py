# LastWorkbench GUI start-up.  FreeCAD exec()s this file: there is no __file__, and the
# names defined at the top level here are not visible inside the class body or its
# methods, so those import what they need themselves.  The code lives in the
# LastWorkbench package; the command list in LastWorkbench.gui.commands.COMMANDS.
import os

import FreeCADGui
import LastWorkbench as _lastwb_package

_lastwb_icon = os.path.join(_lastwb_package.ICONS, "LastWorkbench.svg")


class LastWorkbench(FreeCADGui.Workbench):
    MenuText = "Last"
    ToolTip = ("Custom shoe lasts from foot scans: scan or import the foot, fit its sections, "
               "customize a standard last to it, loft, check the room, export STEP and mill")
    Icon = ""           # set below, from the package's ICONS folder

    def Initialize(self):
        from LastWorkbench.gui import commands, preferences
        self.appendToolbar("Last", list(commands.COMMANDS))
        self.appendMenu("&Last", list(commands.COMMANDS))
        preferences.register()

    def Activated(self):
        return

    def Deactivated(self):
        return

    def ContextMenu(self, recipient):
        if recipient == "Tree":
            from LastWorkbench.gui import commands
            self.appendContextMenu("Last", list(commands.COMMANDS))

    def GetClassName(self):
        return "Gui::PythonWorkbench"


LastWorkbench.Icon = _lastwb_icon
FreeCADGui.addWorkbench(LastWorkbench())
