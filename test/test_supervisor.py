"""The realtime loop's pure pieces: the stamp gate and plausibility (supervisor.py), the effort
limits (model.limits: saturate / effort_limits / combined_limits) and the stamped effort_commands codec
(bag.cdr.CommandEncoder / decode_command) against rclpy's own deserializer."""

import numpy as np
import pytest

from robot_hinf_control.bag import cdr
from robot_hinf_control.model.limits import combined_limits, effort_limits, saturate
from robot_hinf_control.control.supervisor import Plausibility, StampGate, format_stamp

MS = 1_000_000
S = 1_000_000_000


def gate(**kw):
    kw.setdefault('max_jump_s', 0.02)
    return StampGate(**kw)


def feed(g, t_ns, wall):
    """What the controller does with one state: classify, then act on the verdict."""
    v = g.classify(t_ns, wall)
    if v == 'ok':
        g.accept(t_ns, wall)
    elif v == 'restart':
        g.start_timeline(t_ns, wall)
    elif v == 'revert':
        g.revert(t_ns, wall)
    return v


def run_timeline(g, t0_ns, n, period_ns=MS, wall0=0.0):
    """n states period_ns apart, wall clock advancing with the stamps; their verdicts."""
    return [feed(g, t0_ns + k * period_ns, wall0 + k * period_ns * 1e-9) for k in range(n)]


# ----------------------------------------------------------------------------- StampGate
def test_first_state_is_ok_and_consecutive_states_are_ok():
    g = gate()
    assert g.last_ns is None and not g.provisional
    assert g.classify(123_456_789, 5.0) == 'ok'  # any stamp opens the timeline
    g.accept(123_456_789, 5.0)
    assert (g.last_ns, g.last_wall) == (123_456_789, 5.0)
    assert run_timeline(g, 123_456_789 + MS, 100, wall0=5.001) == ['ok'] * 100
    assert g.last_ns == 123_456_789 + 100 * MS
    assert not g.provisional


def test_far_future_stamps_are_rejected_and_do_not_poison_the_timeline():
    g = gate()
    assert run_timeline(g, 0, 1001) == ['ok'] * 1001  # up to t = 1 s, wall 1 s
    last = g.last_ns
    assert last == S
    far = [(2**31 - 1) * S, (2**31 - 1) * S + 999_999_999, last + 10**6 * S]
    for t in far:
        assert g.classify(t, 1.0) == 'stamp_jump'
        assert g.last_ns == last and g.last_wall == 1.0  # nothing moved
    # repeating the same far-future stamp (a stuck forger) is not a consistent run: no rebase
    for _ in range(100):
        assert feed(g, (2**31 - 1) * S, 1.0) == 'stamp_jump'
    # the next ordinary state is accepted, and the timeline continues
    assert feed(g, last + MS, 1.001) == 'ok'
    assert g.last_ns == last + MS
    assert run_timeline(g, last + 2 * MS, 10, wall0=1.002) == ['ok'] * 10


def test_gap_allowance_grows_with_wall_time():
    # max_jump 20 ms + 2 x wall time: a 100 ms gap needs 40 ms of wall time
    g = gate()
    g.accept(S, 0.0)
    gap = 100 * MS
    assert g.classify(S + gap, 0.0) == 'stamp_jump'
    assert g.classify(S + gap, 0.0399) == 'stamp_jump'
    assert g.classify(S + gap, 0.0401) == 'ok'
    assert g.classify(S + gap, 0.1) == 'ok'  # 100 ms of wall time: accepted
    assert g.classify(S + 20 * MS, 0.0) == 'ok'  # within max_jump, no wall time
    assert g.classify(S + 20 * MS + 1, 0.0) == 'stamp_jump'
    # a clock that went backwards never shrinks the allowance below max_jump
    assert g.classify(S + 20 * MS, -5.0) == 'ok'
    # wall_factor 1 (a sim no faster than the wall clock): 80 ms of wall time needed
    g1 = gate(wall_factor=1.0)
    g1.accept(S, 0.0)
    assert g1.classify(S + gap, 0.0799) == 'stamp_jump'
    assert g1.classify(S + gap, 0.0801) == 'ok'
    # a controller that stalled 100 ms meets the state 100 ms ahead and accepts it
    g2 = gate()
    run_timeline(g2, 0, 10)
    assert feed(g2, 9 * MS + gap, 9e-3 + 0.1) == 'ok'


def test_old_and_duplicate_stamps():
    g = gate()
    run_timeline(g, S, 5)
    last = g.last_ns
    assert g.classify(last, 0.004) == 'old_stamp'  # duplicate
    assert g.classify(last - MS, 0.004) == 'old_stamp'  # late copy
    assert g.classify(S // 2, 0.004) == 'old_stamp'
    assert g.classify(20 * MS + 1, 0.004) == 'old_stamp'  # just beyond a timeline start
    assert g.last_ns == last


def test_stamp_back_to_zero_is_a_restart_then_a_new_timeline():
    g = gate()
    run_timeline(g, 0, 5001)  # t = 0 .. 5 s
    assert g.last_ns == 5 * S
    assert g.classify(0, 5.001) == 'restart'
    assert g.classify(20 * MS, 5.001) == 'restart'  # the start of a timeline: <= max_jump
    g.start_timeline(0, 5.001)
    assert g.provisional and g.last_ns == 0
    assert run_timeline(g, MS, 10, wall0=5.002) == ['ok'] * 10
    assert g.provisional  # 10 < confirm_after = 50


def test_old_timeline_while_provisional_is_a_revert():
    g = gate(restart_holdoff_s=0.0)  # (the holdoff has its own test)
    run_timeline(g, 0, 5001)
    assert feed(g, 0, 5.001) == 'restart'  # one stray stamp-0 message
    assert feed(g, MS, 5.002) == 'ok'  # (a lockstep sim would continue)
    v = g.classify(5 * S + MS, 5.003)
    assert v == 'revert'
    g.revert(5 * S + MS, 5.003)
    assert not g.provisional and g.last_ns == 5 * S + MS
    assert run_timeline(g, 5 * S + 2 * MS, 5, wall0=5.004) == ['ok'] * 5
    # the stray timeline is now old
    assert g.classify(2 * MS, 5.01) == 'restart'  # still a timeline start
    assert g.classify(30 * MS, 5.01) == 'old_stamp'


def test_restart_is_final_after_confirm_after_states():
    g = gate(confirm_after=50)
    run_timeline(g, 0, 5001)
    assert feed(g, 0, 5.001) == 'restart'
    assert run_timeline(g, MS, 49, wall0=5.002) == ['ok'] * 49
    assert g.provisional
    assert g.classify(5 * S + MS, 5.051) == 'revert'  # still revertible after 49
    assert feed(g, 50 * MS, 5.051) == 'ok'  # the 50th accepted state
    assert not g.provisional
    for t in (5 * S + MS, 5 * S + 2 * MS, 6 * S):
        assert g.classify(t, 5.052) == 'stamp_jump'
    assert feed(g, 51 * MS, 5.052) == 'ok'


def test_a_second_restart_while_provisional_keeps_the_first_old_timeline():
    g = gate(restart_holdoff_s=0.0)
    run_timeline(g, 0, 5001)
    assert feed(g, 0, 5.001) == 'restart'
    run_timeline(g, MS, 10, wall0=5.002)
    assert feed(g, 0, 5.02) == 'restart'
    assert g.provisional
    assert feed(g, 5 * S + MS, 5.021) == 'revert'
    assert g.last_ns == 5 * S + MS


def test_a_flood_of_stamp_zero_states_restarts_at_most_once_per_holdoff():
    """5 k/s stamp-0 states interleaved with the real 1 kHz stream for 2 s: before, 3623 of
    4231 were taken for sim restarts; now one restart per second at most, each reverted by the
    real stream (so the estimates are restored each time)."""
    g = gate(restart_holdoff_s=1.0)
    run_timeline(g, 0, 5001)
    verdicts = []
    for k in range(2000):  # the real stream goes on at 1 kHz
        t_real = 5 * S + (k + 1) * MS
        wall = 5.0 + (k + 1) * 1e-3
        for j in range(5):  # and 5 stamp-0 states between two real ones
            verdicts.append(feed(g, 0, wall - 1e-4 * (5 - j)))
        assert feed(g, t_real, wall) in ('ok', 'revert')
    restarts = verdicts.count('restart')
    assert 1 <= restarts <= 2, restarts
    assert verdicts.count('old_stamp') == len(verdicts) - restarts
    assert g.last_ns == 5 * S + 2000 * MS and not g.provisional


def test_stream_lock_keeps_the_first_publisher_and_hands_over_after_silence():
    """A second publisher (its own sequence numbers, 88 per second, as the spoof of the issue)
    never displaces the locked 1 kHz stream; after the locked stream stops for handover_s a
    new one (a restarted driver, numbering from 1) is followed."""
    from robot_hinf_control.control.supervisor import StreamLock

    lock = StreamLock(max_gap=1000, handover_s=0.5)
    real_seq, spoof_seq = 10_000, 1
    out = {'locked': 0, 'foreign': 0, 'handover': 0}
    wall = 0.0
    for k in range(5000):
        wall += 1e-3
        real_seq += 1
        out[lock.classify(real_seq, wall)] += 1
        if k % 11 == 0:
            spoof_seq += 1
            assert lock.classify(spoof_seq, wall + 1e-4) == 'foreign'
    assert out == {'locked': 5000, 'foreign': 0, 'handover': 0}
    # lost samples (gaps up to max_gap) still continue the stream
    real_seq += 700
    assert lock.classify(real_seq, wall + 0.7) == 'locked'
    # a restarted driver: numbering from 1; foreign while the old stream is recent
    assert lock.classify(1, wall + 0.8) == 'foreign'
    assert lock.classify(2, wall + 0.7 + 0.51) == 'handover'
    assert lock.classify(3, wall + 1.3) == 'locked'
    assert lock.classify(real_seq + 1, wall + 1.3) == 'foreign'  # the old one is gone
    assert lock.handovers == 1
    assert lock.classify(None, wall) == 'locked'  # no numbers: no lock


def test_a_peer_switching_to_the_wall_clock_is_rebased():
    g = gate(rebase_after=20)
    run_timeline(g, 0, 1001)  # sim time up to 1 s
    wall0 = 1.7e18
    verdicts = [feed(g, int(wall0) + k * MS, 1.001 + k * 1e-3) for k in range(25)]
    assert verdicts == ['stamp_jump'] * 19 + ['restart'] + ['ok'] * 5
    assert g.last_ns == int(wall0) + 24 * MS
    assert g.provisional
    # and back from a wall clock to sim time (the other direction: old_stamp)
    g = gate(rebase_after=20)
    run_timeline(g, int(wall0), 100)
    verdicts = [feed(g, 100 * S + k * MS, 0.1 + k * 1e-3) for k in range(22)]
    assert verdicts == ['old_stamp'] * 19 + ['restart'] + ['ok'] * 2


def test_an_accepted_state_breaks_the_rebase_run():
    g = gate(rebase_after=20)
    run_timeline(g, 0, 101)
    t_sim = 100 * MS
    out = []
    for k in range(60):  # forged run interleaved with the sim
        out.append(feed(g, int(1.7e18) + k * MS, 0.101 + k * 1e-3))
        if k % 10 == 9:
            t_sim += MS
            assert feed(g, t_sim, 0.101 + k * 1e-3) == 'ok'
    assert set(out) == {'stamp_jump'}


def test_a_junk_stream_never_rebases():
    rng = np.random.default_rng(7)
    g = gate(rebase_after=20)
    run_timeline(g, 0, 1001)
    last = g.last_ns
    junk = rng.integers(100 * MS, 2**62, size=20000)
    verdicts = {feed(g, int(t), 1.0 + 1e-3 * i) for i, t in enumerate(junk)}
    assert verdicts <= {'stamp_jump', 'old_stamp'}
    assert g.last_ns == last and not g.provisional


def test_reset_forgets_the_timeline():
    g = gate()
    run_timeline(g, 0, 10)
    feed(g, 0, 0.02)
    g.reset()
    assert g.last_ns is None and not g.provisional
    assert g.classify(7 * S, 0.0) == 'ok'


# -------------------------------------------------------------------------- Plausibility
def _jittery_arrivals(rate_hz, seconds, seed, stall_every=None):
    """A driver stamping with its wall clock (epoch, about 1.8e9 s) at rate_hz, as `ros2
    topic pub -r` with `stamp: now` or a ros2_control loop does: it takes the stamp, then
    sends. One send in 50 is held up 5-40 ms after its stamp was taken (a busy machine), and
    the driver's next tick comes after it (its stamp then lies several periods later while
    it arrives one period after the late one). Delivery adds 0.1 ms + exponential(0.5 ms), in
    order; optionally the receiver stalls 150 ms every ``stall_every`` s (a burst follows).
    Returns (stamps_ns, arrival wall times [s] on the receiver's monotonic clock, unrelated to
    the driver's)."""
    rng = np.random.default_rng(seed)
    period = 1.0 / rate_hz
    stamps, sends = [], []
    t = 0.0
    while t < seconds:
        stamp = t + rng.normal(0.0, 0.03 * period)
        hold = rng.uniform(5e-3, 40e-3) if rng.random() < 0.02 else 0.0
        stamps.append(stamp)
        sends.append(stamp + hold)
        t = max(t + period, stamp + hold + 0.2 * period)
    stamps = 1_797_895_680 * S + np.round(np.array(stamps) * 1e9).astype(np.int64)
    stamps = np.maximum.accumulate(stamps + np.arange(stamps.size))  # a driver's stamps increase
    arrive = 500.0 + np.array(sends) + 1e-4 + rng.exponential(5e-4, stamps.size)
    if stall_every:
        for t0 in np.arange(stall_every, seconds, stall_every):
            blocked = (arrive > 500.0 + t0) & (arrive < 500.0 + t0 + 0.15)
            arrive[blocked] = 500.0 + t0 + 0.15
    # one DDS writer's samples arrive in order (reliable or best effort, one stream)
    return stamps, np.maximum.accumulate(arrive)


@pytest.mark.parametrize('rate_hz', [100.0, 1000.0])
def test_wall_clock_stamps_with_jitter_are_all_accepted(rate_hz):
    """Delivery jitter never trips the gate: the lead offset is the least-delayed state's.
    Before, 83 of 5487 such states at 100 Hz were stamp_jump and a run of them a false restart."""
    stamps, arrive = _jittery_arrivals(rate_hz, 20.0, seed=int(rate_hz), stall_every=4.0)
    g = gate()
    verdicts = [feed(g, int(t), float(w)) for t, w in zip(stamps, arrive)]
    kinds = {v: verdicts.count(v) for v in set(verdicts)}
    assert kinds == {'ok': len(verdicts)}, kinds


def test_lead_offset_still_rejects_a_far_future_stamp_and_a_forward_spoof():
    stamps, arrive = _jittery_arrivals(100.0, 2.0, seed=3)
    g = gate()
    for t, w in zip(stamps, arrive):
        feed(g, int(t), float(w))
    last_t, last_w = int(stamps[-1]), float(arrive[-1])
    assert g.classify(last_t + 3600 * S, last_w + 0.01) == 'stamp_jump'
    # 1 s ahead of the clock relation, 10 ms of wall time later: not a jitter
    assert g.classify(last_t + S, last_w + 0.01) == 'stamp_jump'
    # the next regular state is fine
    assert g.classify(last_t + 10 * MS, last_w + 0.01) == 'ok'


def test_a_state_queued_across_a_receiver_stall_does_not_make_the_next_a_jump():
    """The controller stops for 3 s (SIGSTOP); the state queued before the stall is taken at
    the resume's wall time, then the live ones: every one ok."""
    g = gate()
    run_timeline(g, 5 * S, 1000, wall0=100.0)  # 1 kHz, wall advancing with stamps
    t_q = 5 * S + 1000 * MS  # queued just before the stall
    assert feed(g, t_q, 104.0) == 'ok'  # taken 3 s late
    assert feed(g, 5 * S + 4000 * MS, 104.0005) == 'ok'  # the live state, 3 s further
    assert feed(g, 5 * S + 4001 * MS, 104.0015) == 'ok'


def test_format_stamp_shows_every_nanosecond():
    assert format_stamp(1_797_895_680_123_456_789) == '1797895680.123456789 s'
    assert format_stamp(1_797_895_680_128_456_789) != format_stamp(1_797_895_680_123_456_789)
    assert format_stamp(-1) == '-0.000000001 s'
    assert format_stamp(None) == 'none'


def test_plausibility_bounds():
    p = Plausibility(20.0, 50.0)
    assert p.check(np.array([20.0, -20.0]), np.array([50.0, -50.0])) is None  # bounds inclusive
    why = p.check(np.array([0.0, -20.5]), np.array([0.0, 0.0]))
    assert why == '|position| = 20.5 rad > position_bound 20'
    why = p.check(np.array([0.0, 0.0]), np.array([-1e6, 3.0]))
    assert why == '|velocity| = 1e+06 rad/s > velocity_bound 50'
    # position is checked first
    assert p.check(np.array([1e6]), np.array([1e6])).startswith('|position| = 1e+06')
    assert p.check(np.zeros(0), np.zeros(0)) is None
    # 0 disables that check, only that one
    assert Plausibility(0, 50.0).check(np.array([1e300]), np.array([1.0])) is None
    assert Plausibility(0, 50.0).check(np.array([1.0]), np.array([51.0])) is not None
    assert Plausibility(20.0, 0).check(np.array([1.0]), np.array([1e300])) is None
    assert Plausibility(20.0, 0).check(np.array([21.0]), np.array([0.0])) is not None
    assert Plausibility(0, 0).check(np.array([1e300]), np.array([-1e300])) is None


# ------------------------------------------------------------------------- effort limits
def test_saturate_per_joint_counts_clipped_entries():
    u = np.array([5.0, -5.0])
    assert saturate(u, np.array([3.0, 4.0])) == 2
    assert u.tolist() == [3.0, -4.0]
    u = np.array([2.0, -200.0])
    assert saturate(u, np.array([3.0, 0.0])) == 0  # 0 = joint unlimited
    assert u.tolist() == [2.0, -200.0]
    u = np.array([3.0, -3.0])
    assert saturate(u, np.array([3.0, 3.0])) == 0  # at the limit: not clipped
    u = np.array([-7.0, 9.0])
    assert saturate(u, np.array([0.0, 2.5])) == 1
    assert u.tolist() == [-7.0, 2.5]


def test_effort_limits_and_combined_limits():
    assert effort_limits(300.0).tolist() == [300.0, 300.0]
    assert effort_limits([300.0]).tolist() == [300.0, 300.0]
    assert effort_limits([300.0, 150.0]).tolist() == [300.0, 150.0]
    assert effort_limits([0.0, 5.0]).tolist() == [0.0, 5.0]
    assert effort_limits(7, n=4).tolist() == [7.0] * 4
    assert effort_limits((1, 2, 3), n=3).dtype == np.float64
    for bad in ([1.0, 2.0, 3.0], [], [-1.0], [1.0, -2.0], [np.nan], [np.inf, 1.0]):
        with pytest.raises(ValueError, match='effort_limit needs 1 or 2 non-negative values'):
            effort_limits(bad)
    with pytest.raises(ValueError, match='sim.effort_limit needs'):
        effort_limits([1, 2, 3], name='sim.effort_limit')
    # the tighter positive limit acts; zero = that side does not limit
    assert combined_limits([300.0, 150.0], [200.0, 0.0]).tolist() == [200.0, 150.0]
    assert combined_limits([0.0, 0.0], [200.0, 5.0]).tolist() == [200.0, 5.0]
    assert combined_limits([0.0, 10.0], [0.0, 20.0]).tolist() == [0.0, 10.0]
    assert combined_limits([1.0, 2.0], [1.0, 2.0]).tolist() == [1.0, 2.0]


# ----------------------------------------------------------------------- stamped commands
def _ros_decode(payload):
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray

    return deserialize_message(payload, Float64MultiArray)


@pytest.mark.parametrize('n', [1, 2, 3, 7])
def test_command_encoder_round_trip_through_rclpy(n):
    enc = cdr.CommandEncoder(n)
    rng = np.random.default_rng(n)
    stamps = [0, 1, 999_999_999, 1_234_567_890_123, (2**31 - 1) * S + 999_999_999, 2**63 - 1, -1]
    lengths = set()
    for t in stamps:
        vals = rng.normal(size=n) * 100
        b = enc.encode(t, vals)
        lengths.add(len(b))
        msg = _ros_decode(b)
        assert len(msg.layout.dim) == 1
        d = msg.layout.dim[0]
        assert d.label == f'stamp_ns:{t:019d}'
        assert len(d.label) == len('stamp_ns:') + 19
        assert (d.size, d.stride, msg.layout.data_offset) == (n, n, 0)
        assert np.array(msg.data).tobytes() == vals.astype('<f8').tobytes()
        data, answered = cdr.decode_command(b)
        assert answered == t
        assert data.tobytes() == vals.tobytes()
        # the float64-only decoder ignores the layout
        assert cdr.decode_float64_multiarray(b).tobytes() == vals.tobytes()
    assert lengths == {enc.length}
    # the vectorized stamp parser of the bag reader
    mat = np.frombuffer(b''.join(enc.encode(t, np.zeros(n)) for t in stamps), dtype=np.uint8).reshape(
        len(stamps), -1
    )
    assert enc.stamps(mat).tolist() == stamps
    assert enc.matches(mat).all()


def test_command_encoder_negative_stamps():
    enc = cdr.CommandEncoder(2)
    for t in (-1, -5, -(10**18) + 1):
        data, answered = cdr.decode_command(enc.encode(t, [1.0, 2.0]))
        assert answered == t and data.tolist() == [1.0, 2.0]
        assert _ros_decode(enc.encode(t, [1.0, 2.0])).layout.dim[0].label == f'stamp_ns:{t:019d}'
    # a stamp that does not fit the 19 characters must not claim to answer state 0: it
    # answers no state (-1), like the watchdog's commands
    for t in (-(10**18), -(2**63), -(2**31) * S):
        b = enc.encode(t, [1.0, 2.0])
        assert len(b) == enc.length
        assert cdr.decode_command(b)[1] == -1
        mat = np.frombuffer(b, dtype=np.uint8)[None, :]
        assert enc.stamps(mat).tolist() == [-1]


def test_unstamped_payloads_answer_nothing():
    for vals in ([1.5, -2.5], [1.0, 2.0, 3.0], [], [4.0]):
        b = cdr.encode_float64_multiarray(np.asarray(vals, dtype=float))
        data, answered = cdr.decode_command(b)
        assert answered is None
        assert data.tolist() == vals
        msg = _ros_decode(b)
        assert len(msg.layout.dim) == 0 and list(msg.data) == vals


def test_command_payloads_decode_from_rclpy_serialized_messages():
    """rclpy may append bytes; a command serialized by rclpy with our label decodes too, and a
    different first label answers nothing."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    m = Float64MultiArray()
    m.layout.dim = [MultiArrayDimension(label='stamp_ns:42', size=2, stride=2)]
    m.data = [3.0, -4.0]
    data, answered = cdr.decode_command(serialize_message(m))
    assert answered == 42 and data.tolist() == [3.0, -4.0]
    m.layout.dim = [MultiArrayDimension(label='joints', size=2, stride=2)]
    data, answered = cdr.decode_command(serialize_message(m))
    assert answered is None and data.tolist() == [3.0, -4.0]
    m.layout.dim = [MultiArrayDimension(label='stamp_ns:12x', size=2, stride=2)]
    with pytest.raises(cdr.CdrError, match='stamp_ns'):
        cdr.decode_command(serialize_message(m))


def test_truncated_command_payloads_are_cdr_errors():
    b = cdr.CommandEncoder(2).encode(5, [1.0, 2.0])
    for cut in (3, 8, 20, len(b) - 1):
        with pytest.raises(cdr.CdrError):
            cdr.decode_command(b[:cut])
