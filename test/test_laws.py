"""Theorem 1 and baselines: gain conditions (§1.3) and the pointwise identity (I1)."""

import math

import numpy as np
import pytest

from robot_hinf_control.model.arm import ArmParameters
from robot_hinf_control.model.dynamics import rigid_rhs
from robot_hinf_control.control.conditions import alpha2_interval, GainError, linear_pd_gains
from robot_hinf_control.control.laws import make_law
from robot_hinf_control.control.storage import storage_series

A = ArmParameters().a


# ----------------------------------------------------------------------------- gain conditions


def test_defaults_are_valid_and_mu1():
    law = make_law({})
    assert law.name == 'adaptive_hinf'
    np.testing.assert_allclose(law.gains[:4], [0.1, 3.0, 1.5, 1.0])
    np.testing.assert_allclose(law.thhat0, A / 2)
    lo, hi = alpha2_interval(3.0)
    assert lo == pytest.approx(0.381966, abs=1e-6) and hi == pytest.approx(2.618034, abs=1e-6)


@pytest.mark.parametrize('beta1, ok', [(2.0, False), (1.5, False), (2.0 + 1e-9, None), (2.5, True)])
def test_beta1_boundary(beta1, ok):
    # at beta1 = 2 + eps the alpha2 interval is tiny around 1: pick its centre
    alpha2 = beta1 / 2
    if ok is False:
        with pytest.raises(GainError, match='beta1 > 2'):
            make_law({'beta1': beta1, 'alpha2': alpha2})
    else:
        assert make_law({'beta1': beta1, 'alpha2': alpha2}).gains[1] == beta1


@pytest.mark.parametrize('law', ['adaptive_hinf', 'slotine_li', 'computed_torque', 'computed_torque_hinf'])
def test_alpha2_interval_boundaries(law):
    lo, hi = alpha2_interval(3.0)
    for a2 in (lo, hi, lo - 1e-3, hi + 1e-3, 0.0, 5.0):
        with pytest.raises(GainError, match='mu1'):
            make_law({'law': law, 'alpha2': a2})
    for a2 in (lo + 1e-6, hi - 1e-6, 1.5):
        make_law({'law': law, 'alpha2': a2})


@pytest.mark.parametrize(
    'change, condition',
    [
        ({'alpha3': 0.0}, 'alpha3 > 0'),
        ({'alpha3': -1.0}, 'alpha3 > 0'),
        ({'gamma': 0.0}, 'gamma > 0'),
        ({'gamma': -0.1}, 'gamma > 0'),
        ({'adaptation_gain': [0.0]}, 'Gamma > 0'),
        ({'adaptation_gain': [1, 1, -1, 1, 1]}, 'Gamma > 0'),
        ({'adaptation_gain': [1.0, 2.0]}, '1 or 5 values'),
    ],
)
def test_bad_gains_name_their_condition(change, condition):
    with pytest.raises(GainError, match=condition.replace('(', r'\(')):
        make_law(change)


def test_pd_gains_default_and_refusal():
    kp, kd = linear_pd_gains(0.1, 3.0, 1.5, 1.0)
    assert (kp, kd) == pytest.approx((40.5, 27.0))
    law = make_law({'law': 'pd'})
    np.testing.assert_allclose(law.gains, [40.5, 40.5, 27.0, 27.0])
    with pytest.raises(GainError, match='kp > 0'):
        make_law({'law': 'pd', 'kp': [10.0, 0.0]})
    with pytest.raises(GainError, match='kd > 0'):
        make_law({'law': 'pd', 'kd': [-1.0]})


def test_with_changes_keeps_old_law_on_refusal():
    law = make_law({})
    new = law.with_changes({'gamma': 0.3})
    assert new.gains[0] == 0.3 and law.gains[0] == 0.1
    with pytest.raises(GainError):
        law.with_changes({'beta1': 2.0})
    assert law.gains[1] == 3.0


def test_elastic_only_laws_need_the_elastic_model():
    with pytest.raises(GainError, match='elastic_2link'):
        make_law({'law': 'motor_pd'})


# ------------------------------------------------------------------------ pointwise identity (I1)


def _identity_terms(law, x, ref_fn, th, w, t, a_true):
    """Vdot + |z|^2 - gamma^2 |w|^2 by a 4th-order central difference along the closed loop,
    against -mu1|e1|^2 - alpha3|r|^2 - gamma^2|w - w*|^2 (I1)."""
    gamma, beta1, alpha2, alpha3 = law.gains[:4]
    gam = law.gains[4:]
    ref = ref_fn(t)
    u, thdot = law.evaluate(x, ref, th)
    dx = np.empty(4)
    rigid_rhs(x, u, w, a_true, dx)

    def v_state(s):  # state part of V only: the estimate part is differentiated exactly
        xs = x + s * dx
        return storage_series(law, xs[None], ref_fn(t + s)[None], th[None], a_true)[0] - 0.5 * np.sum(
            (th - a_true) ** 2 / gam
        )

    h = 1e-4
    vdot = (-v_state(2 * h) + 8 * v_state(h) - 8 * v_state(-h) + v_state(-2 * h)) / (12 * h)
    vdot += np.sum((th - a_true) * thdot / gam)
    e1 = x[0:2] - ref[0]
    e2 = x[2:4] - ref[1]
    r = e2 + alpha2 * e1
    lhs = vdot + e1 @ e1 + e2 @ e2 - gamma**2 * w @ w
    mu1 = alpha2 * beta1 - alpha2**2 - 1
    wstar = -r / (2 * gamma**2)
    rhs = -mu1 * e1 @ e1 - alpha3 * r @ r - gamma**2 * (w - wstar) @ (w - wstar)
    return lhs, rhs, abs(vdot)


@pytest.mark.parametrize('seed', range(12))
@pytest.mark.parametrize('gamma', [0.1, 0.3, 1.0])
def test_identity_I1_at_random_states(seed, gamma):
    rng = np.random.default_rng(seed)
    law = make_law({'gamma': gamma, 'adaptation_gain': rng.uniform(0.5, 300, 5).tolist()})
    x = rng.uniform(-2, 2, 4)
    th = A * rng.uniform(0.2, 1.8, 5)
    w = rng.normal(scale=5.0, size=2)
    lhs, rhs, scale = _identity_terms(law, x, law.reference, th, w, rng.uniform(0, 10), A)
    assert lhs == pytest.approx(rhs, rel=1e-6, abs=1e-6 * max(1.0, scale))
    assert rhs <= 0.0


def test_slotine_li_breaks_the_identity():
    """Without mu2 the same V gives a sign-indefinite Vdot + |z|^2 - gamma^2 |w|^2."""
    rng = np.random.default_rng(3)
    law = make_law({'law': 'slotine_li'})
    hinf = make_law({})
    worst = -math.inf
    for _ in range(20):
        x = rng.uniform(-1, 1, 4)
        th = A * rng.uniform(0.5, 1.5, 5)
        ref = law.reference(1.0)
        r = x[2:4] - ref[1] + 1.5 * (x[0:2] - ref[0])
        w = -r / (2 * 0.1**2)  # the worst case w* of (CS)
        lhs, _, _ = _identity_terms(law, x, law.reference, th, w, 1.0, A)
        worst = max(worst, lhs)
        lhs_h, rhs_h, _ = _identity_terms(hinf, x, hinf.reference, th, w, 1.0, A)
        assert lhs_h <= 1e-6 * max(1, abs(rhs_h))
    assert worst > 0.0


def test_computed_torque_uses_known_parameters():
    """With known parameters and r = 0, computed torque is exactly B sdot + C s + g = Y a."""
    law = make_law({'law': 'computed_torque'})
    ref = law.reference(0.7)
    x = np.concatenate([ref[0], ref[1]])
    u, thdot = law.evaluate(x, ref, np.zeros(0))
    from robot_hinf_control.model.dynamics import coriolis, gravity, inertia

    np.testing.assert_allclose(
        u, inertia(ref[0], A) @ ref[2] + coriolis(ref[0], ref[1], A) @ ref[1] + gravity(ref[0], A), rtol=1e-12
    )
    assert thdot.size == 0
