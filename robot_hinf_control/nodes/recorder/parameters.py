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
    """Reads every parameter of one node through its parameter services, asynchronously."""

    def __init__(self, node, target: str, key: str):
        self.node, self.target, self.key = node, target, key
        self.list_cli = node.create_client(ListParameters, f'{target}/list_parameters')
        self.get_cli = node.create_client(GetParameters, f'{target}/get_parameters')
        self.state = 'waiting'   # waiting -> listing -> getting -> done | failed
        self.names: list[str] = []
        self.result: dict | None = None
        self.sent_at = 0.0

    def step(self, on_done):
        now = time.monotonic()
        if self.state == 'waiting':
            if self.list_cli.service_is_ready() and self.get_cli.service_is_ready():
                self.state = 'listing'
                self.sent_at = now
                fut = self.list_cli.call_async(ListParameters.Request(prefixes=[], depth=0))
                fut.add_done_callback(lambda f: self._listed(f, on_done))
        elif self.state in ('listing', 'getting') and now - self.sent_at > 2.0:
            self.node.get_logger().warn(f'no answer from {self.target} parameter services; '
                                        'retrying')
            self.state = 'waiting'

    def _listed(self, fut, on_done):
        if self.state != 'listing':
            return
        try:
            names = sorted(fut.result().result.names)
        except Exception as e:  # noqa: BLE001
            self.node.get_logger().warn(f'list_parameters of {self.target} failed: {e}')
            self.state = 'waiting'
            return
        self.names = names
        self.state = 'getting'
        self.sent_at = time.monotonic()
        fut2 = self.get_cli.call_async(GetParameters.Request(names=names))
        fut2.add_done_callback(lambda f: self._got(f, on_done))

    def _got(self, fut, on_done):
        if self.state != 'getting':
            return
        try:
            values = fut.result().values
        except Exception as e:  # noqa: BLE001
            self.node.get_logger().warn(f'get_parameters of {self.target} failed: {e}')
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
        if xml:   # the arm the node ran with, whatever happens to its file later
            data[fetch.key.replace('_parameters', '_urdf')] = xml
        self.writer.update_custom_data(data)
        self.log.info(f'stored {len(fetch.result)} parameters of {fetch.target} in '
                      f'custom_data[{fetch.key}]')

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
            self.writer.update_custom_data({fetch.key: parameters_yaml(values)},
                                           write_record=False)
            self.log.info(f'stored {len(values)} parameters of {fetch.target} in '
                          f'custom_data[{fetch.key}] (from its /parameter_events '
                          'declarations; its parameter services never answered)')
