"""The plant simulator node of robot_hinf_control (entry point ``sim_node.node:main``).

Only the ROS adapter lives here; the plant models are in :mod:`robot_hinf_control.model.plant`.
``node.SimNode`` is one class made of the parts beside it: ``startup``, ``lockstep``,
``realtime`` and ``diagnostics``.
"""
