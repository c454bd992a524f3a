"""The node side of the parameter table: every parameter of a :mod:`robot_hinf_control.params`
table declared on an rclpy node, and the checks of what a user gave before the node starts.

:func:`declare_table` declares each parameter with a ``ParameterDescriptor`` (description, type,
range where the table gives one, choices as ``additional_constraints``, read-only) and returns
the flat value dict the core expects. Two rclpy quirks are handled here: an integer given in a
params file for a double parameter (``gravity: 0``) is coerced instead of aborting the node, and
an empty-array default (``kp: []``) is declared as a typed, empty array (rclpy would infer
``BYTE_ARRAY``). :func:`check_params_files` refuses a params file whose section rcl would
silently ignore.
"""

import array
import math

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.parameter import Parameter

from .. import params as P

_TYPES = {
    'double': (ParameterType.PARAMETER_DOUBLE, Parameter.Type.DOUBLE),
    'integer': (ParameterType.PARAMETER_INTEGER, Parameter.Type.INTEGER),
    'bool': (ParameterType.PARAMETER_BOOL, Parameter.Type.BOOL),
    'string': (ParameterType.PARAMETER_STRING, Parameter.Type.STRING),
    'double_array': (ParameterType.PARAMETER_DOUBLE_ARRAY, Parameter.Type.DOUBLE_ARRAY),
    'string_array': (ParameterType.PARAMETER_STRING_ARRAY, Parameter.Type.STRING_ARRAY),
}
_INT64_MAX = 2**63 - 1


def descriptor_for(spec):
    """The ParameterDescriptor of one params.Param."""
    d = ParameterDescriptor(
        name=spec.name,
        type=_TYPES[spec.type][0],
        description=spec.description,
        read_only=bool(spec.read_only),
    )
    if spec.choices:
        d.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    if spec.lo is not None or spec.hi is not None:
        if spec.type == 'double':
            d.floating_point_range = [
                FloatingPointRange(
                    from_value=float(spec.lo) if spec.lo is not None else -math.inf,
                    to_value=float(spec.hi) if spec.hi is not None else math.inf,
                    step=0.0,
                )
            ]
        elif spec.type == 'integer':
            d.integer_range = [
                IntegerRange(
                    from_value=int(spec.lo) if spec.lo is not None else -_INT64_MAX,
                    to_value=int(spec.hi) if spec.hi is not None else _INT64_MAX,
                    step=0,
                )
            ]
        else:  # array bounds are checked by params.coerce (descriptors range scalars only)
            d.additional_constraints = (
                d.additional_constraints + '; ' if d.additional_constraints else ''
            ) + f'every value in [{spec.lo}, {spec.hi}]'
    if spec.length:
        d.additional_constraints = (
            d.additional_constraints + '; ' if d.additional_constraints else ''
        ) + spec.length
    return d


def _coerced_override(node, spec):
    """A params-file value of a compatible but different type (int for double), coerced."""
    overrides = getattr(node, '_parameter_overrides', {})
    ov = overrides.get(spec.name)
    if ov is None:
        return None
    t = ov.type_
    if spec.type == 'double' and t == Parameter.Type.INTEGER:
        return float(ov.value)
    if spec.type == 'integer' and t == Parameter.Type.DOUBLE:
        return int(ov.value)  # a whole number: params.coerce refused 2.5 before
    if spec.type == 'double_array' and t == Parameter.Type.INTEGER_ARRAY:
        return [float(v) for v in ov.value]
    if spec.type == 'double_array' and t in (Parameter.Type.DOUBLE, Parameter.Type.INTEGER):
        return [float(ov.value)]
    if spec.type == 'string_array' and t == Parameter.Type.STRING:
        return [ov.value]
    if spec.type.endswith('_array') and t == Parameter.Type.NOT_SET:
        return []  # ``[]`` in a params file (``ros2 param dump`` of an empty array): untyped
    return None


# parameters every rclpy node has or reads (a ``ros2 param dump`` holds them too)
ROS_OWNED = ('use_sim_time', 'start_type_description_service')


def unknown_overrides(node, table_name):
    """The params-file/``-p`` names given to ``node`` that its table does not have (a typo:
    ``gama``), sorted; rclpy would silently leave them undeclared."""
    known = {p.name for p in P.TABLES[table_name]}
    return sorted(
        n
        for n in getattr(node, '_parameter_overrides', {})
        if n not in known and n not in ROS_OWNED and not n.startswith('qos_overrides.')
    )


def declare_table(node, table_name):
    """Declare every parameter of ``params.TABLES[table_name]`` on ``node``; returns {name: value}.

    Values are validated by ``params.coerce`` (choices, array ranges); a bad value raises
    ValueError naming the parameter, so the node fails at start-up with a clear message. So
    does a name the table lacks (``gama: 0.3``), as ``run_experiment`` refuses it.
    """
    unknown = unknown_overrides(node, table_name)
    if unknown:
        raise ValueError(
            f"unknown parameter '{table_name}.{unknown[0]}'"
            + (f" (and {', '.join(unknown[1:])})" if unknown[1:] else '')
            + f': not a parameter of {table_name} (misspelled?)'
        )
    out = {}
    overrides = getattr(node, '_parameter_overrides', {})
    for spec in P.TABLES[table_name]:
        desc = descriptor_for(spec)
        coerced = _coerced_override(node, spec)
        if spec.name in overrides and coerced != []:  # our message (naming the condition)
            P.coerce(table_name, spec.name, parameter_value(overrides[spec.name]))
        default = spec.default
        if coerced is not None:
            value, ignore = coerced, True
        else:
            value, ignore = default, False
        if isinstance(value, (list, tuple)) and len(value) == 0:
            param = node.declare_parameter(spec.name, _TYPES[spec.type][1], desc, ignore_override=ignore)
            if param.type_ == Parameter.Type.NOT_SET:
                # rclpy infers BYTE_ARRAY from [], so store the typed empty array directly.
                empty = Parameter(spec.name, _TYPES[spec.type][1], [])
                store = getattr(node, '_parameters', None)
                if isinstance(store, dict):
                    store[spec.name] = empty
                param = empty
        else:
            if isinstance(value, tuple):
                value = list(value)
            param = node.declare_parameter(spec.name, value, desc, ignore_override=ignore)
        v = param.value
        if isinstance(v, (array.array, np.ndarray, tuple)):
            v = list(v)
        out[spec.name] = P.coerce(table_name, spec.name, v if v is not None else default)
    return out


def parameter_value(param):
    """Plain Python value of an rclpy Parameter (lists for arrays)."""
    v = param.value
    if isinstance(v, (array.array, np.ndarray, tuple)):
        v = list(v)
    return v


def check_params_files(argv):
    """The structure of every ``--params-file`` in ``argv``: each node section must hold its
    parameters under ``ros__parameters``. rcl silently ignores a section with that key
    misspelled, so the node would run its defaults; raises ValueError naming the key."""
    import yaml

    files = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == '--params-file']
    for path in files:
        try:
            with open(path) as f:
                doc = yaml.safe_load(f) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f'params file {path}: {exc}') from None
        if not isinstance(doc, dict):
            raise ValueError(f'params file {path}: not a mapping of node sections')
        for section, body in doc.items():
            extra = sorted(set(body) - {'ros__parameters'}) if isinstance(body, dict) else body
            if extra:
                raise ValueError(
                    f"params file {path}: section '{section}' holds {extra!r}: its "
                    "parameters belong under 'ros__parameters' (misspelled?)"
                )
