"""The reference generator (§0.4): profiles bit for bit, degree-9 Hermite segments (R1), the
transfer from the measured position (R2), holds and JointTrajectory splices. Pure core."""

import numpy as np
import pytest

from robot_hinf_control.motion import joint_trajectory as RJ
from robot_hinf_control.motion import reference as R
from robot_hinf_control.motion import timing as RT
from robot_hinf_control.motion import transfer as RS
from robot_hinf_control.model.arm import ArmParameters
from robot_hinf_control.model.dynamics import regressor
from robot_hinf_control.motion.profiles import Quintic, Sine, SumOfSines

A = ArmParameters().a
NAMES = ['shoulder', 'elbow']


def torque(q, qd, qdd):
    """Nominal inverse dynamics of the two-link arm: Y(q, q', q', q'') a = B q'' + C q' + g (§0.2)."""
    return regressor(q, qd, qd, qdd) @ A


def limits2(v=(1.0, 1.5), acc=(2.0, 3.0), lo=(-2.5, -2.5), hi=(2.5, 2.5)):
    return RT.Limits(np.array(lo), np.array(hi), np.array(v), np.array(acc))


def rel(x, y):
    """Largest difference relative to the scale of the compared values (at least 1)."""
    return np.max(np.abs(np.asarray(x) - np.asarray(y))) / max(1.0, np.max(np.abs(y)))


def order_rel(x, y):
    """rel() per derivative order (orders have different units and scales)."""
    return max(rel(np.asarray(x)[..., k, :], np.asarray(y)[..., k, :]) for k in range(R.ORDERS))


def dense(a, b, n=4001):
    return np.linspace(a, b, n)


def assert_knot_c4(ref, tk, tol=1e-9):
    """Left and right limits of every derivative agree at tk: the piece ending at tk evaluated
    at tk against the piece starting there, and the reference itself just before and after."""
    pieces = ref.pieces
    i = [k for k, (ts, _) in enumerate(pieces) if ts == tk]
    assert i, f'no piece starts at {tk}'
    left = pieces[i[0] - 1][1].eval_many([tk])[0]
    right = pieces[i[0]][1].eval_many([tk])[0]
    assert order_rel(left, right) < tol
    # and the reference switches to the right piece exactly there
    assert np.array_equal(ref.evaluate(tk), right)


# --- profiles bit for bit ------------------------------------------------------------------

PROFILES = [
    Sine(),
    Sine([0.2, -0.1], [1.0, 3.0], [0.3, 1.0], [0.5, 0.0]),
    SumOfSines([0.05, 0.03, 0.02], [1.0, 2.7, 5.1]),
    Quintic([0.0, 0.2], [1.0, -0.3], 0.5, 2.0),
]


@pytest.mark.parametrize('profile', PROFILES, ids=lambda p: p.kind)
def test_single_profile_reference_is_the_profile_bit_for_bit(profile):
    t = np.random.default_rng(1).uniform(-1.0, 30.0, 333)  # any order, before t0 too
    ref = R.Reference(2, profile=profile)
    assert np.array_equal(ref.eval_many(t), profile.eval_many(t))
    assert np.array_equal(ref.evaluate(1.234), profile.eval_many([1.234])[0])
    # on the reference within tolerance: start() returns it unchanged, no transfer
    q = profile.eval_many([0.7])[0, 0] + 0.5e-3
    started, T = RS.start(profile, 0.7, q, limits2(), tolerance=1e-3)
    assert T == 0.0
    assert np.array_equal(started.eval_many(t), profile.eval_many(t))


def test_multi_piece_reference_evaluates_each_piece_in_any_order():
    prof = Sine([0.2, 0.1], [1.0, 2.0])
    seg = R.Segment(1.0, prof.eval_many([1.0])[0], 2.0, prof.eval_many([2.0])[0])
    ref = R.Reference(2, profile=prof)
    v0 = ref.version
    ref.replace_from(1.0, [(1.0, seg), (2.0, prof), (4.0, R.Hold([0.3, -0.2]))])
    assert ref.version > v0
    t = np.random.default_rng(2).permutation(np.linspace(-1.0, 6.0, 200))
    out = ref.eval_many(t)
    for ti, oi in zip(t, out):
        piece = prof if (ti < 1.0 or 2.0 <= ti < 4.0) else seg if ti < 2.0 else None
        want = R.Hold([0.3, -0.2]).eval_many([ti])[0] if piece is None else piece.eval_many([ti])[0]
        if piece is seg:  # one matrix product per batch: rounding may differ with the size
            assert np.allclose(oi, want, rtol=1e-14, atol=1e-15)
        else:  # the profile's part stays bit for bit
            assert np.array_equal(oi, want)
    assert ref.holding and ref.end_time() == 4.0
    assert not ref.holding_at(3.9) and ref.holding_at(4.0)
    # replace_from drops everything from t on and keeps what came before
    ref.replace_from(1.5, [(1.5, R.Hold([0.0, 0.0]))])
    assert np.array_equal(ref.eval_many([1.2]), seg.eval_many([1.2]))
    assert np.all(ref.eval_many([1.5, 5.0])[:, 0] == 0.0)
    with pytest.raises(ValueError):
        ref.replace_from(2.0, [(1.0, R.Hold([0.0, 0.0]))])  # a piece before the splice time


def test_a_final_segment_freezes_at_its_end_state():
    d0, d1 = np.zeros((5, 2)), np.zeros((5, 2))
    d1[0], d1[1] = [0.5, -0.5], [0.2, 0.1]
    ref = R.Reference(2)
    ref.replace_from(0.0, [(0.0, R.Segment(0.0, d0, 1.0, d1))])
    assert not ref.holding and ref.end_time() == float('inf')
    assert np.allclose(ref.eval_many([1.0, 2.0, 50.0]), d1, atol=1e-12)


def test_versions_never_repeat_across_references():
    a, b = R.hold(0.0, [0.0, 0.0]), R.hold(0.0, [0.0, 0.0])
    assert a.version != b.version
    v = b.version
    b.replace_from(1.0, [(1.0, R.Hold([1.0, 1.0]))])
    assert b.version > v and b.version != a.version


# --- segments (R1) ---------------------------------------------------------------------------


@pytest.mark.parametrize('h', [0.05, 1.3, 40.0])
def test_segment_matches_both_end_states_and_is_its_own_derivative(h):
    rng = np.random.default_rng(3)
    n = 7
    d0, d1 = rng.normal(size=(5, n)), rng.normal(size=(5, n))
    t0 = 2.0
    seg = R.Segment(t0, d0, t0 + h, d1)
    ends = seg.eval_many([t0, t0 + h])
    for k in range(R.ORDERS):
        assert rel(ends[0, k], d0[k]) < 1e-9
        assert rel(ends[1, k], d1[k]) < 1e-9
    # derivative k+1 is the derivative of k: central differences inside (both expansions)
    t = t0 + h * np.linspace(0.02, 0.98, 49)
    dt = 1e-5 * h
    a, ap, am = seg.eval_many(t), seg.eval_many(t + dt), seg.eval_many(t - dt)
    for k in range(R.ORDERS - 1):
        fd = (ap[:, k] - am[:, k]) / (2 * dt)
        assert np.max(np.abs(fd - a[:, k + 1])) < 1e-5 * max(1.0, np.max(np.abs(a[:, k + 1])))
    # degree 9: ten samples determine it, an eleventh lies on the interpolant
    s = np.linspace(0.0, 1.0, 11)
    p = seg.eval_many(t0 + h * s)[:, 0, 0]
    fit = np.polyfit(s[:10], p[:10], 9)
    assert abs(np.polyval(fit, s[10]) - p[10]) < 1e-6 * max(1.0, np.max(np.abs(p)))


def test_segment_between_equal_states_is_that_motion():
    # a constant-velocity motion is matched exactly: the segment is the line itself
    d0 = np.zeros((5, 1))
    d0[1] = 0.4
    d1 = d0.copy()
    d1[0] = 0.4 * 2.5
    seg = R.Segment(0.0, d0, 2.5, d1)
    t = np.linspace(0.0, 2.5, 11)
    out = seg.eval_many(t)
    assert np.allclose(out[:, 0, 0], 0.4 * t, atol=1e-12)
    assert np.allclose(out[:, 1, 0], 0.4, atol=1e-12)
    assert np.allclose(out[:, 2:, 0], 0.0, atol=1e-10)


# --- hold ------------------------------------------------------------------------------------


def test_hold_is_constant_with_zero_derivatives():
    ref = R.hold(3.0, [0.25, -1.0])
    out = ref.eval_many([0.0, 3.0, 10.0, 1e6])
    assert np.all(out[:, 0] == [0.25, -1.0])
    assert np.all(out[:, 1:] == 0.0)
    assert ref.holding and ref.end_time() == 3.0
    ref2, T = RS.start(None, 3.0, [0.25, -1.0])
    assert T == 0.0 and np.array_equal(ref2.eval_many([5.0]), out[:1])


# --- the transfer (R2) -----------------------------------------------------------------------


def peak_ratios(ref, t0, t1, lim, effort_limit=None, share=0.5):
    t = dense(t0, t1)
    d = ref.eval_many(t)
    ratios = {
        'velocity': np.max(np.abs(d[:, 1]) / lim.velocity),
        'acceleration': np.max(np.abs(d[:, 2]) / lim.acceleration),
    }
    if effort_limit is not None:
        tau = np.array([torque(x[0], x[1], x[2]) for x in d])
        ratios['effort'] = np.max(np.abs(tau) / (share * np.asarray(effort_limit)))
    return ratios


def test_start_off_reference_transfers_smoothly_within_the_limits():
    prof = Sine()
    t0, q = 0.7, np.array([0.3, -0.25])
    lim = limits2()
    ref, T = RS.start(prof, t0, q, lim)
    assert T > 0.05
    first = ref.evaluate(t0)
    assert np.array_equal(first[0], q) and np.all(np.abs(first[1:]) < 1e-12)
    assert_knot_c4(ref, t0 + T)
    ratios = peak_ratios(ref, t0, t0 + T, lim)
    assert max(ratios.values()) <= 1.0 + 1e-9
    # the smallest duration: the binding limit is nearly reached (1 % bisection)
    assert max(ratios.values()) > 0.95
    # after the transfer: the profile itself, bit for bit
    t = np.linspace(t0 + T, t0 + T + 5.0, 50)
    assert np.array_equal(ref.eval_many(t), prof.eval_many(t))


def test_start_with_torque_keeps_the_nominal_effort_within_its_share():
    prof = Sine()
    t0, q = 0.7, np.array([0.3, -0.25])
    lim = limits2(v=(3.0, 3.0), acc=(20.0, 20.0))
    effort = np.array([260.0, 80.0])  # share 0.5: 130 / 40 N m; gravity 118 / 24
    T_free = RS.start(prof, t0, q, lim)[1]
    ref, T = RS.start(prof, t0, q, lim, torque=torque, effort_limit=effort, effort_share=0.5)
    assert T > 1.2 * T_free  # the effort share is what binds here
    assert_knot_c4(ref, t0 + T)
    ratios = peak_ratios(ref, t0, t0 + T, lim, effort, 0.5)
    assert max(ratios.values()) <= 1.0 + 1e-9
    assert ratios['effort'] > 0.95


def test_transfer_duration_cannot_help_a_target_beyond_the_limits():
    d0 = np.zeros((5, 2))
    d1 = np.zeros((5, 2))
    d1[0] = 0.5
    d1[1] = [2.0, 0.0]  # target velocity 2 > 1
    assert RT.transfer_duration(d0, d1, limits2(), t_max=7.0) == 7.0


def test_transfer_reaches_an_end_state_exactly_on_the_limit():
    # arriving at the velocity limit (approached from below) is within the limits
    d0 = np.zeros((5, 2))
    d1 = np.zeros((5, 2))
    d1[0] = [2.0, 0.5]
    d1[1] = [1.0, 0.0]
    lim = limits2(v=(1.0, 1.0))
    T = RT.transfer_duration(d0, d1, lim, t_max=50.0)
    assert T < 10.0
    d = R.Segment(0.0, d0, T, d1).eval_many(dense(0.0, T, 20001))
    assert np.max(np.abs(d[:, 1]) / lim.velocity) <= 1.0 + 1e-9


def test_transfers_between_random_states_honour_the_limits_between_samples():
    rng = np.random.default_rng(5)
    for _ in range(40):
        lim = RT.Limits(-np.full(3, 9.0), np.full(3, 9.0), rng.uniform(0.5, 2.0, 3), rng.uniform(1.0, 5.0, 3))
        d0, d1 = np.zeros((5, 3)), np.zeros((5, 3))
        for d in (d0, d1):
            d[0] = rng.uniform(-1.0, 1.0, 3)
            d[1] = rng.uniform(-0.7, 0.7, 3) * lim.velocity
        T = RT.transfer_duration(d0, d1, lim, t_max=60.0)
        if T == 60.0:
            continue
        d = R.Segment(0.0, d0, T, d1).eval_many(dense(0.0, T, 20001))
        worst = max(np.max(np.abs(d[:, 1]) / lim.velocity), np.max(np.abs(d[:, 2]) / lim.acceleration))
        assert 0.97 < worst <= 1.0 + 1e-9  # within, and tight (the smallest T)


def test_transfer_effort_check_skips_a_joint_whose_static_torque_exceeds_its_share():
    d0 = np.zeros((5, 2))
    d1 = np.zeros((5, 2))
    d1[0] = [0.4, -0.3]
    lim = limits2(v=(3.0, 3.0), acc=(20.0, 20.0))
    free = RT.transfer_duration(d0, d1, lim)
    # joint 2's share of 40 N m (20) is below its gravity (24.5 N m): its check is skipped
    skipped = RT.transfer_duration(d0, d1, lim, torque, effort_limit=[np.inf, 40.0])
    assert skipped == free
    # with a generous limit on joint 2 but a tight one on joint 1, the check binds
    bound = RT.transfer_duration(d0, d1, lim, torque, effort_limit=[260.0, 1000.0])
    assert bound > 1.2 * free


# --- the brake of a moving arm (R3) ----------------------------------------------------------


def test_brake_stops_half_the_coasting_distance_ahead_without_reversing():
    q, v = np.array([0.3, -1.2]), np.array([2.0, -0.8])
    lim = limits2(v=(3.0, 3.0), acc=(20.0, 20.0), lo=(-9, -9), hi=(9, 9))
    seg, T = RS.brake(1.5, q, v, lim)
    assert seg.t0 == 1.5 and seg.t1 == 1.5 + T
    d = seg.eval_many(dense(1.5, 1.5 + T, 2001))
    assert order_rel(d[0], np.vstack([q, v, np.zeros((3, 2))])) < 1e-12
    assert np.max(np.abs(d[-1, 0] - (q + v * T / 2))) < 1e-12 and np.max(np.abs(d[-1, 1:])) < 1e-9
    # the speed only falls: v (1 - S) with S monotone; no joint reverses
    assert np.all(np.diff(d[:, 1] * np.sign(v), axis=0) <= 1e-12)
    assert np.all(d[:, 1] * np.sign(v) >= -1e-12)
    # the shortest within the limits: the acceleration limit binds (1 % bisection)
    ratio = np.max(np.abs(d[:, 2]) / lim.acceleration)
    assert 0.95 < ratio <= 1.0 + 1e-9


def test_brake_beyond_every_limit_is_short_not_a_long_coast():
    # 14 rad/s on the elbow: the Coriolis torque at the start exceeds the share for every T
    q, v = np.array([-0.8, 5.2]), np.array([-4.7, 13.6])
    lim = limits2(v=(np.inf, np.inf), acc=(np.inf, np.inf), lo=(-np.inf,) * 2, hi=(np.inf,) * 2)
    seg, T = RS.brake(0.0, q, v, lim, torque=torque, effort_limit=[300.0, 150.0])
    assert T <= RS.BRAKE_MAX_S
    assert np.max(np.abs(seg.d1[0] - q)) <= 0.5 * RS.BRAKE_MAX_S * np.max(np.abs(v))


def test_start_from_a_moving_arm_brakes_then_transfers_c4():
    prof = Sine()
    lim = limits2(v=(8.0, 8.0), acc=(40.0, 40.0), lo=(-20, -20), hi=(20, 20))
    q, v = np.array([0.5, -2.0]), np.array([-3.0, 4.0])
    ref, T = RS.start(prof, 2.0, q, lim, v=v)
    (t_b, brake), (t_t, _seg), (t_p, piece) = ref.pieces
    assert t_b == 2.0 and isinstance(brake, R.Segment) and piece is prof
    assert t_t == brake.t1 and t_p == 2.0 + T
    assert np.max(np.abs(ref.evaluate(2.0)[1] - v)) < 1e-12
    assert_knot_c4(ref, t_t)
    assert_knot_c4(ref, t_p)
    # the old single segment from (q, v) would have coasted on: the brake's stop is near
    assert np.max(np.abs(brake.d1[0] - q)) < np.max(np.abs(v)) * (t_t - t_b)


# --- JointTrajectory -------------------------------------------------------------------------

WAYPOINTS = [(0.6, [0.2, -0.1]), (1.2, [0.5, 0.1]), (1.8, [0.4, 0.3]), (2.6, [0.0, 0.2]), (3.0, [-0.1, 0.2])]


def moving_reference():
    ref, _ = RS.start(Sine(), 0.0, [0.0, 0.0], limits2())
    return ref


def check_trajectory(ref, info, t_start, points, given_v=None, given_a=None):
    times = info['times']
    assert info['segments'] == len(points) and info['t_end'] == times[-1]
    for i, (tk, (_, p)) in enumerate(zip(times, points)):
        d = ref.evaluate(tk)
        assert np.max(np.abs(d[0] - p)) < 1e-12
        last = i == len(points) - 1
        if last:
            assert np.max(np.abs(d[1:])) < 1e-12
        else:
            if given_v is not None:
                assert np.max(np.abs(d[1] - given_v[i])) < 1e-9
            if given_a is not None:
                assert np.max(np.abs(d[2] - given_a[i])) < 1e-9
            else:
                assert np.max(np.abs(d[2])) < 1e-9
            assert np.max(np.abs(d[3:])) < 1e-8 * max(
                1.0, np.max(np.abs(ref.eval_many(dense(t_start, times[-1], 101))[:, 3:]))
            )
        assert_knot_c4(ref, tk)
    after = ref.eval_many(times[-1] + np.array([0.0, 0.5, 100.0]))
    assert np.all(after[:, 0] == points[-1][1]) and np.all(after[:, 1:] == 0.0)
    assert ref.holding and ref.end_time() == times[-1]


@pytest.mark.parametrize('given', ['positions', 'velocities', 'accelerations'])
def test_trajectory_passes_through_every_waypoint_c4_and_holds_the_last(given):
    ref = moving_reference()
    t_start = 2.0
    before = ref.evaluate(t_start)
    vel = [[0.3, 0.2], [-0.1, 0.3], [-0.4, 0.0], [-0.1, 0.0], [0.0, 0.0]]
    acc = [[0.5, 0.0], [-0.5, 0.2], [0.0, -0.3], [0.2, 0.1], [0.0, 0.0]]
    pts = [
        (tf, p, vel[i] if given != 'positions' else [], acc[i] if given == 'accelerations' else [])
        for i, (tf, p) in enumerate(WAYPOINTS)
    ]
    # the message lists the joints in the other order
    msg = [(tf, p[::-1], v[::-1], a[::-1]) for tf, p, v, a in pts]
    info = RJ.plan_trajectory(ref, t_start, NAMES, NAMES[::-1], msg, RT.Limits.none(2))
    assert not info['retimed'] and info['stretch_s'] == 0.0
    assert np.allclose(info['times'], t_start + np.array([w[0] for w in WAYPOINTS]), atol=1e-12)
    check_trajectory(
        ref,
        info,
        t_start,
        [(tf, np.array(p)) for tf, p in WAYPOINTS],
        None if given == 'positions' else vel,
        acc if given == 'accelerations' else None,
    )
    # the splice at t_start is C^4 (the first knot is the reference's own state)
    after = ref.evaluate(t_start)
    assert order_rel(after, before) < 1e-9
    if given == 'positions':
        # estimated interior velocities: mean of the adjacent slopes, 0 at a local extremum
        knots = [before[0]] + [np.array(p) for _, p in WAYPOINTS]
        tk = [0.0] + [w[0] for w in WAYPOINTS]
        for i in (1, 2, 3):
            a = (knots[i] - knots[i - 1]) / (tk[i] - tk[i - 1])
            b = (knots[i + 1] - knots[i]) / (tk[i + 1] - tk[i])
            want = np.where(a * b > 0, 0.5 * (a + b), 0.0)
            assert np.allclose(ref.evaluate(t_start + tk[i])[1], want, atol=1e-12)


def test_second_trajectory_spliced_mid_motion_is_c4_at_the_splice():
    ref = moving_reference()
    pts = [(tf, p, [], []) for tf, p in WAYPOINTS]
    first = RJ.plan_trajectory(ref, 1.0, NAMES, NAMES, pts, limits2())
    t_splice = 2.37  # inside a segment, the arm moving
    before = ref.evaluate(t_splice)
    t_before = np.linspace(0.0, t_splice, 200, endpoint=False)
    earlier = ref.eval_many(t_before)
    assert np.max(np.abs(before[1])) > 0.05
    second = [(0.5, [0.1, 0.1], [], []), (1.5, [0.3, -0.2], [], [])]
    info = RJ.plan_trajectory(ref, t_splice, NAMES, NAMES, second, limits2())
    after = ref.evaluate(t_splice)
    for k in range(R.ORDERS):
        jump = np.max(np.abs(after[k] - before[k]))
        assert jump < 1e-9 * max(1.0, np.max(np.abs(before[k])))
    check_trajectory(ref, info, t_splice, [(tf, np.array(p)) for tf, p, _, _ in second])
    # what came before the splice is untouched
    assert np.array_equal(ref.eval_many(t_before), earlier)
    assert np.max(np.abs(ref.evaluate(first['times'][0])[0] - WAYPOINTS[0][1])) < 1e-12
    # the splice inherits jerk and snap near the acceleration limit (the first trajectory was
    # retimed onto it): no duration keeps it strictly inside, the least violation is taken
    # and reported rather than an endless stretch
    assert first['limits_met'] and first['over_limit'] == 0.0
    assert not info['limits_met'] and 1.0 < info['over_limit'] < 1.05
    assert info['t_end'] - t_splice < 10.0
    assert max(peak_ratios(ref, t_splice, info['t_end'], limits2()).values()) < 1.05


def test_too_fast_trajectory_is_stretched_and_then_honours_the_limits():
    ref = R.hold(0.0, [0.0, 0.0])
    lim = limits2(v=(0.5, 0.5), acc=(2.0, 2.0))
    pts = [(0.2, [0.4, 0.0], [], []), (0.4, [0.8, -0.4], [], []), (0.5, [0.2, -0.1], [], [])]
    info = RJ.plan_trajectory(ref, 1.0, NAMES, NAMES, pts, lim)
    assert info['retimed'] and info['stretch_s'] > 1.0
    assert info['t_end'] == pytest.approx(1.0 + 0.5 + info['stretch_s'], abs=1e-12)
    ratios = peak_ratios(ref, 1.0, info['t_end'], lim)
    assert max(ratios.values()) <= 1.0 + 1e-9
    check_trajectory(ref, info, 1.0, [(tf, np.array(p)) for tf, p, _, _ in pts])


def test_trajectory_effort_within_its_share():
    ref = R.hold(0.0, [0.0, 0.0])
    lim = limits2(v=(5.0, 5.0), acc=(50.0, 50.0))
    effort = [260.0, 80.0]
    pts = [(0.3, [0.3, 0.2], [], []), (0.6, [0.0, 0.4], [], [])]
    info = RJ.plan_trajectory(ref, 0.0, NAMES, NAMES, pts, lim, torque=torque, effort_limit=effort)
    assert info['retimed']
    ratios = peak_ratios(ref, 0.0, info['t_end'], lim, effort, 0.5)
    assert ratios['effort'] <= 1.0 + 1e-9


GOOD = [(0.5, [0.1, 0.1], [], []), (1.0, [0.2, 0.0], [], [])]
REFUSALS = [
    ('unknown_joint', ['shoulder', 'wrist'], GOOD),
    ('missing_joint', ['shoulder'], [(0.5, [0.1], [], [])]),
    ('duplicate_joint', ['shoulder', 'shoulder'], GOOD),
    ('empty', NAMES, []),
    ('non_finite', NAMES, [(0.5, [0.1, np.nan], [], [])]),
    ('non_finite', NAMES, [(0.5, [0.1, 0.1], [np.inf, 0.0], [])]),
    ('non_finite', NAMES, [(np.nan, [0.1, 0.1], [], [])]),
    ('time_not_increasing', NAMES, [(0.0, [0.1, 0.1], [], [])]),
    ('time_not_increasing', NAMES, [(0.5, [0.1, 0.1], [], []), (0.5, [0.2, 0.1], [], [])]),
    ('wrong_length', NAMES, [(0.5, [0.1, 0.1, 0.1], [], [])]),
    ('wrong_length', NAMES, [(0.5, [0.1, 0.1], [0.0], [])]),
    ('wrong_length', NAMES, [(0.5, [0.1, 0.1], [], [0.0, 0.0, 0.0])]),
    ('position_limit', NAMES, [(0.5, [0.1, 0.1], [], []), (1.0, [0.1, 2.6], [], [])]),
]


@pytest.mark.parametrize('kind,names,points', REFUSALS)
def test_every_refusal_has_its_kind_and_leaves_the_reference_untouched(kind, names, points):
    ref = moving_reference()
    t = np.linspace(0.0, 10.0, 101)
    values, version = ref.eval_many(t), ref.version
    with pytest.raises(RJ.TrajectoryError) as err:
        RJ.plan_trajectory(ref, 1.0, NAMES, names, points, limits2())
    assert err.value.kind == kind
    assert '\n' not in str(err.value) and str(err.value)
    assert ref.version == version and np.array_equal(ref.eval_many(t), values)
    # the same reference accepts a good trajectory afterwards
    RJ.plan_trajectory(ref, 1.0, NAMES, NAMES, GOOD, limits2())
    assert ref.version > version


def test_refusal_messages_name_the_culprit():
    ref = moving_reference()
    with pytest.raises(RJ.TrajectoryError, match="'wrist'"):
        RJ.plan_trajectory(ref, 1.0, NAMES, ['shoulder', 'wrist'], GOOD, limits2())
    with pytest.raises(RJ.TrajectoryError, match=r"point 1 joint 'elbow'.*2\.6"):
        RJ.plan_trajectory(ref, 1.0, NAMES, NAMES, REFUSALS[-1][2], limits2())
