"""The node parameters a recording keeps: every parameter of ``sim`` and ``controller``
read through their parameter services (list_parameters + get_parameters) and stored as YAML
in the bag's ``custom_data``, or, for a node whose services never answered, its declarations
on the recorded ``/parameter_events``.
"""

from __future__ import annotations

import time

import yaml
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, ListParameters

PARAMETER_NODES = (('sim', 'sim_parameters'), ('controller', 'controller_parameters'))


def parameter_value(pv):
    """rcl_interfaces/ParameterValue -> plain Python value."""
    t = pv.type
    if t == ParameterType.PARAMETER_BOOL:
        return bool(pv.bool_value)
    if t == ParameterType.PARAMETER_INTEGER:
        return int(pv.integer_value)
    if t == ParameterType.PARAMETER_DOUBLE:
        return float(pv.double_value)
    if t == ParameterType.PARAMETER_STRING:
        return str(pv.string_value)
    if t == ParameterType.PARAMETER_BYTE_ARRAY:
        return [int(b) if not isinstance(b, bytes) else b[0] for b in pv.byte_array_value]
    if t == ParameterType.PARAMETER_BOOL_ARRAY:
        return [bool(x) for x in pv.bool_array_value]
    if t == ParameterType.PARAMETER_INTEGER_ARRAY:
        return [int(x) for x in pv.integer_array_value]
    if t == ParameterType.PARAMETER_DOUBLE_ARRAY:
        return [float(x) for x in pv.double_array_value]
    if t == ParameterType.PARAMETER_STRING_ARRAY:
        return [str(x) for x in pv.string_array_value]
    return None


def parameters_yaml(values: dict) -> str:
    """Flat {name: value} as YAML (the same form the offline runner writes)."""
    return yaml.safe_dump(values, sort_keys=True, default_flow_style=None)


class ParamFetch:
    """Reads every parameter of one node through its parameter services, asynchronously.

    A request is never abandoned: an answer that arrives after the retry interval is as good
    as one that came in time, whichever request it answers. A retry only sends the request
    again (a request or its answer can be lost when the service's node restarts). The
    interval counts the recorder's own turns as well as seconds: a recorder that is far
    behind (each turn drains thousands of queued messages) takes its answers late, and a
    wall-clock timeout alone then expired before every answer was read, for ever.
    """

    RETRY_S = 2.0
    RETRY_TURNS = 3  # slow ticks that must also have passed (each spins the executor)

    def __init__(self, node, target: str, key: str):
        self.node, self.target, self.key = node, target, key
        self.list_cli = node.create_client(ListParameters, f'{target}/list_parameters')
        self.get_cli = node.create_client(GetParameters, f'{target}/get_parameters')
        self.state = 'waiting'  # waiting -> listing -> getting -> done
        self.names: list[str] = []
        self.result: dict | None = None
        self.sent_at = 0.0
        self.turns = 0  # slow ticks since the newest request
        self.retries = 0

    def step(self, on_done):
        """One slow tick (after the executor has run the answers that arrived)."""
        if self.state == 'done':
            return
        now = time.monotonic()
        self.turns += 1
        if self.state == 'waiting':
            if self.list_cli.service_is_ready() and self.get_cli.service_is_ready():
                self._send_list(on_done, now)
        elif now - self.sent_at > self.RETRY_S and self.turns > self.RETRY_TURNS:
            self.retries += 1
            if self.retries in (1, 10) or self.retries % 100 == 0:
                self.node.get_logger().warn(
                    f'no answer from {self.target} parameter services for '
                    f'{now - self.sent_at:.1f} s (retry {self.retries}); asking again'
                )
            if self.state == 'listing':
                self._send_list(on_done, now)
            else:
                self._send_get(on_done, now)

    def _send_list(self, on_done, now):
        self.state = 'listing'
        self.sent_at, self.turns = now, 0
        fut = self.list_cli.call_async(ListParameters.Request(prefixes=[], depth=0))
        fut.add_done_callback(lambda f: self._listed(f, on_done))

    def _send_get(self, on_done, now):
        self.sent_at, self.turns = now, 0
        fut = self.get_cli.call_async(GetParameters.Request(names=self.names))
        fut.add_done_callback(lambda f: self._got(f, on_done))

    def _listed(self, fut, on_done):
        if self.state != 'listing':  # an earlier request's answer came after a later one's
            return
        try:
            names = sorted(fut.result().result.names)
        except Exception as e:  # noqa: BLE001
            self.node.get_logger().warn(f'list_parameters of {self.target} failed: {e}')
            self.state = 'waiting'
            return
        self.names = names
        self.state = 'getting'
        self._send_get(on_done, time.monotonic())

    def _got(self, fut, on_done):
        if self.state != 'getting':
            return
        try:
            values = fut.result().values
        except Exception as e:  # noqa: BLE001
            self.node.get_logger().warn(f'get_parameters of {self.target} failed: {e}')
            self.state = 'waiting'
            return
        if len(values) != len(self.names):  # not an answer to this list of names: ask again
            self.state = 'waiting'
            return
        self.result = {n: parameter_value(v) for n, v in zip(self.names, values)}
        self.state = 'done'
        on_done(self)


class RecordedParameters:
    """Part of Recorder: what a finished fetch, or the recorded /parameter_events, stores."""

    def _params_done(self, fetch: ParamFetch):
        from ...model.urdf_model import urdf_text_of

        text = parameters_yaml(fetch.result)
        data = {fetch.key: text}
        xml = urdf_text_of(fetch.result)
        if xml:  # the arm the node ran with, whatever happens to its file later
            data[fetch.key.replace('_parameters', '_urdf')] = xml
        self.writer.update_custom_data(data)
        self.log.info(f'stored {len(fetch.result)} parameters of {fetch.target} in custom_data[{fetch.key}]')

    def _params_from_events(self, fetch: ParamFetch):
        """Fallback when a node's parameter services were never reached (e.g. it exited
        first): its declarations (new_parameters) recorded on /parameter_events."""
        if not self.events:
            return
        from rclpy.serialization import deserialize_message
        from rcl_interfaces.msg import ParameterEvent

        ns = self.node.get_namespace().rstrip('/')
        fqn = f'{ns}/{fetch.target}'
        values = {}
        for data in self.events:
            try:
                ev = deserialize_message(data, ParameterEvent)
            except Exception:  # noqa: BLE001
                continue
            if ev.node == fqn:
                for p in ev.new_parameters:
                    values.setdefault(p.name, parameter_value(p.value))
        if values:
            fetch.result = values
            fetch.state = 'done'
            self.writer.update_custom_data({fetch.key: parameters_yaml(values)}, write_record=False)
            self.log.info(
                f'stored {len(values)} parameters of {fetch.target} in '
                f'custom_data[{fetch.key}] (from its /parameter_events '
                'declarations; its parameter services never answered)'
            )
