"""The scan as the core sees it: points in mm, optional triangles, where it came from."""
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Scan:
    points: np.ndarray                 # (N, 3) float64, mm once units are resolved
    faces: np.ndarray = None           # (M, 3) int64 vertex indices, None for a point cloud
    source: str = "<memory>"           # file name or FreeCAD object label, for messages
    notes: list = field(default_factory=list)   # what was assumed (units, frame), for reports

    @property
    def is_mesh(self):
        return self.faces is not None and len(self.faces) > 0
