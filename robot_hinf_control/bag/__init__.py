"""rosbag2 (ROS 2 Jazzy) MCAP bags without rclpy: writer, fast reader, CDR codecs.

See ``writer`` (``BagWriter``, ``recover_bag``), ``reader`` (``read_bag``), ``cdr`` (the one
CDR codec of the package, also used by the rclpy nodes) and ``schema`` for details.
"""
from .cdr import (CdrError, JointStateEncoder, decode_clock,  # noqa: F401
                  decode_float64_multiarray, decode_joint_state, decode_joint_state_arrays,
                  encode_clock, encode_clocks, encode_diagnostic_array, encode_float64_multiarray,
                  encode_float64_multiarrays, encode_joint_state, encode_joint_states)
from .reader import (BagData, BagReadError, BagTruncatedWarning, read_bag,  # noqa: F401
                     JointStateSeries, Float64ArraySeries, ClockSeries, RawSeries, TopicInfo)
from .schema import full_text, type_hash  # noqa: F401
from .writer import BagWriteError, BagWriter, qos_profile, recover_bag  # noqa: F401
