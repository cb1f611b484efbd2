"""LastWorkbench: foot scan to custom shoe last (Shi et al. 2009), as a FreeCAD workbench.

Layers (see README): core/ is numpy/scipy only; document/ holds FreeCAD document
objects and conversions to Part/Path; gui/ loads only when FreeCAD.GuiUp.
"""
import os

__version__ = "0.1.0"
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESOURCES = os.path.join(ROOT, "resources")
ICONS = os.path.join(ROOT, "icons")
