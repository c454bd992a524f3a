"""The QoS profiles of the contract's topics (docs/interfaces.md) and of the loops' own readers."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def data_qos(depth):
    """Contract QoS of every data topic: reliable, volatile, keep-last ``depth``."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(depth),
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def loop_reader_qos(depth):
    """The control loop's own readers (the controller's joint_states): best effort, keep-last
    ``depth``. A reliable reader delivers in order, so one lost packet holds every later
    state back until it is repaired (a heartbeat, 0.1 s and more): across a lossy link the
    loop then starves. Best effort matches the reliable writers of the contract (a recorder
    still gets every sample reliably) and simply skips what was lost; the newest state wins
    anyway (docs/interfaces.md, "Realtime loop and failure handling")."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(depth),
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
    )


def latched_qos():
    """``sim/true_parameters``: reliable, transient-local, depth 1."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def diagnostics_qos():
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=10,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )
