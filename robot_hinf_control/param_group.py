"""The base of the typed parameter structs of :mod:`.param_structs` (generated from the tables
of :mod:`.params`, as generate_parameter_library generates a ``Params`` struct from its YAML).

A struct is resolved once (:func:`robot_hinf_control.params.resolve`: defaults, coercion, range
checks) and then handed to the constructors as is: ``Plant(p)``, ``make_law(p)``,
``make_disturbance(p.disturbance, n)``. They read attributes (``p.rate_hz``,
``p.trajectory.amplitude``), which mypy checks against the table's types. A struct is frozen:
a change is a new struct (:meth:`ParamGroup.replace`), so a law's parameters cannot drift
from the parameters it was checked with.

A struct is also a read-only ``Mapping`` of the flat dotted names (``p['trajectory.type']``,
``dict(p)``, ``yaml.safe_dump(dict(p))``): the form of the ROS parameters, the recorded
``*_parameters`` of a bag and ``params.sub``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from typing import Any, ClassVar, TypeVar

S = TypeVar('S', bound='ParamGroup')


class ParamGroup(Mapping[str, Any]):
    """A frozen dataclass of one node's parameters (or of one ``prefix.*`` group of them)."""

    NODE: ClassVar[str] = ''  # the node of params.TABLES this struct is generated from
    GROUPS: ClassVar[tuple[str, ...]] = ()  # the fields that are groups (``trajectory``, ...)

    # ---- the flat Mapping view
    def __getitem__(self, key: str) -> Any:
        group, dot, name = key.partition('.')
        if dot:
            if group not in self.GROUPS:
                raise KeyError(key)
            return getattr(self, group)[name]
        if key in self.GROUPS or key not in self.__dataclass_fields__:  # type: ignore[attr-defined]
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            if f.name in self.GROUPS:
                yield from (f'{f.name}.{k}' for k in getattr(self, f.name))
            else:
                yield f.name

    def __len__(self) -> int:
        return sum(1 for _ in self)

    # frozen dataclasses define __eq__ (field by field) and __hash__ (fails on list fields);
    # Mapping's own are not used
    def replace(self: S, changes: Mapping[str, Any]) -> S:
        """A copy with some flat dotted names changed. The values are taken as given:
        :func:`robot_hinf_control.params.resolve` is the way to coerce and check them."""
        own: dict[str, Any] = {}
        groups: dict[str, dict[str, Any]] = {}
        for k, v in changes.items():
            group, dot, name = k.partition('.')
            if dot:
                groups.setdefault(group, {})[name] = v
            else:
                own[k] = v
        for g, sub in groups.items():
            own[g] = getattr(self, g).replace(sub)
        return dataclasses.replace(self, **own)  # type: ignore[type-var]

    @classmethod
    def from_flat(cls: type[S], flat: Mapping[str, Any]) -> S:
        """The struct of a complete flat ``{dotted.name: value}`` dict (as params.resolve
        builds it)."""
        kw: dict[str, Any] = {}
        hints = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        for name in hints:
            if name in cls.GROUPS:
                n = len(name) + 1
                sub = {k[n:]: v for k, v in flat.items() if k.startswith(name + '.')}
                kw[name] = _GROUP_CLASSES[(cls.__name__, name)].from_flat(sub)
            else:
                kw[name] = flat[name]
        return cls(**kw)


#: (struct class name, group field) -> the group's class; filled by param_structs
_GROUP_CLASSES: dict[tuple[str, str], type[ParamGroup]] = {}


def register_group(owner: str, field: str, cls: type[ParamGroup]) -> None:
    _GROUP_CLASSES[(owner, field)] = cls
