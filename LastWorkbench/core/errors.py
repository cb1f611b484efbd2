"""Errors that the CLI and the FreeCAD commands turn into one-line messages.

Every stage raises LastWBError (or a subclass) for problems the user can fix:
bad files, impossible parameters.  Anything else is a bug and keeps its traceback.
"""


class LastWBError(Exception):
    """A problem the user can act on; str() is one line: 'where: what'."""

    def __init__(self, where, problem):
        self.where = str(where)
        self.problem = " ".join(str(problem).split())
        super().__init__(f"{self.where}: {self.problem}")


class InputError(LastWBError):
    """The input file or object is unreadable, empty or implausible."""


class FitError(LastWBError):
    """A section cannot be fitted (too few points, degenerate geometry)."""
