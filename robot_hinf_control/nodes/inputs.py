"""A received JointState against the joints a node expects: matched by name (never by index;
names not controlled are ignored), validated, and packed into the state vector of
docs/architecture.md (and back). rclpy-free: the nodes decode the bytes with
:mod:`robot_hinf_control.bag.cdr` and judge the stamp with :mod:`robot_hinf_control.control.supervisor`.
"""

import numpy as np

REJECT_KINDS = (
    'oversized',
    'malformed',
    'non_finite',
    'missing_name',
    'duplicate_name',
    'wrong_length',
    'implausible',
    'old_stamp',
    'stamp_jump',
)


def state_joint_names(model):
    from ..model.arm import JOINTS, MOTOR_JOINTS

    return JOINTS + MOTOR_JOINTS if model == 'elastic_2link' else JOINTS


def state_block(model, n):
    """Joints per block of the state vector of ``n`` joints (docs/architecture.md): the
    elastic arm's x = (ql, ql', qm, qm') has blocks of 2 (links, then motors); every other
    model's x = (q, q') is one block of all n joints (rigid two-link arm, a URDF arm)."""
    return 2 if model == 'elastic_2link' else int(n)


def pack_state(position, velocity, block=None):
    """State vector from per-joint arrays in the expected name order: blocks of ``block``
    joints (default: one block of every joint), each (positions, velocities).

    Rigid two-link arm and URDF arms: (q, q'); elastic (block 2, links then motors):
    (ql, ql', qm, qm').
    """
    n = len(position)
    if block is None or block >= n:
        return np.concatenate((position, velocity))
    out = np.empty(2 * n)
    for b in range(n // block):
        out[2 * block * b : 2 * block * b + block] = position[block * b : block * (b + 1)]
        out[2 * block * b + block : 2 * block * (b + 1)] = velocity[block * b : block * (b + 1)]
    return out


def unpack_state(x, block=None):
    """(position, velocity) per joint in the joint_states order from a state vector of
    blocks of ``block`` joints (default: one block, x = (q, q'))."""
    n = x.size // 2
    if block is None or block >= n:
        return x[:n], x[n:]
    nb = n // block
    pos = np.concatenate([x[2 * block * b : 2 * block * b + block] for b in range(nb)])
    vel = np.concatenate([x[2 * block * b + block : 2 * block * (b + 1)] for b in range(nb)])
    return pos, vel


class StateMatcher:
    """Validate a decoded JointState against the expected names (matched by name, any order).

    Names in the message that are not expected are **ignored** (a robot's
    joint_state_broadcaster publishes every joint: a gripper's fingers, a tool joint); an
    expected name that is absent is ``missing_name``, a name given twice ``duplicate_name``.
    ``ignored`` holds every name ignored so far (in the order first seen); ``on_ignored(names)``
    is called with the names ignored for the first time when a state carrying them is accepted.

    ``select(names, position, velocity, effort)`` returns ``(position, velocity, None)`` of the
    expected joints in the expected order (non-finite values there are ``non_finite``; the
    ignored joints' values and the effort field are not judged, only the arrays' lengths), or
    ``(None, None, kind)`` with kind in REJECT_KINDS
    (the form of the message; its stamp is judged by robot_hinf_control.supervisor.StampGate);
    ``why`` then details it (the missing or duplicated names). ``pack(position, velocity)`` is
    the state vector (blocks of ``block`` joints, :func:`pack_state`); ``check`` does both.
    """

    CACHE = 64  # layouts whose permutation is kept

    def __init__(self, names, block=None, on_ignored=None):
        self.names = tuple(names)
        self.block = len(self.names) if block is None else int(block)
        self._index = {n: i for i, n in enumerate(self.names)}
        self._perm_cache = {self.names: (None, ())}
        self.ignored = {}
        self._last_ignored = ()
        self.on_ignored = on_ignored
        self.why = ''

    def _perm(self, names):
        """(perm, ignored names, None) of an acceptable name list, else (None, (), kind)."""
        hit = self._perm_cache.get(names)
        if hit is not None:
            return hit[0], hit[1], None
        where = {}
        dup = []
        for i, n in enumerate(names):
            if n in where:
                dup.append(n)
            where[n] = i
        if dup:
            self.why = f'{sorted(set(dup))} given more than once'
            return None, (), 'duplicate_name'
        missing = [n for n in self.names if n not in where]
        if missing:
            self.why = f'missing {missing}'
            return None, (), 'missing_name'
        perm = np.array([where[n] for n in self.names])
        ignored = tuple(n for n in names if n not in self._index)
        if not ignored and np.array_equal(perm, np.arange(len(names))):
            perm = None
        if len(self._perm_cache) < self.CACHE:
            self._perm_cache[names] = (perm, ignored)
        return perm, ignored, None

    def select(self, names, position, velocity, effort):
        perm, ignored, kind = self._perm(names)
        if kind:
            return None, None, kind
        n = len(names)
        if position.size != n or velocity.size != n or effort.size not in (0, n):
            self.why = (
                f'{n} names, {position.size} positions, {velocity.size} velocities, {effort.size} efforts'
            )
            return None, None, 'wrong_length'
        if perm is not None:
            position = position[perm]
            velocity = velocity[perm]
        # effort is not read: only its length is checked (ros2_control's joint_state_broadcaster
        # fills NaN in for a joint without an effort state interface)
        if not (np.isfinite(position).all() and np.isfinite(velocity).all()):
            self.why = ''
            return None, None, 'non_finite'
        if ignored and ignored is not self._last_ignored:
            self._last_ignored = ignored
            new = [n for n in ignored if n not in self.ignored]
            if new:
                self.ignored.update(dict.fromkeys(new))
                if self.on_ignored is not None:
                    self.on_ignored(new)
        return position, velocity, None

    def pack(self, position, velocity):
        return pack_state(position, velocity, self.block)

    def check(self, names, position, velocity, effort):
        """``(x, None)`` or ``(None, kind)``: :meth:`select` then :meth:`pack`."""
        pos, vel, kind = self.select(names, position, velocity, effort)
        if kind:
            return None, kind
        return self.pack(pos, vel), None
