"""rosbag2 (ROS 2 Jazzy) MCAP bags without rclpy: writer, fast reader, CDR codecs.

See ``writer`` (``BagWriter``, ``recover_bag``), ``reader`` (``read_bag``), ``cdr`` and
``schema`` for details.
"""
from .cdr import (encode_clock, encode_clocks, encode_float64_multiarray,  # noqa: F401
                  encode_float64_multiarrays, encode_joint_state, encode_joint_states)
from .reader import (BagData, BagReadError, BagTruncatedWarning, read_bag,  # noqa: F401
                     JointStateSeries, Float64ArraySeries, ClockSeries, RawSeries, TopicInfo)
from .schema import full_text, type_hash  # noqa: F401
from .writer import BagWriteError, BagWriter, qos_profile, recover_bag  # noqa: F401
