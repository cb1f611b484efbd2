"""A fresh FreeCAD document per test, closed afterwards even if the test closed and
reopened it under the same name."""
import pytest


@pytest.fixture
def doc(freecad, request):
    d = freecad.newDocument(request.node.name[:40].replace("[", "_").replace("]", "_"))
    name = d.Name
    yield d
    if name in freecad.listDocuments():
        freecad.closeDocument(name)
