"""The Theorem 2 code generator (§2.4): byte-stable output, monomial bases of §2.2/§2.3."""

import os
import subprocess
import sys

import pytest

sp = pytest.importorskip('sympy')

from robot_hinf_control.control import elastic_generated as EG  # noqa: E402
from robot_hinf_control.codegen import generate_elastic as GE  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GENERATED = os.path.join(ROOT, 'robot_hinf_control', 'control', 'elastic_generated.py')


def test_spec_lists_and_sorting_rule():
    n3 = GE.spec_theta3_names()
    n5 = GE.spec_theta5_names()
    assert len(n3) == 21 and len(n5) == 71
    assert n3[:6] == ('k2', 'k1', 'a3', 'a2', 'a1', 'a3*k2') and n3[-1] == 'a1^2'
    assert n5[0] == 'J2*a3' and n5[-1] == 'a1^2*a3^2' and 'J1*J2*a2*a3' in n5
    # the generated order is the stated sorting rule, and equals the spec's lists
    assert EG.THETA3_MONOMIALS == n3
    assert EG.THETA5_MONOMIALS == n5
    assert list(EG.THETA3_EXPONENTS) == GE.sort_monomials(list(EG.THETA3_EXPONENTS), 7)
    assert list(EG.THETA5_EXPONENTS) == GE.sort_monomials(list(EG.THETA5_EXPONENTS), 9)
    for e, name in zip(EG.THETA3_EXPONENTS, EG.THETA3_MONOMIALS):
        assert GE.monomial_name(tuple(e) + (0, 0)) == name
    for e, name in zip(EG.THETA5_EXPONENTS, EG.THETA5_MONOMIALS):
        assert GE.monomial_name(e) == name
    # no a1 k1 (adjB1[0, 0] = a3) and no J_i a1 k1
    assert 'a1*k1' not in n3 and 'J1*a1*k1' not in n5 and 'J2*a1*k1' not in n5


def test_header_says_generated():
    with open(GENERATED, encoding='utf-8') as f:
        head = f.read(2000)
    assert 'GENERATED FILE' in head
    assert 'python -m robot_hinf_control.codegen.generate_elastic' in head
    assert f'sympy {GE.SYMPY_VERSION}' in head


def test_regeneration_is_byte_identical(tmp_path):
    if sp.__version__ != GE.SYMPY_VERSION:
        pytest.skip(f'byte stability is pinned to sympy {GE.SYMPY_VERSION}')
    with open(GENERATED, encoding='utf-8', newline='') as f:
        committed = f.read()
    # in-process (whatever this process's hash seed is) ...
    assert GE.generate() == committed
    # ... and through the command line into a temp file, with another hash seed
    out = tmp_path / 'gen.py'
    env = dict(os.environ, PYTHONHASHSEED='4242', PYTHONPATH=ROOT)
    code = (
        'import sys; from robot_hinf_control.codegen.generate_elastic import generate; '
        'open(sys.argv[1], "w", encoding="utf-8", newline="\\n").write(generate())'
    )
    subprocess.run([sys.executable, '-c', code, str(out)], check=True, env=env, cwd=ROOT, timeout=300)
    assert out.read_bytes() == committed.encode('utf-8')


def test_printer_basic_forms():
    x, y = sp.symbols('x y')
    assert GE.pr(x**2) == 'x*x'
    assert GE.pr(1 / (x * y**2)) == '1.0/(x*y*y)'
    assert GE.pr(-x / 2) == '(-1.0/2.0)*x'
    assert eval(GE.pr(3 * x - y**3 / (x + 1)), {'x': 1.5, 'y': 2.0}) == pytest.approx(3 * 1.5 - 8.0 / 2.5)
