"""robot_hinf_control: adaptive nonlinear H-infinity tracking for robot arms.

The pure core (no rclpy): :mod:`.model` (the plants), :mod:`.control` (the laws),
:mod:`.motion` (references), :mod:`.simulation` (offline loops), :mod:`.analysis`
(bags to numbers and figures), :mod:`.bag` (the rosbag2 format), :mod:`.params`.
The ROS shells live in :mod:`robot_hinf_control.nodes` and the top-level ``sim_node``
package.  Equation tags refer to ``docs/control-law.md``.
"""

__version__ = '0.1.0'
