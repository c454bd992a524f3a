"""rosbag2 (ROS 2 Jazzy) MCAP bags without rclpy: writer, fast reader, CDR codecs."""
from .cdr import (encode_clock, encode_clocks, encode_float64_multiarray,  # noqa: F401
                  encode_float64_multiarrays, encode_joint_state, encode_joint_states)
from .schema import full_text, type_hash  # noqa: F401
from .writer import BagWriter, BagWriteError, qos_profile  # noqa: F401
