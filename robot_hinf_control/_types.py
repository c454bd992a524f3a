"""The type aliases of the core's annotated API, in one place so that a signature reads the
same everywhere (mypy runs on the core: pyproject.toml [tool.mypy], CONTRIBUTING.md).

``FloatArray`` is what the kernels and the laws compute in (float64 throughout: numba
compiles one specialisation per dtype, and the laws are checked in float64); ``ArrayLike``
is what a public function accepts and converts with ``np.asarray`` (lists from a YAML file
or a ROS parameter, tuples, arrays). ``Params`` is a flat ``{dotted.name: value}`` mapping of
one node's parameters (:mod:`.params`): its values are of the table's ROS types, so ``Any``.
"""

from __future__ import annotations

from typing import Any, Mapping, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray: TypeAlias = NDArray[np.float64]
IntArray: TypeAlias = NDArray[np.int64]
BoolArray: TypeAlias = NDArray[np.bool_]
Params: TypeAlias = Mapping[str, Any]

__all__ = ['ArrayLike', 'BoolArray', 'FloatArray', 'IntArray', 'Params']
