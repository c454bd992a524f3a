"""``ros2 launch robot_hinf_control graph.launch.py [config:=paper_rigid.yaml] [namespace:=/arm1]
[duration:=10.0] [output:=bags/run1]``: the experiment graph the ROS way.

The three nodes in the order run_experiment (robot_hinf_control.launch.run_graph) starts them:
the recorder; the controller once the recorder logs ``recorder ready``; the sim once the
controller logs ``controller ready`` (kernels loaded: the sim never runs open loop while the
controller is still loading). Each gets the config as its ``--params-file`` (sections
``/**/sim``, ``/**/controller``, ``/**/recorder``: any namespace) and the nodes apply the
graph's Fast DDS profile themselves. When the sim exits (a bounded ``duration``, or a
divergence), the launch shuts down: SIGINT to the others, and the recorder finalizes its bag.

``config``: a path, or the name of a shipped config (share/robot_hinf_control/config);
``duration``: overrides ``sim.duration`` (0 = unbounded, stop with Ctrl-C); ``output``: the
recorder's bag folder (default bags/<UTC time>); ``namespace``: one graph per namespace.

Needs the ROS ``launch`` and ``launch_ros`` packages (a ROS install; they are not on PyPI):
test/test_launch.py runs this file only where they are importable.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit, OnProcessIO
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'robot_hinf_control'


def _after(target, text, actions):
    """``actions`` once, when ``target`` first prints ``text`` (ROS logs go to stderr)."""
    fired = []

    def on_io(event):
        if not fired and text.encode() in event.text:
            fired.append(True)
            return actions
        return None

    return RegisterEventHandler(OnProcessIO(target_action=target, on_stdout=on_io, on_stderr=on_io))


def _graph(context):
    from robot_hinf_control.simulation.experiment import find_config

    config = find_config(LaunchConfiguration('config').perform(context))
    ns = LaunchConfiguration('namespace').perform(context)
    duration = LaunchConfiguration('duration').perform(context)
    output = LaunchConfiguration('output').perform(context)

    def node(executable, name, extra):
        return Node(
            package=PACKAGE,
            executable=executable,
            name=name,
            namespace=ns,
            parameters=[config] + ([extra] if extra else []),
            output='screen',
        )

    recorder = node('bag_recorder', 'recorder', {'output': output} if output else {})
    controller = node('controller_node', 'controller', {})
    sim = node('sim_node', 'sim', {'duration': float(duration)} if duration else {})
    return [
        recorder,
        _after(recorder, 'recorder ready', [controller]),
        _after(controller, 'controller ready', [sim]),
        RegisterEventHandler(
            OnProcessExit(target_action=sim, on_exit=[EmitEvent(event=Shutdown(reason='the sim finished'))])
        ),
    ]


def generate_launch_description():
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                'config',
                default_value='paper_rigid.yaml',
                description='params file, or the name of a shipped config',
            ),
            DeclareLaunchArgument(
                'namespace', default_value='', description='namespace of the three nodes and their topics'
            ),
            DeclareLaunchArgument(
                'duration', default_value='', description='simulated seconds (overrides sim.duration)'
            ),
            DeclareLaunchArgument(
                'output', default_value='', description='bag folder (default bags/<UTC time>)'
            ),
            OpaqueFunction(function=_graph),
        ]
    )
