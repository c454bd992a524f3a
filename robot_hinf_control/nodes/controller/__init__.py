"""The parts of the controller node, :class:`robot_hinf_control.nodes.controller_node.ControllerNode`,
one concept each: its configuration, the intake of joint_states, the control step, what it
commands when it does not track, ``~/joint_trajectory``, its diagnostics and its loop. Each
part is a mixin of the one node class (they share its state; none has an ``__init__``).
"""
