"""rosbag2 (ROS 2 Jazzy) MCAP bags without rclpy: writer, fast reader, CDR codecs.

See ``writer`` (``BagWriter``; ``batches``, its array path), ``recovery``
(``recover_bag``), ``reader`` (``read_bag``), ``cdr`` (the one CDR codec of the package, also
used by the rclpy nodes) and ``schema`` for details; beneath them ``mcap_format`` (the container), ``mcap_scan`` (walking a file), ``series`` (decoding a
topic) and ``metadata`` (rosbag2's YAML).
"""

from .cdr import (  # noqa: F401 - the package's public names
    CdrError,
    JointStateEncoder,
    decode_clock,
    decode_float64_multiarray,
    decode_joint_state,
    decode_joint_state_arrays,
    encode_clock,
    encode_clocks,
    encode_diagnostic_array,
    encode_float64_multiarray,
    encode_float64_multiarrays,
    encode_joint_state,
    encode_joint_states,
)
from .mcap_scan import BagReadError, BagTruncatedWarning  # noqa: F401
from .reader import BagData, read_bag  # noqa: F401
from .series import ClockSeries, Float64ArraySeries, JointStateSeries, RawSeries, TopicInfo  # noqa: F401
from .schema import full_text, type_hash  # noqa: F401
from .metadata import qos_profile  # noqa: F401
from .recovery import recover_bag  # noqa: F401
from .writer import BagWriteError, BagWriter  # noqa: F401
