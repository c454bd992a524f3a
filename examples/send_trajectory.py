#!/usr/bin/env python3
"""Send one JointTrajectory point to the controller (controller parameter reference.source: trajectory).

python3 examples/send_trajectory.py --joints joint1 joint2 --positions 0.3 -0.2 --time 2
"""

import argparse

import rclpy
from builtin_interfaces.msg import Duration
from rclpy.duration import Duration as Timeout
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

ap = argparse.ArgumentParser(description='publish one JointTrajectory to the controller')
ap.add_argument('--joints', nargs='+', default=['joint1', 'joint2'], help='joint names, any order')
ap.add_argument('--positions', nargs='+', type=float, required=True, help='target [rad], one per joint')
ap.add_argument('--time', type=float, default=2.0, help='time_from_start of the target [s]')
ap.add_argument('--topic', default='/controller/joint_trajectory')
args = ap.parse_args()

rclpy.init()
node = rclpy.create_node('send_trajectory')
pub = node.create_publisher(JointTrajectory, args.topic, 10)
while pub.get_subscription_count() == 0:  # wait until the controller is discovered
    rclpy.spin_once(node, timeout_sec=0.1)
sec = int(args.time)
point = JointTrajectoryPoint(
    positions=args.positions, time_from_start=Duration(sec=sec, nanosec=int(round((args.time - sec) * 1e9)))
)
pub.publish(JointTrajectory(joint_names=args.joints, points=[point]))  # header.stamp 0: start now
pub.wait_for_all_acked(Timeout(seconds=5.0))  # delivered before we exit
node.destroy_node()
rclpy.shutdown()
