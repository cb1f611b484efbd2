"""Algorithm 4.2: minimum strain-energy change of control points and weights."""
import numpy as np
import pytest

from LastWorkbench.core.errors import LastWBError
from LastWorkbench.core.fit import fit_closed_section
from LastWorkbench.core.local_modification import PointConstraint, modify_section, strain_energy_change

from .shapes import superellipse


@pytest.fixture(scope="module")
def section():
    return fit_closed_section(superellipse(), 0.05).curve


def outward(curve, u, amount):
    d1 = curve.evaluate([u], 1)[0]
    return amount * np.array([d1[1], -d1[0]]) / np.linalg.norm(d1)


def bunion(curve):
    u = curve.knots[0] + 0.2 * curve.period
    return [PointConstraint(u, outward(curve, u, 3.0))]


def test_constraint_met_to_rounding(section):
    cons = bunion(section)
    m = modify_section(section, cons)
    target = section.evaluate([cons[0].u])[0] + cons[0].displacement
    assert m.residual < 1e-6
    assert np.linalg.norm(m.curve.evaluate([cons[0].u])[0] - target) < 1e-6
    # the tangent row: the direction at the constraint is kept
    t0, t1 = section.evaluate([cons[0].u], 1)[0], m.curve.evaluate([cons[0].u], 1)[0]
    assert np.allclose(t0, t1, atol=1e-6)


def test_weights_lower_the_energy_below_control_points_only(section):
    cons = bunion(section)
    both = modify_section(section, cons, use_weights=True)
    poles_only = modify_section(section, cons, use_weights=False)
    assert np.all(poles_only.curve.weights == 1.0)
    assert not np.allclose(both.curve.weights, 1.0)
    assert both.energy < 0.99 * poles_only.energy
    assert 0.5 < both.min_weight and both.max_weight < 2.0


def test_change_is_local(section):
    cons = bunion(section)
    m = modify_section(section, cons, blend_length=8.0)
    u = section.knots[0] + section.period * np.arange(2000) / 2000
    moved = np.linalg.norm(m.curve.evaluate(u) - section.evaluate(u), axis=1)
    # half a girth away the section moves by under 1 % of the bump
    far = np.abs(np.angle(np.exp(2j * np.pi * (u - cons[0].u) / section.period))) > np.pi / 2
    assert moved[far].max() < 0.03 and moved.max() == pytest.approx(3.0, abs=0.05)


def test_several_constraints_and_curvature_rows(section):
    us = section.knots[0] + section.period * np.array([0.1, 0.35, 0.7])
    cons = [PointConstraint(u, outward(section, u, a), True, True) for u, a in zip(us, (2.0, -1.0, 1.5))]
    m = modify_section(section, cons)
    assert m.residual < 1e-6
    for c in cons:
        assert np.allclose(m.curve.evaluate([c.u], 2)[0], section.evaluate([c.u], 2)[0], atol=1e-5)


def test_bad_constraints_refused(section):
    u = section.knots[0] + 1.0
    with pytest.raises(LastWBError, match="finite"):
        modify_section(section, [PointConstraint(u, np.array([np.nan, 0.0]))], where="z=120")
    crowd = [PointConstraint(u + 0.01 * i, outward(section, u, 1.0 + i), True, True) for i in range(30)]
    with pytest.raises(LastWBError, match="too many or too close"):
        modify_section(section, crowd)


def test_no_constraints_no_change(section):
    m = modify_section(section, [])
    assert m.curve is section and m.energy == 0.0
    assert strain_energy_change(section, section) == 0.0


@pytest.mark.parametrize("use_weights", [False, True])
def test_keep_length_takes_the_bump_back_elsewhere(section, use_weights):
    from LastWorkbench.core.local_modification import LENGTH_TOL, section_length
    cons = bunion(section)
    free = modify_section(section, cons, use_weights=use_weights)
    kept = modify_section(section, cons, use_weights=use_weights, keep_length=True)
    L0 = section_length(section)
    assert section_length(free.curve) > L0 + 0.5          # the bump alone lengthens the girth
    assert abs(section_length(kept.curve) - L0) <= LENGTH_TOL
    assert kept.residual < 1e-6                            # the point constraint still holds
    # the length comes back from the rest of the section (it moves in), not from the bump
    u = section.knots[0] + section.period * np.arange(2000) / 2000
    far = np.abs(np.angle(np.exp(2j * np.pi * (u - cons[0].u) / section.period))) > np.pi / 2
    n0 = section.evaluate(u, 1)
    normal = np.c_[n0[:, 1], -n0[:, 0]] / np.linalg.norm(n0, axis=1)[:, None]
    inward = -np.sum((kept.curve.evaluate(u) - section.evaluate(u)) * normal, axis=1)
    assert np.median(inward[far]) > 0.05
