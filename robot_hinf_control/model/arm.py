"""Physical description of the two-link arm and its parameter vectors (control-law.md §0.2).

The controller and the simulator share this description but never the *values*: the sim
is configured with the plant's true parameters, the controller with its own nominal ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Iterable, Mapping

import numpy as np

from .._types import FloatArray

RIGID_LABELS = ('a1', 'a2', 'a3', 'a4', 'a5')
JOINTS = ('joint1', 'joint2')
MOTOR_JOINTS = ('joint1_motor', 'joint2_motor')


def _pair(v: Iterable[float]) -> Any:
    return field(default_factory=lambda: list(v))


@dataclass
class ArmParameters:
    """Per-joint physical parameters of the planar two-link arm (SI units).

    Defaults are the paper's arm "as in Spong (1992)": m = (10, 5) kg, l = (1, 1) m,
    lc = (0.5, 0.5) m, uniform-rod inertias I = m l^2 / 12, vertical plane (g0 = 9.81);
    elastic joints k = 1000 N m/rad, J = 0.5 kg m^2 (a choice of the spec, §0.2).
    """

    mass: list[float] = _pair((10.0, 5.0))
    length: list[float] = _pair((1.0, 1.0))
    com: list[float] = _pair((0.5, 0.5))
    inertia: list[float] = _pair((10.0 / 12.0, 5.0 / 12.0))
    gravity: float = 9.81
    stiffness: list[float] = _pair((1000.0, 1000.0))
    motor_inertia: list[float] = _pair((0.5, 0.5))

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == 'gravity':
                v = float(v)
                if not np.isfinite(v) or v < 0.0:
                    raise ValueError(f'gravity must be finite and >= 0, got {v}')
                self.gravity = v
                continue
            arr = [float(x) for x in v]
            if len(arr) != 2:
                raise ValueError(f'{f.name} needs one value per joint (2), got {len(arr)}')
            if not all(np.isfinite(arr)):
                raise ValueError(f'{f.name} must be finite, got {arr}')
            positive = f.name in ('mass', 'length', 'stiffness', 'motor_inertia')
            if positive and min(arr) <= 0.0:
                raise ValueError(f'{f.name} must be > 0 on every joint, got {arr}')
            if min(arr) < 0.0:
                raise ValueError(f'{f.name} must be >= 0 on every joint, got {arr}')
            setattr(self, f.name, arr)

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any]) -> ArmParameters:
        """Build from a mapping with the ROS parameter names (missing keys take defaults)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in dict(m).items() if k in names})

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @property
    def a(self) -> FloatArray:
        """Base parameters a = (a1..a5) of §0.2, linear in the regressor Y."""
        m1, m2 = self.mass
        l1, _ = self.length
        lc1, lc2 = self.com
        i1, i2 = self.inertia
        g0 = self.gravity
        return np.array(
            [
                i1 + i2 + m1 * lc1**2 + m2 * (l1**2 + lc2**2),
                m2 * l1 * lc2,
                i2 + m2 * lc2**2,
                (m1 * lc1 + m2 * l1) * g0,
                m2 * lc2 * g0,
            ]
        )

    @property
    def k(self) -> FloatArray:
        return np.array(self.stiffness, dtype=float)

    @property
    def J(self) -> FloatArray:
        return np.array(self.motor_inertia, dtype=float)

    def rigid_vector(self) -> FloatArray:
        """Plant vector of the rigid model: (a1..a5)."""
        return self.a

    def elastic_vector(self) -> FloatArray:
        """Plant vector of the elastic model: (a1..a5, k1, k2, J1, J2)."""
        return np.concatenate([self.a, self.k, self.J])


def theta4(a: FloatArray) -> FloatArray:
    """theta4 = (a1 a3 - a3^2, a2^2): det B = theta4^T Y4(q) (§0.2)."""
    return np.array([a[0] * a[2] - a[2] ** 2, a[1] ** 2])
