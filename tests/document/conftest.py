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


def fit_key(fit):
    """What of a ScanFit customize reads (section z, shape points), as a digest; None for
    no fit (customize fits the foot itself, as the CLI does)."""
    if fit is None:
        return None
    import hashlib
    import numpy as np
    h = hashlib.sha1()
    for s in fit.sections:
        h.update(np.float64(s.z).tobytes())
        h.update(np.ascontiguousarray(s.shape_points, np.float64).tobytes())
    return "fit:" + h.hexdigest()


def seg_key(seg):
    if seg is None:
        return None
    return ("seg", seg.side) + tuple((n, round(float(p.z), 9)) for n, p in sorted(seg.planes.items()))


@pytest.fixture(scope="session")
def customize_memo(freecad):
    """core.customize with a memo: the sample foot's running last is customized once per
    session; a test that changes the inputs (shoe type, allowances, the linked Fit's
    sections) still gets a real run."""
    import os
    from LastWorkbench.core import customize as core_customize
    real = core_customize.customize
    memo = {}
    calls = []

    def memoized(foot_scan, shoe_type, last=None, last_db=None, overrides=None, progress=None,
                 designer=None, fit=None, segmentation=None):
        key = (os.path.splitext(getattr(foot_scan, "source", str(foot_scan)).rsplit("/", 1)[-1])[0],
               str(shoe_type),
               os.path.basename(str(last)) if last else None, str(last_db),
               tuple(sorted((overrides or {}).items())) if isinstance(overrides, dict) else overrides,
               fit_key(fit), seg_key(segmentation))
        calls.append(key)
        if key not in memo:
            memo[key] = real(foot_scan, shoe_type, last=last, last_db=last_db, overrides=overrides,
                             progress=progress, designer=designer, fit=fit, segmentation=segmentation)
        elif progress is not None:
            progress(8, 8, "memo")
        return memo[key]

    core_customize.customize = memoized
    yield {"calls": calls, "memo": memo}
    core_customize.customize = real
