"""``--help`` / ``-h`` of the node executables (sim_node, controller_node, bag_recorder).

rclpy-free on purpose: ``usage_requested`` and ``print_usage`` run before ``rclpy.init``, so a
help request never starts a node, never joins the DDS graph and never creates a bag folder.
The parameter list is rendered from the declarative table ``robot_hinf_control.params``
(``TABLES[node]``), the one source of the declarations and of the README's tables.

Only the arguments before the first ``--ros-args`` count: ``--ros-args -p name:=--help`` or a
remapping that happens to contain ``-h`` is left to rclpy.
"""

from __future__ import annotations

import sys

from .. import params as P

HELP_FLAGS = ('-h', '--help')

# node name -> (executable, one-line summary, subscribes, publishes); the README's node table
NODES = {
    'sim': (
        'sim_node',
        'the simulated rigid or elastic two-link arm (plant of robot_hinf_control.model.plant)',
        ['effort_commands (std_msgs/Float64MultiArray)'],
        [
            'joint_states (sensor_msgs/JointState)',
            'disturbance (sensor_msgs/JointState)',
            'sim/true_parameters (sensor_msgs/JointState, transient-local)',
            '/clock (rosgraph_msgs/Clock, if publish_clock)',
            '/diagnostics (diagnostic_msgs/DiagnosticArray, about 1 Hz)',
        ],
    ),
    'controller': (
        'controller_node',
        'the adaptive nonlinear H-infinity controller (Theorem 1 / 2) and its baselines',
        ['joint_states (sensor_msgs/JointState)'],
        [
            'effort_commands (std_msgs/Float64MultiArray)',
            'controller/parameter_estimates (sensor_msgs/JointState)',
            'controller/reference (sensor_msgs/JointState)',
            'controller/tracking_error (sensor_msgs/JointState)',
            '/diagnostics (diagnostic_msgs/DiagnosticArray, about 1 Hz)',
            'service ~/reset (std_srvs/Trigger)',
        ],
    ),
    'recorder': (
        'bag_recorder',
        'records the contract topics into a rosbag2 (Jazzy) MCAP bag folder',
        [
            'joint_states, effort_commands, disturbance, sim/true_parameters, '
            'controller/parameter_estimates, controller/reference, controller/tracking_error, '
            '/diagnostics, /clock, /parameter_events (raw bytes; or the `topics` parameter)'
        ],
        [
            'the bag folder <output>/ (<name>_0.mcap, metadata.yaml); reads the parameters of '
            'the sim and controller nodes into custom_data'
        ],
    ),
}


def usage_requested(argv) -> bool:
    """True if ``-h`` / ``--help`` is among the arguments before the first ``--ros-args``."""
    for a in argv:
        if a == '--ros-args':
            return False
        if a in HELP_FLAGS:
            return True
    return False


def _range(p) -> str:
    if p.choices:
        return ' | '.join(p.choices)
    if p.lo is None and p.hi is None:
        return ''
    lo = '-inf' if p.lo is None else p.lo
    hi = 'inf' if p.hi is None else p.hi
    return f'[{lo}, {hi}]'


def _default(p) -> str:
    d = p.default
    if isinstance(d, bool):
        return 'true' if d else 'false'
    if isinstance(d, str):
        return repr(d) if d == '' else d
    if isinstance(d, (list, tuple)):
        return '[' + ', '.join(str(x) for x in d) + ']'
    return str(d)


def parameter_lines(node: str) -> list[str]:
    """One block per parameter of ``params.TABLES[node]``: name, type, default, range, live or
    read-only, description."""
    out = []
    for p in P.TABLES[node]:
        rng = _range(p)
        head = f'  {p.name} ({p.type}, default {_default(p)}'
        head += f', range {rng}' if rng else ''
        head += ', read-only)' if p.read_only else ', live)'
        out.append(head)
        out.append(f'      {p.description}')
    return out


def usage_text(node: str) -> str:
    exe, summary, subs, pubs = NODES[node]
    example = {'sim': 'mode:=lockstep', 'controller': 'gamma:=0.3', 'recorder': 'output:=bags/manual'}[node]
    lines = [
        f'usage: {exe} [-h|--help] [--ros-args [-p NAME:=VALUE ...] [--params-file FILE] [-r FROM:=TO ...]]',
        '',
        f'{exe} (ROS 2 node `{node}`): {summary}.',
        '',
        'Parameters are passed as ROS arguments after --ros-args:',
        f'  {exe} --ros-args -p {example}',
        f'  {exe} --ros-args --params-file config/paper_rigid.yaml   '
        f'(section `{node}:` / `/**:` with ros__parameters)',
        *(
            [
                '"live" parameters can also be changed while running (ros2 param set '
                f'/{node} NAME VALUE); read-only ones only at start.'
            ]
            if any(not p.read_only for p in P.TABLES[node])
            else ['Every parameter is read-only: it is read once at start.']
        ),
        '',
        'topics (relative names: namespaces and remapping apply):',
        '  subscribes: ' + ('\n              '.join(subs)),
        ('  writes:     ' if node == 'recorder' else '  publishes:  ') + ('\n              '.join(pubs)),
        '',
        f'parameters ({len(P.TABLES[node])}):',
        *parameter_lines(node),
        '',
        'Full documentation: README.md (sections "The nodes" and "Parameters") and the '
        'interface contract docs/interfaces.md (topics, parameters, bag format).',
    ]
    return '\n'.join(lines) + '\n'


def print_usage(node: str, file=None) -> None:
    (file or sys.stdout).write(usage_text(node))


def handle_help(node: str, args=None) -> bool:
    """If help was asked for (in ``args``, else ``sys.argv[1:]``), print the usage of ``node``
    and return True (the caller exits 0 without initializing rclpy)."""
    argv = sys.argv[1:] if args is None else list(args)
    if not usage_requested(argv):
        return False
    print_usage(node)
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        pass
    return True
