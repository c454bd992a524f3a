"""Generate ``robot_hinf_control/control/elastic_generated.py``: the Theorem 2 law (control-law.md §2.4).

Run::

    python -m robot_hinf_control.codegen.generate_elastic            # rewrite the module
    python -m robot_hinf_control.codegen.generate_elastic -o FILE    # write elsewhere

The expressions are built **layer by layer with placeholders** (§2.4):

1. u3, tau2, thhat1_dot from the base signals (layer 1);
2. A, M, (dA/dt)_0, A_acc, (dM/dt)_0, M_acc,j by the total-derivative operator of §2 with
   placeholders P, P_theta, P_tau for the smooth projection (21) (layer 2);
3. Y3 (2 x 21) by expanding Phi3 in monomials of (a1..a5, k1, k2), with A, M, u3 as
   placeholders; then eta1, u4, thhat3_dot, tau4 (layer 3);
4. A4, L by the total derivative of u4 with d(u3) = A + M ql'', d(A) = (dA/dt)_0 +
   A_acc ql'', d(M) = (dM/dt)_0 + sum_j M_acc,j ql''_j, d(thhat3) = thhat3_dot,
   d(thhat4) = thhat4_dot (layer 4);
5. Y5 (2 x 71) by expanding Phi5 in monomials of (a1..a5, k1, k2, J1, J2) with A4, L,
   u4, M, u3 as placeholders; then eta2, u, thhat5_dot, tau6 (layer 5).

Each block of assignments gets its own common-subexpression elimination.  The output is
plain scalar Python for numba (``@kernel``); the projections (21) and Proj_D (24)/(27) are
called from :mod:`robot_hinf_control.control.projection` between the layers, in the evaluation order
of §2.8.  The output is byte-stable: every iteration is over sorted / insertion-ordered
containers, and the script re-executes itself with ``PYTHONHASHSEED=0`` (sympy's CSE
breaks ties through hashing).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from typing import Any, Iterable, Mapping, Sequence

import sympy as sp

from ..control.elastic_layout import GAINS_LAYOUT

#: a sympy expression (sympy is not typed: Any)
Expr = Any
#: an exponent tuple over PARAMS
Exps = tuple[int, ...]

SYMPY_VERSION = '1.14.0'
OUT_DEFAULT = os.path.join(
    os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'control', 'elastic_generated.py'
)

#: Physical parameters over which Phi3 / Phi5 are expanded (exponent-tuple order).
PARAMS = ('a1', 'a2', 'a3', 'a4', 'a5', 'k1', 'k2', 'J1', 'J2')
#: Order in which factors are *written* in a monomial label (as in the spec's lists).
NAME_ORDER = ('J1', 'J2', 'a1', 'a2', 'a3', 'a4', 'a5', 'k1', 'k2')

#: theta3 of §2.2, transcribed from the spec (asserted equal to the generated order).
THETA3_SPEC = (
    'k2, k1, a3, a2, a1, a3 k2, a3 k1, a3 a5, a3 a4, a3^2, a2 k2, a2 k1, a2 a5, a2 a4, '
    'a2 a3, a2^2, a1 k2, a1 a5, a1 a3, a1 a2, a1^2'
)
#: theta5 of §2.3, transcribed from the spec.
THETA5_SPEC = (
    'J2 a3, J1 a3, a3^2, J2 a2, J1 a2, a2^2, J2 a1, J1 a1, '
    'a1 a3, J2 a3 k2, J1 a3 k2, J2 a3 k1, J1 a3 k1, J2 a3 a5, J1 a3 a5, J2 a3 a4, '
    'J1 a3 a4, J2 a3^2, J1 a3^2, a3^2 k2, a3^2 k1, J2 a2 k2, J1 a2 k2, J2 a2 k1, '
    'J1 a2 k1, J2 a2 a5, J1 a2 a5, J2 a2 a4, J1 a2 a4, J2 a2 a3, J1 a2 a3, J2 a2^2, '
    'J1 a2^2, a2^2 k2, a2^2 k1, J2 a1 k2, J1 a1 k2, J2 a1 a5, J1 a1 a5, J2 a1 a3, '
    'J1 a1 a3, a1 a3 k2, a1 a3 k1, J2 a1 a2, J1 a1 a2, J2 a1^2, J1 a1^2, J2^2 a3^2, '
    'J1 J2 a3^2, J1^2 a3^2, a3^4, J2^2 a2 a3, J1 J2 a2 a3, J1^2 a2 a3, J2^2 a2^2, J1 J2 a2^2, '
    'J1^2 a2^2, a2^2 a3^2, a2^4, J2^2 a1 a3, J1 J2 a1 a3, J1^2 a1 a3, a1 a3^3, J2^2 a1 a2, '
    'J1 J2 a1 a2, J1^2 a1 a2, a1 a2^2 a3, J2^2 a1^2, J1 J2 a1^2, J1^2 a1^2, a1^2 a3^2'
)


def _spec_list(text: str, sep: str) -> tuple[str, ...]:
    items = []
    for chunk in text.split(sep):
        chunk = chunk.strip()
        if chunk:
            items.append('*'.join(chunk.split()))
    return tuple(items)


def spec_theta3_names() -> tuple[str, ...]:
    return _spec_list(THETA3_SPEC, ',')


def spec_theta5_names() -> tuple[str, ...]:
    return _spec_list(THETA5_SPEC, ',')


def monomial_name(exps: Sequence[int]) -> str:
    """Label of a monomial: factors in NAME_ORDER, '*' products, '^' powers (§2.8)."""
    parts = []
    for name in NAME_ORDER:
        e = exps[PARAMS.index(name)]
        if e == 1:
            parts.append(name)
        elif e > 1:
            parts.append(f'{name}^{e}')
    return '*'.join(parts)


def sort_monomials(keys: Iterable[Exps], nvars: int) -> list[Exps]:
    """§2.2 rule: total degree, then exponent tuple (over the first nvars params) increasing."""
    return sorted(keys, key=lambda k: (sum(k), tuple(k[:nvars])))


# ---------------------------------------------------------------------------------------
# polynomials in the physical parameters with sympy-expression coefficients


class PPoly:
    """Polynomial in PARAMS: {exponent tuple: sympy coefficient} (insertion ordered)."""

    __slots__ = ('t',)

    def __init__(self, t: Mapping[Exps, Expr] | None = None):
        self.t: dict[Exps, Expr] = dict(t) if t else {}

    @staticmethod
    def const(e: Any) -> PPoly:
        e = sp.sympify(e)
        return PPoly() if e == 0 else PPoly({(0,) * len(PARAMS): e})

    @staticmethod
    def mono(*names: str, coef: Any = 1) -> PPoly:
        exps = [0] * len(PARAMS)
        for n in names:
            exps[PARAMS.index(n)] += 1
        return PPoly({tuple(exps): sp.sympify(coef)})

    def __add__(self, o: Any) -> PPoly:
        o = _pp(o)
        r = dict(self.t)
        for k, v in o.t.items():
            r[k] = r[k] + v if k in r else v
        return PPoly(r)

    __radd__ = __add__

    def __neg__(self) -> PPoly:
        return PPoly({k: -v for k, v in self.t.items()})

    def __sub__(self, o: Any) -> PPoly:
        return self + (-_pp(o))

    def __rsub__(self, o: Any) -> PPoly:
        return _pp(o) - self

    def __mul__(self, o: Any) -> PPoly:
        o = _pp(o)
        r: dict[Exps, Expr] = {}
        for k1, v1 in self.t.items():
            for k2, v2 in o.t.items():
                k = tuple(a + b for a, b in zip(k1, k2))
                p = v1 * v2
                r[k] = r[k] + p if k in r else p
        return PPoly(r)

    __rmul__ = __mul__


def _pp(o: Any) -> PPoly:
    return o if isinstance(o, PPoly) else PPoly.const(o)


def mat_mul(a: Sequence[Sequence[Any]], b: Sequence[Sequence[Any]]) -> list[list[PPoly]]:
    return [
        [sum((a[i][k] * b[k][j] for k in range(len(b))), PPoly()) for j in range(len(b[0]))]
        for i in range(len(a))
    ]


def mat_vec(a: Sequence[Sequence[Any]], v: Sequence[Any]) -> list[PPoly]:
    return [sum((a[i][k] * v[k] for k in range(len(v))), PPoly()) for i in range(len(a))]


def transpose(a: Sequence[Sequence[Any]]) -> list[list[Any]]:
    return [[a[j][i] for j in range(len(a))] for i in range(len(a[0]))]


def collect(vec: Sequence[PPoly], nvars: int) -> tuple[list[Exps], list[list[Expr]]]:
    """Expand a PPoly 2-vector: sorted monomial keys and the 2 x n coefficient matrix."""
    coefs: dict[Exps, list[Expr]] = {}
    for i, p in enumerate(vec):
        for k, v in p.t.items():
            v = sp.expand(v)
            if v != 0:
                coefs.setdefault(k, [sp.S.Zero, sp.S.Zero])[i] = v
    keys = sort_monomials(list(coefs), nvars)
    return keys, [[coefs[k][i] for k in keys] for i in range(len(vec))]


# ---------------------------------------------------------------------------------------
# total-derivative operator of §2


class TotalDerivative:
    """d/dt along the closed loop, split as (F_0, F_acc,1, F_acc,2) (coefficients of ql'').

    ``base`` maps a symbol to its rate triple (or to a callable returning it);
    ``defs`` maps an intermediate symbol to its defining expression (its rate is the
    total derivative of that expression); ``consts`` have rate 0.  Any other symbol is
    an error, so a missing rate cannot go unnoticed.
    """

    def __init__(self, base: Mapping[Any, Any], defs: Mapping[Any, Expr], consts: Iterable[Any]):
        self.base = base
        self.defs = defs
        self.consts = set(consts)
        self.memo: dict[Any, tuple[Expr, Expr, Expr] | None] = {}

    def rate(self, s: Any) -> tuple[Expr, Expr, Expr] | None:
        if s in self.memo:
            return self.memo[s]
        if s in self.base:
            r = self.base[s]
            if callable(r):
                r = r()
        elif s in self.defs:
            r = self.d(self.defs[s])
        elif s in self.consts:
            r = None
        else:
            raise KeyError(f'no rate for symbol {s}')
        self.memo[s] = r
        return r

    def d(self, f: Any) -> tuple[Expr, Expr, Expr]:
        f = sp.sympify(f)
        out = [sp.S.Zero, sp.S.Zero, sp.S.Zero]
        for s in sorted(f.free_symbols, key=lambda x: x.name):
            r = self.rate(s)
            if r is None:
                continue
            df = sp.diff(f, s)
            if df == 0:
                continue
            for j in range(3):
                if r[j] != 0:
                    out[j] = out[j] + df * r[j]
        return tuple(out)


# ---------------------------------------------------------------------------------------
# code printer (plain scalar Python; integer powers as products)


def _needs_paren_factor(e: Expr) -> bool:
    return (
        e.is_Add
        or (e.is_Number and e.is_negative)
        or e.is_Mul
        or (e.is_Pow and not (e.exp.is_Integer and e.exp > 0))
    )


def _pf(e: Expr) -> str:
    s = pr(e)
    return f'({s})' if _needs_paren_factor(e) else s


def _pow_str(base: Expr, n: int) -> str:
    b = pr(base)
    if not (base.is_Symbol or (base.is_Number and not base.is_negative)):
        b = f'({b})'
    if n <= 4:
        return '*'.join([b] * n)
    return f'{b}**{n}'


def pr(e: Expr) -> str:
    """Print a sympy expression as numba-friendly Python (floats, no ** for small powers)."""
    if e.is_Symbol:
        return e.name
    if e.is_Integer:
        return f'{int(e)}.0'
    if e.is_Rational:
        return f'({e.p}.0/{e.q}.0)'
    if e.is_Float:
        return repr(float(e))
    if e.is_Add:
        out = ''
        for i, t in enumerate(e.args):
            c, _ = t.as_coeff_Mul()
            neg = c.is_negative
            s = pr(-t) if neg else pr(t)
            if i == 0:
                out = ('-' + s) if neg else s
            else:
                out += (' - ' if neg else ' + ') + s
        return out
    if e.is_Mul:
        c, rest = e.as_coeff_Mul()
        num, den = [], []
        for f in sp.Mul.make_args(rest):
            if f.is_Pow and f.exp.is_Integer and f.exp < 0:
                den.append(f.base ** (-f.exp))
            else:
                num.append(f)
        ns = '*'.join(_pf(f) for f in num) if num else '1.0'
        if den:
            ds = '*'.join(_pf(f) for f in den)
            if len(den) > 1 or not den[0].is_Symbol:
                ds = f'({ds})'
            ns = f'{ns}/{ds}'
        if c == 1:
            return ns
        if c == -1:
            return '-' + ns
        return f'{pr(c)}*{ns}'
    if e.is_Pow:
        if e.exp.is_Integer:
            n = int(e.exp)
            if n > 0:
                return _pow_str(e.base, n)
            return f'1.0/({_pow_str(e.base, -n)})'
        if e.exp == sp.Rational(1, 2):
            return f'math.sqrt({pr(e.base)})'
        return f'{_pf(e.base)}**{_pf(e.exp)}'
    raise TypeError(f'cannot print {type(e)}: {e}')


# ---------------------------------------------------------------------------------------
# the model


def S(name: str) -> Expr:
    return sp.Symbol(name)


def vec(prefix: str, n: int) -> list[Expr]:
    return [S(f'{prefix}_{i + 1}') for i in range(n)]


def mat(prefix: str, n: int, m: int) -> list[list[Expr]]:
    return [[S(f'{prefix}_{i + 1}_{j + 1}') for j in range(m)] for i in range(n)]


class Block:
    """A list of assignments (name, expr) that gets one CSE; exprs may only use atoms and
    names assigned in earlier blocks."""

    def __init__(self, title: str, assigns: list[tuple[Expr, Expr]]):
        self.title = title
        self.assigns = assigns


def build() -> tuple[list[list[Block]], list[Exps], list[Exps], dict[str, float]]:
    """Return (blocks by stage, theta3 keys, theta5 keys, timings in seconds)."""
    t0 = time.time()
    ql, v, qm, wm = vec('ql', 2), vec('v', 2), vec('qm', 2), vec('wm', 2)
    qd = [vec(f'qd{k}', 2) for k in range(5)]
    cs1, sn1, cs2, sn2, cs12, sn12 = (S(n) for n in ('cs1', 'sn1', 'cs2', 'sn2', 'cs12', 'sn12'))
    th1, th2, th3, th4, th5, th6 = (
        vec('th1', 7),
        vec('th2', 2),
        vec('th3', 21),
        vec('th4', 2),
        vec('th5', 71),
        vec('th6', 2),
    )
    ig, beta1, alpha2, alpha3, alpha4, alpha5, c3, c4 = (
        S(n) for n in ('ig', 'beta1', 'alpha2', 'alpha3', 'alpha4', 'alpha5', 'c3', 'c4')
    )
    G1, G3, G5 = S('G1'), S('G3'), S('G5')
    gains = [ig, beta1, alpha2, alpha3, alpha4, alpha5, c3, c4, G1, G3, G5]

    # ---- layer 1 (stage 0)
    e1, e2, r, sv, sdv, n3, u3, tau2, th1d = (
        vec('e1', 2),
        vec('e2', 2),
        vec('r', 2),
        vec('sv', 2),
        vec('sdv', 2),
        vec('n3', 2),
        vec('u3', 2),
        vec('tau2', 2),
        vec('th1d', 7),
    )
    defs: dict[Expr, Expr] = {}
    b_e = [(e1[i], ql[i] - qd[0][i]) for i in range(2)] + [(e2[i], v[i] - qd[1][i]) for i in range(2)]
    b_r = (
        [(r[i], e2[i] + alpha2 * e1[i]) for i in range(2)]
        + [(sv[i], qd[1][i] - alpha2 * e1[i]) for i in range(2)]
        + [(sdv[i], qd[2][i] - alpha2 * e2[i]) for i in range(2)]
    )
    Y1 = [
        [
            sdv[0],
            cs2 * (2 * sdv[0] + sdv[1]) - sn2 * (v[1] * sv[0] + (v[0] + v[1]) * sv[1]),
            sdv[1],
            cs1,
            cs12,
            ql[0],
            0,
        ],
        [0, cs2 * sdv[0] + sn2 * v[0] * sv[0], sdv[0] + sdv[1], 0, cs12, 0, ql[1]],
    ]
    mu2 = [ig * r[i] + (beta1 - alpha2) * e1[i] + e2[i] for i in range(2)]
    b_n = [(n3[i], sum(Y1[i][k] * th1[k] for k in range(7)) - mu2[i] - alpha3 * r[i]) for i in range(2)] + [
        (th1d[k], -G1 * (Y1[0][k] * r[0] + Y1[1][k] * r[1])) for k in range(7)
    ]
    b_u3 = [(u3[i], n3[i] / th2[i]) for i in range(2)]
    b_tau = [(tau2[i], u3[i] * r[i]) for i in range(2)]
    for blk in (b_e, b_r, b_n, b_u3, b_tau):
        defs.update(blk)
    stage0 = [
        Block('layer 1: e1, e2', b_e),
        Block('layer 1: r, s, sdot', b_r),
        Block('layer 1: Y1 thhat1 - mu2 - alpha3 r, thhat1_dot = -G1 Y1^T r', b_n),
        Block('layer 1: u3', b_u3),
        Block('layer 1: tau2 = u3 o r', b_tau),
    ]

    # ---- layer 2 (stage 1): total derivatives of u3
    P, Pth, Ptau = vec('P', 2), vec('Pth', 2), vec('Ptau', 2)
    base: dict[Expr, Any] = {}  # a rate triple, or a callable returning one
    for i in range(2):
        base[ql[i]] = (v[i], 0, 0)
        base[v[i]] = (0, 1 if i == 0 else 0, 1 if i == 1 else 0)
        base[qm[i]] = (wm[i], 0, 0)
        for k in range(4):
            base[qd[k][i]] = (qd[k + 1][i], 0, 0)
    base[cs1] = (-sn1 * v[0], 0, 0)
    base[sn1] = (cs1 * v[0], 0, 0)
    base[cs2] = (-sn2 * v[1], 0, 0)
    base[sn2] = (cs2 * v[1], 0, 0)
    base[cs12] = (-sn12 * (v[0] + v[1]), 0, 0)
    base[sn12] = (cs12 * (v[0] + v[1]), 0, 0)
    base2 = dict(base)
    for k in range(7):
        base2[th1[k]] = (th1d[k], 0, 0)
    eng2 = TotalDerivative(base2, defs, gains)
    for i in range(2):
        base2[th2[i]] = (P[i], 0, 0)

        def prate(i: int = i) -> tuple[Expr, Expr, Expr]:
            dt = eng2.rate(tau2[i])
            assert dt is not None  # tau2 is a defined symbol, never a constant
            return (Pth[i] * P[i] + Ptau[i] * dt[0], Ptau[i] * dt[1], Ptau[i] * dt[2])

        base2[P[i]] = prate
    A, M = vec('A', 2), mat('M', 2, 2)
    dA0, Aacc, dM0 = vec('dA0', 2), mat('Aacc', 2, 2), mat('dM0', 2, 2)
    Macc = [mat(f'Macc{j + 1}', 2, 2) for j in range(2)]
    A_e, M_e = [None, None], [[None, None], [None, None]]
    b2 = []
    for i in range(2):
        ru = eng2.rate(u3[i])
        assert ru is not None
        A_e[i] = ru[0]
        for j in range(2):
            M_e[i][j] = ru[1 + j]
    for i in range(2):
        b2.append((A[i], A_e[i]))
    for i in range(2):
        for j in range(2):
            b2.append((M[i][j], M_e[i][j]))
    for i in range(2):
        dA = eng2.d(A_e[i])
        b2.append((dA0[i], dA[0]))
        for j in range(2):
            b2.append((Aacc[i][j], dA[1 + j]))
    dMs = {}
    for i in range(2):
        for k in range(2):
            dMs[i, k] = eng2.d(M_e[i][k])
            b2.append((dM0[i][k], dMs[i, k][0]))
    for j in range(2):
        for i in range(2):
            for k in range(2):
                b2.append((Macc[j][i][k], dMs[i, k][1 + j]))
    stage1 = [Block('layer 2: A, M, (dA/dt)_0, A_acc, (dM/dt)_0, M_acc (placeholders P, P_theta, P_tau)', b2)]
    t_l2 = time.time() - t0

    # ---- parameter-dependent factors (physical parameters as symbols)
    a1, a2, a3, a4, a5 = (PPoly.mono(n) for n in PARAMS[:5])
    k1, k2, J1, J2 = (PPoly.mono(n) for n in PARAMS[5:])
    Kd = [k1, k2]
    B2 = [J1, J2]
    c2sq = cs2 * cs2
    Delta = a1 * a3 - a3 * a3 - a2 * a2 * c2sq
    Deltadot = a2 * a2 * (2 * cs2 * sn2 * v[1])
    adj = [[a3, -(a3 + a2 * cs2)], [-(a3 + a2 * cs2), a1 + a2 * (2 * cs2)]]
    adj2 = mat_mul(adj, adj)
    h = [
        k1 * (qm[0] - ql[0]) + a2 * (sn2 * (v[0] * v[1] + (v[0] + v[1]) * v[1])) - a4 * cs1 - a5 * cs12,
        k2 * (qm[1] - ql[1]) - a2 * (sn2 * v[0] * v[0]) - a5 * cs12,
    ]
    eta1 = vec('eta1', 2)
    adj_h = mat_vec(adj, h)
    Mp = [[PPoly.const(M[i][j]) for j in range(2)] for i in range(2)]
    MT = transpose(Mp)

    # ---- layer 3 (stage 2): Phi3 -> Y3
    M_adj_h = mat_vec(Mp, adj_h)
    M_adj_r = mat_vec(Mp, mat_vec(adj, r))
    M_adj2_MT_eta = mat_vec(Mp, mat_vec(adj2, mat_vec(MT, eta1)))
    phi3 = [
        c3 * Delta * A[i]
        + c3 * M_adj_h[i]
        - sp.Rational(1, 2) * c3 * Deltadot * eta1[i]
        - Kd[i] * r[i]
        + ig * (2 * c3 * M_adj_r[i] - c3 * c3 * M_adj2_MT_eta[i])
        for i in range(2)
    ]
    keys3, Y3c = collect(phi3, 7)
    names3 = tuple(monomial_name(k) for k in keys3)
    assert names3 == spec_theta3_names(), (names3, spec_theta3_names())
    assert len(keys3) == 21
    Y3 = [[S(f'Y3_{i + 1}_{m + 1}') for m in range(21)] for i in range(2)]
    th3d, th4d, tau4, u4, n4 = vec('th3d', 21), vec('th4d', 2), vec('tau4', 2), vec('u4', 2), vec('n4', 2)
    den4 = S('den4')
    b_eta1 = [(eta1[i], qm[i] - u3[i]) for i in range(2)]
    b_y3 = [(Y3[i][m], Y3c[i][m]) for i in range(2) for m in range(21)]
    b_u4a = (
        [(th3d[m], -G3 * (Y3[0][m] * eta1[0] + Y3[1][m] * eta1[1])) for m in range(21)]
        + [(n4[i], sum(Y3[i][m] * th3[m] for m in range(21)) - alpha4 * eta1[i]) for i in range(2)]
        + [(den4, c3 * (th4[0] - th4[1] * c2sq))]
    )
    b_u4b = [(u4[i], n4[i] / den4) for i in range(2)]
    ew = S('eu4')
    b_tau4 = [(ew, eta1[0] * u4[0] + eta1[1] * u4[1])]
    b_tau4b = [(tau4[0], c3 * ew), (tau4[1], -c3 * c2sq * ew)]
    stage2 = [
        Block('layer 3: eta1 = qm - u3', b_eta1),
        Block('layer 3: Y3 (2 x 21), columns in the theta3 order of §2.2', b_y3),
        Block('layer 3: thhat3_dot = -G3 Y3^T eta1; Y3 thhat3 - alpha4 eta1; c3 thhat4^T Y4', b_u4a),
        Block('layer 3: u4', b_u4b),
        Block('layer 3: eta1^T u4', b_tau4),
        Block('layer 3: tau4 = c3 Y4 (eta1^T u4)', b_tau4b),
    ]
    for blk in (b_eta1, b_y3, b_u4a, b_u4b):
        defs.update(blk)

    # ---- layer 4 (stage 3): A4, L
    base4 = dict(base)
    for i in range(2):
        base4[u3[i]] = (A[i], M[i][0], M[i][1])
        base4[A[i]] = (dA0[i], Aacc[i][0], Aacc[i][1])
        base4[th4[i]] = (th4d[i], 0, 0)
        for k in range(2):
            base4[M[i][k]] = (dM0[i][k], Macc[0][i][k], Macc[1][i][k])
    for m in range(21):
        base4[th3[m]] = (th3d[m], 0, 0)
    # th3d are numbers here (their own rates are never needed): make them constants
    eng4 = TotalDerivative(
        base4, {s: e for s, e in defs.items() if s not in base4 and s not in th3d}, gains + th3d
    )
    A4, L = vec('A4', 2), mat('L', 2, 2)
    b4 = []
    du4: list[tuple[Expr, Expr, Expr]] = []
    for i in range(2):
        r4 = eng4.rate(u4[i])
        assert r4 is not None  # u4 is a defined symbol, never a constant
        du4.append(r4)
    for i in range(2):
        b4.append((A4[i], du4[i][0]))
    for i in range(2):
        for j in range(2):
            b4.append((L[i][j], du4[i][1 + j]))
    stage3 = [
        Block(
            'layer 4: A4 = (du4/dt)_0, L = du4/dql\' (placeholders A, M, dA, dM, thhat3_dot, thhat4_dot)', b4
        )
    ]

    # ---- layer 5 (stage 4): Phi5 -> Y5
    eta2 = vec('eta2', 2)
    Lp = [[PPoly.const(L[i][j]) for j in range(2)] for i in range(2)]
    LT = transpose(Lp)
    B2L = [[B2[i] * Lp[i][j] for j in range(2)] for i in range(2)]
    rho_a = [-r[i] + c3 * t for i, t in enumerate(mat_vec(adj, mat_vec(MT, eta1)))]
    B2L_adj_h = mat_vec(B2L, adj_h)
    B2L_adj_rho = mat_vec(B2L, mat_vec(adj, rho_a))
    B2_eta2 = [B2[i] * eta2[i] for i in range(2)]
    B2L_adj2_LT_B2_eta2 = mat_vec(B2L, mat_vec(adj2, mat_vec(LT, B2_eta2)))
    Delta2 = Delta * Delta
    phi5 = [
        -c3 * Delta * eta1[i]
        - c4 * Delta * Kd[i] * (ql[i] - qm[i])
        + c4 * Delta * B2[i] * A4[i]
        + c4 * B2L_adj_h[i]
        - sp.Rational(1, 2) * c4 * Deltadot * B2_eta2[i]
        - ig * (2 * c4 * B2L_adj_rho[i] + c4 * c4 * B2L_adj2_LT_B2_eta2[i] + c4 * c4 * Delta2 * eta2[i])
        for i in range(2)
    ]
    keys5, Y5c = collect(phi5, 9)
    names5 = tuple(monomial_name(k) for k in keys5)
    assert names5 == spec_theta5_names(), (names5, spec_theta5_names())
    assert len(keys5) == 71
    Y5 = [[S(f'Y5_{i + 1}_{m + 1}') for m in range(71)] for i in range(2)]
    th5d, u, n5, tau6 = vec('th5d', 71), vec('u', 2), vec('n5', 2), vec('tau6', 2)
    den6 = S('den6')
    b_eta2 = [(eta2[i], wm[i] - u4[i]) for i in range(2)]
    b_y5 = [(Y5[i][m], Y5c[i][m]) for i in range(2) for m in range(71)]
    b_ua = (
        [(th5d[m], -G5 * (Y5[0][m] * eta2[0] + Y5[1][m] * eta2[1])) for m in range(71)]
        + [(n5[i], sum(Y5[i][m] * th5[m] for m in range(71)) - alpha5 * eta2[i]) for i in range(2)]
        + [(den6, c4 * (th6[0] - th6[1] * c2sq))]
    )
    b_ub = [(u[i], n5[i] / den6) for i in range(2)]
    eu = S('eu')
    b_tau6 = [(eu, eta2[0] * u[0] + eta2[1] * u[1])]
    b_tau6b = [(tau6[0], c4 * eu), (tau6[1], -c4 * c2sq * eu)]
    stage4 = [
        Block('layer 5: eta2 = qm\' - u4', b_eta2),
        Block('layer 5: Y5 (2 x 71), columns in the theta5 order of §2.3', b_y5),
        Block('layer 5: thhat5_dot = -G5 Y5^T eta2; Y5 thhat5 - alpha5 eta2; c4 thhat6^T Y4', b_ua),
        Block('layer 5: u (motor torques)', b_ub),
        Block('layer 5: eta2^T u', b_tau6),
        Block('layer 5: tau6 = c4 Y4 (eta2^T u)', b_tau6b),
    ]
    info = {'t_layer2': t_l2, 't_build': time.time() - t0}
    return [stage0, stage1, stage2, stage3, stage4], keys3, keys5, info


# ---------------------------------------------------------------------------------------
# emission

HEADER = '''# flake8: noqa
"""GENERATED FILE -- DO NOT EDIT.  Theorem 2 (elastic joints) law of control-law.md §2.4/§2.8.

Generated by robot_hinf_control/codegen/generate_elastic.py with sympy {sympy}.
Regenerate with:

    python -m robot_hinf_control.codegen.generate_elastic

Layers with placeholders (§2.4), one CSE per block; projections (21) and Proj_D (24)/(27)
from robot_hinf_control.control.projection between the layers (evaluation order of §2.8).
Argument layout: see robot_hinf_control/control/elastic_law.py (GAINS_LAYOUT, CONST_LAYOUT).
"""
from __future__ import annotations

import math

from .._types import FloatArray
from ..jit import kernel
from .projection import proj_d, smooth_projection

#: theta3 monomials (§2.2), column order of Y3.
THETA3_MONOMIALS = {names3!r}
#: theta3 exponent tuples over (a1, a2, a3, a4, a5, k1, k2).
THETA3_EXPONENTS = {exps3!r}
#: theta5 monomials (§2.3), column order of Y5.
THETA5_MONOMIALS = {names5!r}
#: theta5 exponent tuples over (a1, a2, a3, a4, a5, k1, k2, J1, J2).
THETA5_EXPONENTS = {exps5!r}

#: Names of the entries of the tuple returned by elastic_law_eval.
DIAG_NAMES = {diag!r}
'''

DIAG = (
    'u3_1',
    'u3_2',
    'tau2_1',
    'tau2_2',
    'P_1',
    'P_2',
    'Pth_1',
    'Pth_2',
    'Ptau_1',
    'Ptau_2',
    'A_1',
    'A_2',
    'M_1_1',
    'M_1_2',
    'M_2_1',
    'M_2_2',
    'eta1_1',
    'eta1_2',
    'den4',
    'u4_1',
    'u4_2',
    'tau4_1',
    'tau4_2',
    'A4_1',
    'A4_2',
    'L_1_1',
    'L_1_2',
    'L_2_1',
    'L_2_2',
    'eta2_1',
    'eta2_2',
    'den6',
    'u_1',
    'u_2',
    'tau6_1',
    'tau6_2',
    'r_1',
    'r_2',
    'e1_1',
    'e1_2',
    'e2_1',
    'e2_2',
)


def _emit_block(lines: list[str], blk: Block, bid: int) -> None:
    exprs = [e for _, e in blk.assigns]
    reps, reduced = sp.cse(exprs, symbols=sp.numbered_symbols(f'x{bid}_'), order='canonical')
    lines.append(f'    # {blk.title}')
    for s, e in reps:
        lines.append(f'    {s.name} = {pr(e)}')
    for (name, _), e in zip(blk.assigns, reduced):
        lines.append(f'    {name.name} = {pr(sp.sympify(e))}')


def emit(stages: Sequence[Sequence[Block]], keys3: Sequence[Exps], keys5: Sequence[Exps]) -> str:
    names3 = tuple(monomial_name(k) for k in keys3)
    names5 = tuple(monomial_name(k) for k in keys5)
    out = [
        HEADER.format(
            sympy=sp.__version__,
            names3=names3,
            names5=names5,
            exps3=tuple(tuple(k[:7]) for k in keys3),
            exps5=tuple(tuple(k) for k in keys5),
            diag=DIAG,
        )
    ]
    L = []
    L.append('')
    L.append('@kernel')
    L.append('def elastic_law_eval(x: FloatArray, ref: FloatArray, th: FloatArray, gains: FloatArray,')
    L.append(
        '                     const: FloatArray, u_out: FloatArray, thdot_out: FloatArray'
        ') -> tuple[float, ...]:'
    )
    L.append('    """One evaluation of the Theorem 2 law (§2.8 steps 1-6).')
    L.append('')
    L.append('    x = (ql, ql\', qm, qm\'), ref[k, j] = qd_j^(k) (k = 0..4), th = the 105 estimates')
    L.append('    (thhat1..thhat6), gains / const as in elastic_law.GAINS_LAYOUT / CONST_LAYOUT.')
    L.append('    Writes u_out[0:2] (motor torques) and thdot_out[0:105] (the six rates); returns')
    L.append('    the tuple of intermediate values named in DIAG_NAMES.')
    L.append('    """')
    for i, n in enumerate(('ql_1', 'ql_2', 'v_1', 'v_2', 'qm_1', 'qm_2', 'wm_1', 'wm_2')):
        L.append(f'    {n} = x[{i}]')
    for k in range(5):
        for j in range(2):
            L.append(f'    qd{k}_{j + 1} = ref[{k}, {j}]')
    offs = (('th1', 0, 7), ('th2', 7, 2), ('th3', 9, 21), ('th4', 30, 2), ('th5', 32, 71), ('th6', 103, 2))
    for name, o, k in offs:
        for i in range(k):
            L.append(f'    {name}_{i + 1} = th[{o + i}]')
    gnames = GAINS_LAYOUT
    for i, n in enumerate(gnames):
        L.append(f'    {n} = gains[{i}]')
    L.append('    delta_1 = const[0]')
    L.append('    delta_2 = const[1]')
    L.append('    alpha_sq = const[2]')
    L.append('    ig = 0.25/(gamma*gamma)')
    L.append('    cs1 = math.cos(ql_1)')
    L.append('    sn1 = math.sin(ql_1)')
    L.append('    cs2 = math.cos(ql_2)')
    L.append('    sn2 = math.sin(ql_2)')
    L.append('    cs12 = math.cos(ql_1 + ql_2)')
    L.append('    sn12 = math.sin(ql_1 + ql_2)')
    bid = 0
    stage0, stage1, stage2, stage3, stage4 = stages
    L.append('    # ---- §2.8 step 1: layer 1')
    for blk in stage0:
        _emit_block(L, blk, bid)
        bid += 1
    for k in range(7):
        L.append(f'    thdot_out[{k}] = th1d_{k + 1}')
    L.append('    # ---- §2.8 step 2: smooth projection (21), G2 included (§2.5)')
    L.append('    P_1, Pth_1, Ptau_1 = smooth_projection(th2_1, tau2_1, delta_1, G2)')
    L.append('    P_2, Pth_2, Ptau_2 = smooth_projection(th2_2, tau2_2, delta_2, G2)')
    L.append('    thdot_out[7] = P_1')
    L.append('    thdot_out[8] = P_2')
    L.append('    # ---- §2.8 step 3: layer 2')
    for blk in stage1:
        _emit_block(L, blk, bid)
        bid += 1
    L.append('    # ---- §2.8 step 4: layer 3, u4, thhat3_dot, thhat4_dot')
    for blk in stage2:
        _emit_block(L, blk, bid)
        bid += 1
    for m in range(21):
        L.append(f'    thdot_out[{9 + m}] = th3d_{m + 1}')
    L.append('    p4_1, p4_2 = proj_d(th4_1, th4_2, tau4_1, tau4_2, alpha_sq)')
    L.append('    th4d_1 = G4*p4_1')
    L.append('    th4d_2 = G4*p4_2')
    L.append('    thdot_out[30] = th4d_1')
    L.append('    thdot_out[31] = th4d_2')
    L.append('    # ---- §2.8 step 5: layer 4')
    for blk in stage3:
        _emit_block(L, blk, bid)
        bid += 1
    L.append('    # ---- §2.8 step 6: layer 5, u, thhat5_dot, thhat6_dot')
    for blk in stage4:
        _emit_block(L, blk, bid)
        bid += 1
    for m in range(71):
        L.append(f'    thdot_out[{32 + m}] = th5d_{m + 1}')
    L.append('    p6_1, p6_2 = proj_d(th6_1, th6_2, tau6_1, tau6_2, alpha_sq)')
    L.append('    thdot_out[103] = G6*p6_1')
    L.append('    thdot_out[104] = G6*p6_2')
    L.append('    u_out[0] = u_1')
    L.append('    u_out[1] = u_2')
    L.append('    return (' + ', '.join(DIAG) + ')')
    L.append('')
    return out[0] + '\n'.join(L)


def generate() -> str:
    """Build and return the module source (str)."""
    if sp.__version__ != SYMPY_VERSION:
        raise RuntimeError(
            f'sympy {SYMPY_VERSION} is required for byte-stable output, found {sp.__version__}'
        )
    stages, keys3, keys5, _ = build()
    return emit(stages, keys3, keys5)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('-o', '--output', default=OUT_DEFAULT)
    args = ap.parse_args(argv)
    if os.environ.get('PYTHONHASHSEED') != '0':
        env = dict(os.environ, PYTHONHASHSEED='0')
        cmd = [sys.executable, '-m', 'robot_hinf_control.codegen.generate_elastic', '-o', args.output]
        return subprocess.call(cmd, env=env)
    t0 = time.time()
    src = generate()
    with open(args.output, 'w', encoding='utf-8', newline='\n') as f:
        f.write(src)
    print(f'wrote {args.output} ({src.count(chr(10))} lines) in {time.time() - t0:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
