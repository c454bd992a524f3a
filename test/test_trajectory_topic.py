"""Trajectories sent to the controller on /controller/joint_trajectory (issue 15), over DDS.

The real sim_node and controller_node, both on the paper's two-link arm from its URDF
(robot_hinf_control/urdf/paper_2link.urdf, the gains of config/paper_rigid_urdf.yaml: the URDF
gives the joints position limits, so ``position_limit`` refusals exist), in **lockstep**, no
disturbance. The probe records the reference and the tracking error raw and publishes its
progress on ``recorder/progress`` (the sim's flow control for a recorder), so nothing is lost
however slowly it runs; to send a trajectory it freezes that progress (the sim stops within
500 states) and stamps the message LEAD ahead: every trajectory starts exactly at its
header.stamp, and the run is deterministic whatever the machine's load. Start times are taken
from the controller's log (``accepted: from <t> s``).

* while the controller holds, a 5-waypoint trajectory with positions only: the published
  reference (controller/reference: position = qd, velocity = qd', effort = qd'') passes each
  waypoint at its time, equals the offline planner.apply_trajectory splice sample for sample,
  then holds the last point exactly; |e1| rms and max printed and bounded;
* a 5-waypoint trajectory with velocities, replaced mid-motion (between two of its knots) by a
  third one: the waypoints and given velocities before the splice and the new waypoints after
  it are passed, the reference equals the offline splice, the splice has no jump in qd, qd',
  qd'' (the change across the splice period against the 60 periods on either side, and the
  second difference), and the last point is held;
* each refused kind (unknown_joint, missing_joint, duplicate_joint, empty, non_finite,
  time_not_increasing, wrong_length, position_limit) is refused with one log line, counted in
  /diagnostics, and the reference goes on unchanged (wrong_source and not_active:
  test_lifecycle.py);
* examples/send_trajectory.py, run as a subprocess, with the joint names in the other order:
  accepted and mapped by name; the ``ros2 topic pub`` lines of examples/README.md accepted.
"""

import math
import os
import re
import signal
import struct
import subprocess
import sys

import numpy as np
import pytest

from ros_fixtures import NodeProcess, ROOT, ros_env, shared_probe, write_params
from test_nodes import CTRL, NS, SIM, _no_traceback, _wait_matched

ARM = {'model': 'urdf', 'urdf_path': 'paper_2link.urdf', 'gravity': 9.81}
Q0 = [0.1, -0.2]
SIM_P = dict(
    ARM,
    mode='lockstep',
    duration=0.0,
    rate_hz=1000.0,
    initial_positions=Q0,
    initial_velocities=[0.0, 0.0],
    **{'disturbance.profile': 'none'},
)
CTRL_P = dict(
    ARM,
    law='adaptive_hinf',
    gamma=0.1,
    beta1=3.0,
    alpha2=1.5,
    alpha3=1.0,
    adaptation_gain=[20.0],
    state_timeout=5.0,
    **{'reference.source': 'trajectory'},
)
J = ['joint1', 'joint2']
LEAD = 0.8  # s of simulated time from the probe's progress to a trajectory's start
WINDOW = 0.5  # the sim runs at most 500 states (0.5 s) ahead of the progress published
ACCEPTED = re.compile(
    r'joint_trajectory of (\d+) points accepted: from ([0-9.]+) s to ([0-9.]+) s'
    r' \(reference time\)(, slowed down)?'
)

# trajectory A (positions only) and B (velocities at every point; the last one 0)
A_T = [1.0, 1.6, 2.2, 2.8, 3.6]
A_P = [[0.2, -0.1], [0.35, 0.05], [0.45, 0.1], [0.35, 0.0], [0.25, -0.1]]
B_T = [0.6, 1.2, 1.8, 2.4, 3.0]
B_P = [[0.15, -0.2], [0.05, -0.3], [0.0, -0.25], [0.1, -0.15], [0.2, -0.1]]
B_V = [[-0.15, -0.15], [-0.1, 0.0], [0.05, 0.12], [0.15, 0.1], [0.0, 0.0]]
# trajectory C replaces B after B's second waypoint, between two knots of B
C_AFTER = 1.55  # C starts at least this long after B's start (B's knots: 1.2, 1.8)
C_T = [0.8, 1.4, 2.0, 2.6, 3.4]
C_P = [[0.1, -0.3], [0.2, -0.35], [0.3, -0.3], [0.35, -0.2], [0.3, -0.15]]
E1_BOUND = 0.05  # rad


def _raw_stamp(data):
    """header.stamp [ns] of a serialized message with a std_msgs/Header first (little-endian
    CDR: 4 bytes of encapsulation, then sec int32, nanosec uint32)."""
    sec, nsec = struct.unpack_from('<iI', data, 4)
    return sec * NS + nsec


class Graph:
    """The running graph seen from the probe.

    The probe publishes its progress on ``recorder/progress`` (rosgraph_msgs/Clock: the newest
    stamp it has received on both recorded topics), the lockstep sim's flow control for a
    recorder: the sim never runs more than 500 states ahead of it, so the probe records every
    sample however slowly it runs. ``freeze()`` holds the published progress: the sim stops
    within WINDOW of simulated time, and a trajectory stamped LEAD ahead of the frozen
    progress starts exactly at its stamp (deterministic, whatever the machine's load).
    """

    TOPICS = ('controller/reference', 'controller/tracking_error')

    def __init__(self, probe, sim, ctrl):
        from rosgraph_msgs.msg import Clock
        from trajectory_msgs.msg import JointTrajectory

        self.probe, self.sim, self.ctrl = probe, sim, ctrl
        self.pub = probe.publisher(JointTrajectory, '/controller/joint_trajectory', depth=10)
        self.Clock = Clock
        self.frozen = None
        # raw subscriptions (bytes, decoded lazily by the project's CDR codec): a probe that
        # builds a Python message per sample is what limits a lockstep run's speed
        self.raw = {t: [] for t in self.TOPICS}
        self.decoded = {t: ([], [], [], []) for t in self.TOPICS}

    def subscribe(self):
        from sensor_msgs.msg import JointState
        from robot_hinf_control.nodes.qos import data_qos

        subs = []
        for topic in self.TOPICS:
            box = self.raw[topic]
            subs.append(
                self.probe.node.create_subscription(JointState, topic, box.append, data_qos(100000), raw=True)
            )
            self.probe.entities.append(subs[-1])
        return subs

    def progress_ns(self):
        boxes = [self.raw[t] for t in self.TOPICS]
        return min(_raw_stamp(b[-1]) if b else -1 for b in boxes)

    def _arrays(self, topic):
        """(t_ns, position, velocity, effort) of every sample of ``topic``, in stamp order."""
        from robot_hinf_control.bag.cdr import decode_joint_state_arrays

        cols = self.decoded[topic]
        box = self.raw[topic]
        for data in box[len(cols[0]) : len(box)]:
            t_ns, _names, pos, vel, eff = decode_joint_state_arrays(data)
            for c, v in zip(cols, (t_ns, pos, vel, eff)):
                c.append(v)
        n = len(cols[0])
        t = np.array(cols[0][:n], dtype=np.int64)
        order = np.argsort(t, kind='stable')
        return (t[order], *[np.array(c[:n]).reshape(n, -1)[order] for c in cols[1:]])

    def publish_progress(self, pub):
        t = self.progress_ns() if self.frozen is None else self.frozen
        if t >= 0:
            m = self.Clock()
            m.clock.sec, m.clock.nanosec = int(t // NS), int(t % NS)
            pub.publish(m)

    def freeze(self):
        self.frozen = self.progress_ns()
        return self.frozen

    def resume(self):
        self.frozen = None

    # ---- what the probe recorded
    def ref(self):
        """(t_ns, qd, qd', qd'') of every reference received, in stamp order."""
        return self._arrays('controller/reference')

    def err(self):
        """(t_ns, e1) of every tracking error received, in stamp order."""
        return self._arrays('controller/tracking_error')[:2]

    def wait_until(self, t_s, timeout=60.0):
        """Until the probe has recorded past the simulated time t_s."""
        ok = self.probe.wait_for(lambda: self.progress_ns() > t_s * NS, timeout)
        assert ok, (self.progress_ns() * 1e-9, t_s, self.ctrl.log()[-2000:], self.sim.log()[-1000:])

    def at(self, t_ns):
        """Index of the reference sample stamped t_ns."""
        t = self.ref()[0]
        i = int(np.searchsorted(t, t_ns))
        assert i < t.size and t[i] == t_ns, f'no reference sample at {t_ns} ns'
        return i

    # ---- sending
    def send(self, positions, times, velocities=None, names=J, stamp_ns=None, raw_points=None):
        """Publish a trajectory. stamp_ns None: freeze the sim and stamp it LEAD ahead of the
        frozen progress (ms grid; resumed by ``accepted``); 0: start now."""
        from builtin_interfaces.msg import Duration
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        if stamp_ns is None:
            stamp_ns = (self.freeze() // 1_000_000) * 1_000_000 + int(LEAD * NS)
        msg = JointTrajectory(joint_names=list(names))
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp_ns // NS), int(stamp_ns % NS)
        if raw_points is not None:
            msg.points = raw_points
        else:
            for i, (p, tfs) in enumerate(zip(positions, times)):
                pt = JointTrajectoryPoint(positions=[float(x) for x in p])
                if velocities is not None:
                    pt.velocities = [float(x) for x in velocities[i]]
                ns = int(round(tfs * NS))
                pt.time_from_start = Duration(sec=ns // NS, nanosec=ns % NS)
                msg.points.append(pt)
        self.pub.publish(msg)
        return stamp_ns

    def accepted(self, k, timeout=20.0):
        """(t_start_ns, t_end_s, retimed) of the k-th accepted trajectory (1-based) in the
        log; resumes a frozen sim."""

        def found():
            return len(ACCEPTED.findall(self.ctrl.log())) >= k

        try:
            assert self.probe.wait_for(found, timeout), self.ctrl.log()[-3000:]
        finally:
            self.resume()
        n, t0, t1, slowed = ACCEPTED.findall(self.ctrl.log())[k - 1]
        # the log has 4 decimals; the start is a state's stamp or a header.stamp on the ms grid
        return int(round(float(t0) * 1000)) * 1_000_000, float(t1), bool(slowed)

    def diag(self):
        self.probe.clear('/diagnostics')

        def latest():
            for arr in reversed(self.probe.messages('/diagnostics')):
                for st in arr.status:
                    if st.name == '/controller':
                        return {kv.key: kv.value for kv in st.values}

        assert self.probe.wait_for(lambda: latest() is not None, 5)
        return latest()


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock

    tmp = tmp_path_factory.mktemp('traj')
    cfg = write_params(tmp / 'p.yaml', sim=SIM_P, controller=CTRL_P)
    probe = shared_probe()
    g = Graph(probe, None, None)
    subs = g.subscribe()
    probe.subscribe(DiagnosticArray, '/diagnostics', depth=100)
    progress = probe.publisher(Clock, 'recorder/progress', depth=10)
    g.ctrl = ctrl = NodeProcess(CTRL, tmp / 'ctrl.log', cfg)
    sim = timer = None
    try:
        timer = probe.node.create_timer(0.01, lambda: g.publish_progress(progress))
        assert ctrl.wait_log('controller ready', 90), ctrl.log()
        assert _wait_matched(subs), ctrl.log()
        g.sim = sim = NodeProcess(SIM, tmp / 'sim.log', cfg)
        assert probe.wait_for(lambda: g.pub.get_subscription_count() >= 1, 20)
        # the sim sees the progress (flow control from the start; else it runs free)
        assert probe.wait_for(lambda: progress.get_subscription_count() >= 1, 20), sim.log()
        g.wait_until(0.3)
        yield g
    finally:
        rcs = [p.stop(signal.SIGINT, timeout=15.0) if p is not None else 0 for p in (sim, ctrl)]
        if timer is not None:
            probe.node.destroy_timer(timer)
        probe.close()
    assert rcs == [0, 0], (ctrl.log()[-2000:], sim.log()[-2000:])
    _no_traceback(ctrl)
    _no_traceback(sim)


def _offline(hold_at, *trajectories):
    """The reference the controller should build: a hold, then each (t_start_ns, positions,
    times, velocities) spliced in by planner.apply_trajectory (what the node calls)."""
    from robot_hinf_control.motion import planner
    from robot_hinf_control.motion import reference as R
    from robot_hinf_control.control.laws import make_law

    law = make_law(CTRL_P)
    ref = R.hold(0.0, np.array(hold_at, float))
    for t0, pos, times, vel in trajectories:
        pts = [(tfs, p, vel[i] if vel else [], []) for i, (p, tfs) in enumerate(zip(pos, times))]
        info = planner.apply_trajectory(law, ref, t0 * 1e-9, J, pts)
        assert not info['retimed']
    return ref


def _check_waypoints(g, t0_ns, times, positions, velocities=None, tol=1e-9):
    t, qd, qd1, _ = g.ref()
    for i, (tfs, p) in enumerate(zip(times, positions)):
        k = g.at(t0_ns + int(round(tfs * NS)))
        np.testing.assert_allclose(qd[k], p, rtol=0, atol=tol, err_msg=f'waypoint {i}')
        if velocities is not None:
            np.testing.assert_allclose(
                qd1[k], velocities[i], rtol=0, atol=1e-7, err_msg=f'velocity at waypoint {i}'
            )


def test_positions_only_trajectory_passes_its_waypoints_then_holds(graph):
    g = graph
    t, qd, qd1, qd2 = g.ref()
    np.testing.assert_array_equal(qd[-1], Q0)  # holding where the arm started
    np.testing.assert_array_equal(qd1[-1], [0.0, 0.0])
    stamp = g.send(A_P, A_T)
    t0, t_end, retimed = g.accepted(1)
    assert not retimed
    assert t0 == stamp and abs(t_end - (t0 * 1e-9 + A_T[-1])) < 1e-3, (t0, stamp, t_end)
    g.wait_until(t0 * 1e-9 + A_T[-1] + 0.3)
    _check_waypoints(g, t0, A_T, A_P)
    t, qd, qd1, qd2 = g.ref()
    before = (t < t0) & (t > t0 - 200_000_000)
    np.testing.assert_array_equal(qd[before], np.tile(Q0, (before.sum(), 1)))  # held until t0
    after = t > t0 + int(A_T[-1] * NS)
    assert after.sum() > 200
    np.testing.assert_array_equal(qd[after], np.tile(A_P[-1], (after.sum(), 1)))
    np.testing.assert_array_equal(qd1[after], 0.0)
    np.testing.assert_array_equal(qd2[after], 0.0)
    moving = (t >= t0) & (t <= t0 + int(A_T[-1] * NS))
    assert np.abs(qd1[moving]).max() > 0.2  # it did move
    exp = _offline(Q0, (t0, A_P, A_T, None)).eval_many(t[moving] * 1e-9)
    for k, r in enumerate((qd, qd1, qd2)):
        np.testing.assert_allclose(r[moving], exp[:, k], rtol=0, atol=1e-9)
    te, e1 = g.err()
    w = (te >= t0) & (te <= t0 + int((A_T[-1] + 0.3) * NS))
    rms, mx = float(np.sqrt(np.mean(e1[w] ** 2))), float(np.abs(e1[w]).max())
    print(
        f'\ntrajectory A (5 waypoints, positions only): |e1| rms {rms:.3e} rad, max {mx:.3e} rad '
        f'over {w.sum()} samples'
    )
    assert mx < E1_BOUND, (rms, mx)


def test_trajectory_replaced_mid_motion_is_spliced_without_a_jump(graph):
    g = graph
    g.send(B_P, B_T, velocities=B_V)
    tb, _, retimed = g.accepted(2)
    assert not retimed
    g.wait_until(tb * 1e-9 + 0.7)  # B under way: moving
    frozen = g.freeze()  # the sim stops within WINDOW of it
    stamp_c = max(tb + int(C_AFTER * NS), (frozen // 1_000_000) * 1_000_000 + int(LEAD * NS))
    assert tb + int(B_T[1] * NS) < stamp_c < tb + int((B_T[2] - 0.05) * NS), (
        'the probe passed the planned splice time between two knots of B'
    )
    g.send(C_P, C_T, stamp_ns=stamp_c)
    tc, t_end, retimed = g.accepted(3)
    assert not retimed
    assert tc == stamp_c, (tc, stamp_c)  # an absolute start in the future
    g.wait_until(t_end + 0.4)
    # B's waypoints before the splice, with their velocities; C's after it
    _check_waypoints(g, tb, B_T[:2], B_P[:2], B_V[:2])
    _check_waypoints(g, tc, C_T, C_P)
    t, qd, qd1, qd2 = g.ref()
    # the same splice offline (planner.apply_trajectory on the hold A ended in): the recorded
    # reference is that one, sample for sample; B alone would have gone elsewhere
    only_b, both = (
        _offline(A_P[-1], (tb, B_P, B_T, B_V)),
        _offline(A_P[-1], (tb, B_P, B_T, B_V), (tc, C_P, C_T, None)),
    )
    w = (t >= tb) & (t <= tc + int((C_T[-1] + 0.4) * NS))
    exp = both.eval_many(t[w] * 1e-9)
    for k, r in enumerate((qd, qd1, qd2)):
        np.testing.assert_allclose(r[w], exp[:, k], rtol=0, atol=1e-9)
    alone = only_b.eval_many(t[w] * 1e-9)[:, 0]
    assert np.abs(alone - qd[w]).max() > 0.05  # C replaced the rest of B
    np.testing.assert_allclose(alone[t[w] < tc], qd[w][t[w] < tc], rtol=0, atol=1e-12)
    # the splice: the change over the period into the splice sample against the periods around
    s = g.at(tc)
    assert np.all(np.diff(t[s - 60 : s + 61]) == 1_000_000), 'reference samples missing at the splice'
    report = []
    for name, r in (('qd', qd), ("qd'", qd1), ("qd''", qd2)):
        d = np.diff(r[s - 60 : s + 61], axis=0)  # d[59] = r[s] - r[s-1]
        dd = np.diff(d, axis=0)  # dd[58] = change of the change at s
        step = np.abs(d[59]).max()
        around = np.abs(np.delete(d, 59, axis=0)).max()
        curv = np.abs(dd[58]).max()
        curv_around = np.abs(np.delete(dd, [58, 59], axis=0)).max()
        report.append(
            f'{name}: {step:.3e} across the splice period vs max {around:.3e} '
            f'in the 60 periods each side; second difference {curv:.3e} vs {curv_around:.3e}'
        )
        assert step <= 1.05 * around + 1e-12, report[-1]
        assert curv <= 1.5 * curv_around + 1e-12, report[-1]
    print('\nsplice of C into B at %.3f s:\n  ' % (tc * 1e-9) + '\n  '.join(report))
    # at rest on C's last point afterwards, exactly
    after = t > tc + int(C_T[-1] * NS)
    assert after.sum() > 300
    np.testing.assert_array_equal(qd[after], np.tile(C_P[-1], (after.sum(), 1)))
    np.testing.assert_array_equal(qd1[after], 0.0)
    te, e1 = g.err()
    w = (te >= tb) & (te <= tc + int((C_T[-1] + 0.4) * NS))
    rms, mx = float(np.sqrt(np.mean(e1[w] ** 2))), float(np.abs(e1[w]).max())
    print(
        f'trajectories B (with velocities) + C (spliced): |e1| rms {rms:.3e} rad, max '
        f'{mx:.3e} rad over {w.sum()} samples'
    )
    assert mx < E1_BOUND, (rms, mx)
    vals = g.diag()
    assert int(vals['trajectories_accepted']) == 3 and int(vals['trajectories_retimed']) == 0, vals


def test_each_refused_kind_is_refused_counted_and_the_motion_goes_on(graph):
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectoryPoint as P

    g = graph
    held = np.array(g.ref()[1][-1])
    np.testing.assert_array_equal(held, C_P[-1])
    before = g.diag()
    n_acc = len(ACCEPTED.findall(g.ctrl.log()))
    sec = Duration(sec=1)

    def pts(*points):
        return [P(positions=p, time_from_start=Duration(sec=s)) for p, s in points]

    bad = {
        'unknown_joint': dict(
            names=['joint1', 'joint2', 'joint3'],
            raw_points=[P(positions=[0.0, 0.0, 0.0], time_from_start=sec)],
        ),
        'missing_joint': dict(names=['joint1'], raw_points=[P(positions=[0.0], time_from_start=sec)]),
        'duplicate_joint': dict(names=['joint1', 'joint1'], raw_points=pts(([0.0, 0.0], 1))),
        'empty': dict(raw_points=[]),
        'non_finite': dict(raw_points=pts(([0.1, 0.1], 1), ([math.nan, 0.1], 2))),
        'time_not_increasing': dict(raw_points=pts(([0.1, 0.1], 2), ([0.2, 0.2], 2))),
        'wrong_length': dict(raw_points=[P(positions=[0.1], time_from_start=sec)]),
        # paper_2link.urdf: +-3.14159 rad, minus reference.position_margin 0.05
        'position_limit': dict(raw_points=pts(([0.1, 0.1], 1), ([3.12, 0.0], 2))),
    }
    for kind, kw in bad.items():
        g.send(None, None, stamp_ns=0, **kw)

    def counted():
        v = g.diag()
        return int(v['trajectories_rejected']) - int(before['trajectories_rejected']) >= len(bad)

    assert g.probe.wait_for(counted, 20), g.ctrl.log()[-3000:]
    vals = g.diag()
    log = g.ctrl.log()
    for kind in bad:
        assert int(vals[f'trajectory_rejected_{kind}']) == 1, (kind, vals)
        assert log.count(f'joint_trajectory refused ({kind})') == 1, (kind, log[-3000:])
    assert int(vals['trajectories_rejected']) == len(bad)
    assert int(vals['trajectories_accepted']) == int(before['trajectories_accepted'])
    assert len(ACCEPTED.findall(log)) == n_acc
    # the motion goes on (states still answered) and the reference is unchanged: still the hold
    t_refused = g.progress_ns() + int(WINDOW * NS) + 1_000_000  # the sim is before this
    g.wait_until(t_refused * 1e-9 + 0.2)
    t, qd, qd1, _ = g.ref()
    later = t >= t_refused
    np.testing.assert_array_equal(qd[later], np.tile(held, (later.sum(), 1)))
    np.testing.assert_array_equal(qd1[later], 0.0)


def test_example_client_with_joint_names_in_another_order(graph):
    """examples/send_trajectory.py as a user runs it: joint2 first; accepted and mapped."""
    g = graph
    n_acc = len(ACCEPTED.findall(g.ctrl.log()))
    target = {'joint1': 0.22, 'joint2': -0.31}
    cmd = [
        sys.executable,
        os.path.join(ROOT, 'examples', 'send_trajectory.py'),
        '--joints',
        'joint2',
        'joint1',
        '--positions',
        str(target['joint2']),
        str(target['joint1']),
        '--time',
        '1.0',
    ]
    res = subprocess.run(cmd, env=ros_env(), cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
    t0, t_end, _ = g.accepted(n_acc + 1)
    assert g.ctrl.log().count('joint_trajectory of 1 points accepted') == 1
    assert abs(t_end - (t0 * 1e-9 + 1.0)) < 1e-3
    g.wait_until(t_end + 0.2)
    k = g.at(t0 + int(1.0 * NS))
    t, qd, qd1, _ = g.ref()
    np.testing.assert_allclose(qd[k], [target['joint1'], target['joint2']], rtol=0, atol=1e-9)
    later = t > t0 + int(1.0 * NS)
    np.testing.assert_array_equal(qd[later], np.tile([target['joint1'], target['joint2']], (later.sum(), 1)))
    te, e1 = g.err()
    w = te >= t0
    assert np.abs(e1[w]).max() < E1_BOUND


def _fill(msg, values):
    """What ``ros2 topic pub`` does with its YAML (rosidl_runtime_py.set_message_fields, not
    installed here): set the fields of ``msg`` from a dict, nested messages and sequences of
    messages included."""
    import importlib

    types = msg.get_fields_and_field_types()
    for key, value in values.items():
        assert key in types, f'{type(msg).__name__} has no field {key!r}'
        typ = types[key]
        if isinstance(value, dict):
            _fill(getattr(msg, key), value)
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            pkg, name = typ[len('sequence<') : -1].split('/')
            cls = getattr(importlib.import_module(f'{pkg}.msg'), name)
            items = []
            for v in value:
                items.append(cls())
                _fill(items[-1], v)
            setattr(msg, key, items)
        else:
            setattr(msg, key, [float(v) for v in value] if typ.startswith('sequence<double') else value)


def test_readme_command_lines_are_accepted(graph):
    """The ``ros2 topic pub --once`` lines of examples/README.md, their YAML turned into the
    message as ros2 topic pub does, published: accepted; the second replaces the first and
    passes its first waypoint."""
    import shlex

    import yaml
    from trajectory_msgs.msg import JointTrajectory

    g = graph
    text = open(os.path.join(ROOT, 'examples', 'README.md')).read()
    lines = [ln for ln in text.splitlines() if ln.startswith('ros2 topic pub --once')]
    assert len(lines) == 2, lines
    msgs = []
    for ln in lines:
        argv = shlex.split(ln)
        assert argv[4:6] == ['/controller/joint_trajectory', 'trajectory_msgs/msg/JointTrajectory']
        m = JointTrajectory()
        _fill(m, yaml.safe_load(argv[6]))
        msgs.append(m)
    assert list(msgs[0].points[0].positions) == [0.3, -0.2]
    assert msgs[0].points[0].time_from_start.sec == 2
    n_acc = len(ACCEPTED.findall(g.ctrl.log()))
    for k, m in enumerate(msgs):
        g.pub.publish(m)
        t0, t_end, retimed = g.accepted(n_acc + k + 1)
        assert not retimed
        assert abs(t_end - (t0 * 1e-9 + m.points[-1].time_from_start.sec)) < 1e-3
    first = msgs[-1].points[0]
    g.wait_until(t0 * 1e-9 + first.time_from_start.sec + 0.05)
    _check_waypoints(g, t0, [first.time_from_start.sec], [list(first.positions)])
