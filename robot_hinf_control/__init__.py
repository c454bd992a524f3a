"""robot_hinf_control: adaptive nonlinear H-infinity tracking for robot arms.

The pure core (no rclpy): :mod:`arm`, :mod:`dynamics`, :mod:`trajectory`,
:mod:`disturbance`, :mod:`laws`, :mod:`projection`, :mod:`simulate`, :mod:`storage`,
:mod:`metrics`, :mod:`bag`.  The ROS shells live in :mod:`robot_hinf_control.nodes`
and the top-level ``sim_node`` package.  Equation tags refer to
``docs/control-law.md``.
"""
__version__ = '0.1.0'
