"""The parts of the recorder, :class:`robot_hinf_control.nodes.bag_recorder.Recorder`: its
subscriptions and the bag's channels, the node parameters it stores, the losses it counts, the
progress a lockstep sim waits for, and ``bag_recorder --recover``. The subscription parts are
mixins of the one Recorder class (they share its state; none has an ``__init__``).
"""
