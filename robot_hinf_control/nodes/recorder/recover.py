"""``bag_recorder --recover BAG [BAG ...]``: finalize the bags of a killed recorder
(robot_hinf_control.bag.recover_bag), refusing one whose recorder still runs.
"""

import os
import sys

import yaml


def recover_main(argv):
    """``bag_recorder --recover BAG [BAG ...]``: finalize bags whose recorder was killed."""
    from ...bag import BagReadError, recover_bag

    if not argv:
        print('usage: bag_recorder --recover BAG [BAG ...]', file=sys.stderr)
        return 2
    rc = 0
    for folder in argv:
        ready = os.path.join(folder, '.ready')
        pid = _ready_pid(ready)
        if pid is not None and _alive(pid):
            print(
                f'bag_recorder: cannot recover {folder}: its recorder (pid {pid}) is still recording',
                file=sys.stderr,
            )
            rc = 1
            continue
        try:
            md = recover_bag(folder)
        except (BagReadError, OSError, ValueError) as exc:
            print(f'bag_recorder: cannot recover {folder}: {exc}', file=sys.stderr)
            rc = 1
            continue
        try:
            os.remove(ready)  # the marker of a live recorder, whose process is gone
        except OSError:
            pass
        lost = _lost_total(md)
        print(
            f'{folder}: recovered, {md.get("message_count", "?")} messages'
            + (f'; {lost} samples lost while recording (recorder_losses)' if lost else '')
        )
    return rc


def _ready_pid(path):
    try:
        with open(path) as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def _alive(pid):
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie (killed, not yet reaped) records nothing
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except (OSError, IndexError):
        return True


def _lost_total(md):
    try:
        losses = yaml.safe_load((md.get('custom_data') or {}).get('recorder_losses') or '{}')
        return sum(int(v.get('lost', 0)) for v in losses.values())
    except (yaml.YAMLError, AttributeError, TypeError, ValueError):
        return 0
