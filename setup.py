"""ament_python package robot_hinf_control (colcon build, or pip install on a machine with no ROS)."""

import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'robot_hinf_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(include=['robot_hinf_control', 'robot_hinf_control.*', 'sim_node', 'sim_node.*']),
    package_data={'robot_hinf_control': ['py.typed', 'urdf/*.urdf', 'urdf/LICENSE.*']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), glob('config/*.yaml')),
        (os.path.join('share', package_name, 'launch'), glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='robot_hinf_control developers',
    maintainer_email='dev@robot-hinf-control.invalid',
    description='Adaptive nonlinear H-infinity tracking (Battilotti & Lanari 1997) for rigid '
    'and elastic-joint arms, as ROS 2 nodes with rosbag2 recording and analysis.',
    license='Apache-2.0',
    python_requires='>=3.10',
    entry_points={
        'console_scripts': [
            'sim_node = sim_node.node:main',
            'controller_node = robot_hinf_control.nodes.controller_node:main',
            'bag_recorder = robot_hinf_control.nodes.bag_recorder:main',
            'run_experiment = robot_hinf_control.cli.run_experiment:main',
            'analyze_bag = robot_hinf_control.cli.analyze_bag:main',
        ],
    },
)
