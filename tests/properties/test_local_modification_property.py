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
    # and it stays a change of this section: nowhere more than twice the largest change + 2 mm
    u = curve.knots[0] + curve.period * np.arange(1000) / 1000
    moved = np.linalg.norm(new.evaluate(u) - curve.evaluate(u), axis=1).max()
    asked = max(np.linalg.norm(c.displacement) for c in cons)
    assert moved <= 2 * asked + 2.0, (moved, asked)


def modify_or_refuse(spec, use_weights, blend, keep_length=False, refine_knots=False):
    cons = constraints(spec)
    try:
        return cons, modify_section(SECTION, cons, use_weights=use_weights, blend_length=blend,
                                    keep_length=keep_length, refine_knots=refine_knots)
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


# designer constraints (any point, up to 20 mm, a few mm apart, tangential parts) once
# came back unrefused and unmet: two 0.5 mm apart (-15 and +4 mm) met only to 4e-5 mm;
# two 6 mm apart (8.6 and 3.4 mm, blend 5 mm), or a 1 mm tangential move 0.5 mm from a
# fixed point, folded the section into a loop; with a 4 mm blend, a 1 mm radial change
# next to two held points 7.6 mm apart moved the section 54 mm
FOLDED = [
    ([(0.4673, -15.32, -2.53, True, False), (0.4653, 4.07, 2.9, True, False)], 11.5),
    ([(0.7078, 8.64, 4.01, True, False), (0.6844, 3.4, -0.23, False, True)], 5.0),
    ([(0.0, 0.0, 1.0, False, False), (0.001953125, 0.0, 0.0, False, False)], 4.0),
    ([(0.8759765625, 0.0, 0.0, False, False), (0.905120849609375, 0.0, 0.0, False, True),
      (0.93426513671875, 1.0, 0.0, True, True)], 4.0),
]


@settings(PROPERTY, phases=[Phase.explicit, Phase.generate])     # no shrinking: they are known
@example(spec=FOLDED[0][0], use_weights=False, blend=FOLDED[0][1], refine=False)
@example(spec=FOLDED[1][0], use_weights=False, blend=FOLDED[1][1], refine=True)
@example(spec=FOLDED[2][0], use_weights=False, blend=FOLDED[2][1], refine=True)
@example(spec=FOLDED[3][0], use_weights=False, blend=FOLDED[3][1], refine=False)
@given(spec=specs(20.0, 5.0, clustered=True), use_weights=st.booleans(), blend=st.floats(3.0, 30.0),
       refine=st.booleans())
def test_any_change_met_or_refused(spec, use_weights, blend, refine):
    cons, m = modify_or_refuse(spec, use_weights, blend, refine_knots=refine)
    if m is not None:
        check(SECTION, cons, m)


def test_folding_constraints_refused_or_met_with_more_knots():
    """The cases above, one by one: on the section's own 24 poles each is refused with the
    reason; with refine_knots the two that a smooth section can meet (6 and 8 mm apart)
    are met, with knots of their own, and the two that fold any section are refused."""
    met = []
    for spec, blend in FOLDED:
        cons = constraints(spec)
        with pytest.raises(LastWBError, match="mm apart along the girth"):
            modify_section(SECTION, cons, use_weights=False, blend_length=blend)
        try:
            m = modify_section(SECTION, cons, use_weights=False, blend_length=blend, refine_knots=True)
        except LastWBError:
            met.append(False)
            continue
        check(SECTION, cons, m)
        assert len(m.curve.poles) > len(SECTION.poles) and "knots inserted" in m.notes[-1]
        met.append(True)
    assert met == [False, True, False, True]
