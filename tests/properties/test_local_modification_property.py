"""Local modification (core/local_modification.py, paper 4.2) under random point
constraints on a fitted foot-like section: every constraint met to < 1e-6 mm, or the
change refused with a reason; never a NaN, a non-positive weight or a section that
crosses itself."""
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, example, given, settings
from hypothesis import strategies as st

from LastWorkbench.core.errors import LastWBError
from LastWorkbench.core.fit import fit_closed_section
from LastWorkbench.core.local_modification import PointConstraint, modify_section, section_length

from ..core.shapes import superellipse
from .polygon import self_intersections

PROPERTY = settings(max_examples=40, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])
SECTION = fit_closed_section(superellipse(), 0.05).curve       # a ball-girth-like section


def _normal(curve, u):
    d1 = curve.evaluate([u], 1)[0]
    return np.array([d1[1], -d1[0]]) / np.linalg.norm(d1)      # outward (counter-clockwise)


def constraints(spec, curve=SECTION):
    """(girth fraction, normal mm, tangential mm, hold tangent, hold curvature) -> constraints."""
    out = []
    for f, dn, dt, tangent, curvature in spec:
        u = curve.knots[0] + f * curve.period
        n = _normal(curve, u)
        out.append(PointConstraint(u, dn * n + dt * np.array([-n[1], n[0]]), tangent, curvature))
    return out


def specs(normal, tangential, clustered=False):
    """k = 1..5 constraints anywhere on the girth, or (clustered) some within a few mm."""
    one = st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.floats(-normal, normal),
                    st.floats(-tangential, tangential), st.booleans(), st.booleans())
    plain = st.lists(one, min_size=1, max_size=5)
    if not clustered:
        return plain

    @st.composite
    def near(draw):
        base = draw(plain)
        f0 = base[0][0]
        extra = draw(st.lists(st.tuples(st.floats(-0.03, 0.03), st.floats(-normal, normal),
                                        st.floats(-tangential, tangential), st.booleans(),
                                        st.booleans()), min_size=1, max_size=2))
        return base + [((f0 + df) % 1.0, dn, dt, a, b) for df, dn, dt, a, b in extra]
    return near()


def check(curve, cons, m):
    new = m.curve
    assert np.isfinite(new.poles).all() and np.isfinite(new.weights).all()
    assert (new.weights > 0).all()
    assert np.isfinite(m.residual) and np.isfinite(m.energy)
    for c in cons:
        want = curve.evaluate([c.u])[0] + c.displacement
        assert np.linalg.norm(new.evaluate([c.u])[0] - want) < 1e-6
        if c.hold_tangent:
            assert np.allclose(new.evaluate([c.u], 1)[0], curve.evaluate([c.u], 1)[0], atol=1e-5)
    assert m.residual < 1e-6
    assert not self_intersections(new.sample(720)), "the modified section crosses itself"


def modify_or_refuse(spec, use_weights, blend, keep_length=False):
    cons = constraints(spec)
    try:
        return cons, modify_section(SECTION, cons, use_weights=use_weights, blend_length=blend,
                                    keep_length=keep_length)
    except LastWBError as exc:
        assert str(exc).startswith("section: ") and "\n" not in str(exc) and len(exc.problem) > 10
        return cons, None


GIRTH = section_length(SECTION)


@st.composite
def room_changes(draw):
    """What 4.2 asks when it makes room: 1-4 radial changes of up to 6 mm, at least two
    blend lengths apart along the girth (customize.SPACING), blend lengths around
    customize's 12 mm, perimeter kept or not."""
    blend = draw(st.floats(8.0, 30.0))
    k = draw(st.integers(1, 4))
    gap = 2 * blend / GIRTH
    assume(k * gap < 1.0)
    f = draw(st.floats(0.0, 1.0, exclude_max=True))
    spec = []
    for _ in range(k):
        spec.append((f % 1.0, draw(st.floats(-6.0, 6.0)), 0.0, draw(st.booleans()), draw(st.booleans())))
        f += draw(st.floats(gap, max(gap, (1.0 - gap) / k)))
    assume(f - spec[0][0] <= 1.0 - gap + 1e-12 or k == 1)
    return spec, blend


@PROPERTY
@given(change=room_changes(), use_weights=st.booleans(), keep_length=st.booleans())
def test_room_sized_changes_met_or_refused(change, use_weights, keep_length):
    spec, blend = change
    cons, m = modify_or_refuse(spec, use_weights, blend, keep_length)
    if m is not None:
        check(SECTION, cons, m)


@pytest.mark.xfail(strict=True, reason="core/local_modification.py, designer constraints "
                   "(any point, up to 20 mm, a few mm apart, tangential parts) are neither "
                   "refused nor met: two 0.5 mm apart (-15 and +4 mm) are met only to 4e-5 mm; "
                   "two 6 mm apart (8.6 and 3.4 mm, blend 5 mm), or a 1 mm tangential move 0.5 mm "
                   "from a fixed point, fold the section into a loop; with a 4 mm blend, a 1 mm "
                   "radial change next to two held points 7.6 mm apart moves the section 54 mm")
@settings(PROPERTY, phases=[Phase.explicit, Phase.generate])     # no shrinking: they are known
@example(spec=[(0.4673, -15.32, -2.53, True, False), (0.4653, 4.07, 2.9, True, False)],
         use_weights=False, blend=11.5)
@example(spec=[(0.7078, 8.64, 4.01, True, False), (0.6844, 3.4, -0.23, False, True)],
         use_weights=False, blend=5.0)
@example(spec=[(0.0, 0.0, 1.0, False, False), (0.001953125, 0.0, 0.0, False, False)],
         use_weights=False, blend=4.0)
@example(spec=[(0.8759765625, 0.0, 0.0, False, False), (0.905120849609375, 0.0, 0.0, False, True),
               (0.93426513671875, 1.0, 0.0, True, True)], use_weights=False, blend=4.0)
@given(spec=specs(20.0, 5.0, clustered=True), use_weights=st.booleans(), blend=st.floats(3.0, 30.0))
def test_any_change_met_or_refused(spec, use_weights, blend):
    cons, m = modify_or_refuse(spec, use_weights, blend)
    if m is not None:
        check(SECTION, cons, m)
