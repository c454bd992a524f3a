"""The process of a fast-loop node: ``run_node`` (its ``main``: usage, the params files, rclpy,
the stop signals, the DDS teardown), the stop flag its loop checks, the flush of the last samples.
"""

import time

import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from .parameters import check_params_files
from .scheduling import reduce_timer_slack


_STOP = []  # the signal that asked the process to stop (run_node's handler), if any


def ok(node):
    """The loop goes on: no stop signal yet and the context is up."""
    return not _STOP and rclpy.ok(context=node.context)


def stop_signalled():
    """A SIGINT/SIGTERM came (run_node then flushes the node's outputs itself)."""
    return bool(_STOP)


def flush_publishers(node, publishers, timeout):
    """Before the node goes away: wait (at most ``timeout`` s in all) until every reliable
    subscriber has acknowledged every sample, so a slower recorder gets the last ones."""
    from rclpy.duration import Duration

    end = time.monotonic() + timeout
    for pub in publishers:
        left = max(end - time.monotonic(), 0.0)
        try:
            if not pub.wait_for_all_acked(Duration(seconds=left)):
                node.get_logger().warning(f'{pub.topic_name}: not every sample acknowledged')
        except Exception:  # noqa: BLE001 - best effort at shutdown
            return


TEARDOWN_S = 10.0  # run_node: the longest the DDS teardown may take after the loop ended


def run_node(make_node, name, args=None):
    """The ``main`` of a fast-loop node: init, build, run its loop, exit 0 on SIGINT/SIGTERM.

    ``make_node()`` raising ValueError (GainError, a parameter outside the table) is an
    invalid configuration: one line on stderr, exit code 1, no traceback.
    ``-h`` / ``--help`` before any ``--ros-args``: usage (nodes/usage.py), exit 0, no node.
    """
    import sys

    rc = _before_init(name, args)
    if rc is not None:
        return rc

    # before the DDS participant exists: the graph's discovery and heartbeat settings, so a
    # node started by hand performs as under run_experiment (an explicit user profile wins)
    from ..launch import apply_dds_profile

    profile, ours = apply_dds_profile()

    from rclpy.executors import ExternalShutdownException

    if not _init(name, args):
        return 1
    running = {}  # 'node', 'executor': what a signal wakes and the teardown destroys
    _handle_signals(running)
    try:
        from rclpy.exceptions import ParameterException

        try:
            running['node'] = make_node()
        except (ValueError, ParameterException) as exc:
            print(f'{name}: invalid configuration: {exc}', file=sys.stderr)
            return 1
        _run(running, profile, ours)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001 - a publish racing the signal handler's shutdown
        if rclpy.ok():
            raise
    finally:
        _teardown(running.get('executor'), running.get('node'))
    return 0


def _before_init(name, args):
    """The exit code when the process ends before rclpy: 0 after the usage text, 1 for a
    params file whose structure is wrong; None to go on."""
    import sys
    from .usage import handle_help

    if handle_help(name, args):
        return 0
    try:
        check_params_files(sys.argv[1:] if args is None else list(args))
    except ValueError as exc:
        print(f'{name}: invalid configuration: {exc}', file=sys.stderr)
        return 1
    return None


def _init(name, args):
    """rclpy.init without rclpy's signal handlers; False (one line on stderr) if rcl refuses
    the arguments."""
    import sys
    from rclpy.signals import SignalHandlerOptions

    # own SIGINT/SIGTERM handlers: a flag the loops check (within 20 ms), so that a node can
    # finish cleanly (e.g. the controller lets a lagging recorder acknowledge its last
    # samples) instead of rclpy shutting its context down under it
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except _rclpy.RCLError as exc:  # e.g. a params file rcl cannot parse (YAML aliases)
        print(f'{name}: invalid configuration: ' + ' '.join(str(exc).split()), file=sys.stderr)
        return False
    return True


def _handle_signals(running):
    """SIGINT/SIGTERM set the stop flag and wake the loop of ``running['node']``."""
    import signal

    def on_signal(signum, _frame):
        _STOP.append(signum)
        loop = getattr(running.get('node'), 'loop', None)
        if loop is not None:
            loop.wake()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)


def _run(running, profile, ours):
    """The node built: its executor, then its loop until it ends; a stopped node flushes."""
    import gc
    from rclpy.executors import SingleThreadedExecutor

    node = running['node']
    if profile:
        node.get_logger().info(
            f"Fast DDS profile {profile} ({'0.25 s announcements, 0.1 s heartbeats' if ours else 'yours'})"
        )
    executor = running['executor'] = SingleThreadedExecutor()
    executor.add_node(node)
    reduce_timer_slack()
    gc.collect()
    gc.freeze()  # start-up objects leave the collector: no long gen-2 pauses in the loop
    node.run(executor)
    if _STOP and hasattr(node, 'flush_outputs'):
        node.flush_outputs()


def _teardown(executor, node):
    """Signals ignored from now on; the executor, the node and rclpy shut down."""
    import os
    import signal
    import threading

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    # a node told to stop stops: the loop has ended and its last messages are flushed, so
    # if tearing down the DDS entities hangs (seen once in a while after a run with a
    # recorder: the process never exited), leave after TEARDOWN_S anyway
    guard = threading.Timer(TEARDOWN_S, lambda: os._exit(0))
    guard.daemon = True
    guard.start()
    if executor is not None:
        executor.shutdown(timeout_sec=0.1)
    if node is not None:
        node.destroy_node()
    rclpy.try_shutdown()
    guard.cancel()
