"""The typed parameter structs (robot_hinf_control.param_structs, generated from the tables):
current with the tables, frozen, a faithful flat Mapping, and resolved once along a run."""

import dataclasses
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
from robot_hinf_control import params as P  # noqa: E402
from robot_hinf_control.codegen import generate_params  # noqa: E402
from robot_hinf_control.param_structs import ControllerParams, SimParams  # noqa: E402


def test_the_generated_structs_are_current_with_the_tables():
    with open(generate_params.OUT, encoding='utf-8') as f:
        assert f.read() == generate_params.generate(), (
            'param_structs.py is stale: python -m robot_hinf_control.codegen.generate_params'
        )


@pytest.mark.parametrize('node', ['sim', 'controller', 'recorder'])
def test_a_struct_is_the_flat_defaults_with_typed_attributes(node):
    s = P.resolve(node, None)
    assert dict(s) == P.defaults(node)
    assert sorted(s) == sorted(p.name for p in P.TABLES[node]) and len(s) == len(P.TABLES[node])
    py = {'double': float, 'integer': int, 'bool': bool, 'string': str, 'double_array': list}
    for p in P.TABLES[node]:
        group, dot, name = p.name.partition('.')
        value = getattr(getattr(s, group), name) if dot else getattr(s, p.name)
        assert value == s[p.name] == p.default, p.name
        assert isinstance(value, py.get(p.type, list)), (p.name, type(value))


def test_the_mapping_view_refuses_what_is_not_a_parameter():
    c = P.resolve('controller', None)
    assert c['trajectory.type'] == c.trajectory.type == 'sine'
    for key in ('trajectory', 'nope', 'gamma.x', 'nope.type'):
        with pytest.raises(KeyError):
            c[key]
    assert 'trajectory' not in c and 'trajectory.type' in c


def test_a_struct_is_frozen_and_a_change_is_a_new_checked_struct():
    c = P.resolve('controller', {'gamma': 2.0})
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.gamma = 3.0
    with pytest.raises(TypeError):
        c['gamma'] = 3.0
    d = P.changed(c, {'gamma': '3', 'trajectory.amplitude': 0.2})
    assert (d.gamma, d.trajectory.amplitude, c.gamma, c.trajectory.amplitude) == (3.0, [0.2], 2.0, [0.1, 0.1])
    assert d.trajectory.frequency is c.trajectory.frequency  # the rest is not parsed again
    with pytest.raises(ValueError, match=r"controller\.beta1.*beta1 > 2"):
        P.changed(c, {'beta1': 1.5})
    with pytest.raises(ValueError, match='unknown parameter'):
        P.changed(c, {'gama': 1.0})


def test_a_struct_is_resolved_once_and_taken_as_it_is():
    from robot_hinf_control.control.laws import make_law
    from robot_hinf_control.model.plant import make_plant

    s, c = P.resolve('sim', {'rate_hz': 500}), P.resolve('controller', {'gamma': 2.0})
    assert isinstance(s, SimParams) and isinstance(c, ControllerParams)
    assert P.resolve('sim', s) is s and P.resolve('controller', c) is c
    assert make_plant(s).params is s and make_law(c).params is c
    assert make_law(c).with_changes({'gamma': 4.0}).params.gamma == 4.0


def test_an_offline_run_resolves_each_node_once(monkeypatch, tmp_path):
    """Following a config through run_offline, its values are coerced once each: the plant,
    the law, the disturbance and the trajectory take the structs (a constructor that parsed
    its parameters again would coerce every value again)."""
    from robot_hinf_control.simulation import experiment as X

    cfg = X.load_config(X.find_config('paper_rigid'))
    given = {n: len(cfg[n]) for n in ('sim', 'controller')}
    seen = {'sim': 0, 'controller': 0}
    coerce = P.coerce

    def counting(node, name, value):
        seen[node] += 1
        return coerce(node, name, value)

    monkeypatch.setattr(P, 'coerce', counting)
    X.run_offline(X.find_config('paper_rigid'), str(tmp_path), duration=0.05)
    # the config's values, plus the one duration override of the sim
    assert seen == {'sim': given['sim'] + 1, 'controller': given['controller']}, (seen, given)
