"""A ROS domain of its own for each test process, reserved across every process of the host.

Domains derived from the pid alone collided when two suites (or a suite and a benchmark) ran
on one machine: a second graph in the same domain is a second publisher of every topic, and
the tests then saw a stranger's sim restart, lost-state commands or a lockstep run that
followed another controller. Each candidate domain has a lock file in the temporary
directory; the first one whose lock no live process holds is taken and held until this
process exits (flock: released by the kernel, even on SIGKILL). scripts/env.sh takes its
domain from the same lock files.
"""

import fcntl
import os
import tempfile

_HELD = {}


def lock_path(domain):
    return os.path.join(tempfile.gettempdir(), f'robot_hinf_control_domain_{domain}.lock')


def reserve(first, count):
    """The first free domain of first .. first + count - 1, searched from a pid-derived start
    (so that processes started together spread out); the same process asking again for the
    same range gets the same domain. All taken: the pid-derived one, shared (said on stderr)."""
    key = (first, count)
    if key in _HELD:
        return _HELD[key][0]
    start = os.getpid() % count
    for i in range(count):
        domain = first + (start + i) % count
        f = open(lock_path(domain), 'a')
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _HELD[key] = (domain, f)
        return domain
    domain = first + start
    print(
        f'domains: all of {first}..{first + count - 1} are taken; sharing {domain}',
        file=__import__('sys').stderr,
    )
    return domain
