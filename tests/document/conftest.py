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


@pytest.fixture(scope="session")
def customize_memo(freecad):
    """core.customize with a memo: the sample foot's running last is customized once per
    session; a test that changes the inputs (shoe type, allowances) still gets a real run."""
    import os
    from LastWorkbench.core import customize as core_customize
    real = core_customize.customize
    memo = {}
    calls = []

    def memoized(foot_scan, shoe_type, last=None, last_db=None, overrides=None, progress=None,
                 designer=None):
        key = (os.path.splitext(getattr(foot_scan, "source", str(foot_scan)).rsplit("/", 1)[-1])[0],
               str(shoe_type),
               os.path.basename(str(last)) if last else None, str(last_db),
               tuple(sorted((overrides or {}).items())) if isinstance(overrides, dict) else overrides)
        calls.append(key)
        if key not in memo:
            memo[key] = real(foot_scan, shoe_type, last=last, last_db=last_db, overrides=overrides,
                             progress=progress, designer=designer)
        elif progress is not None:
            progress(8, 8, "memo")
        return memo[key]

    core_customize.customize = memoized
    yield {"calls": calls, "memo": memo}
    core_customize.customize = real
