"""Experiments: a params-file config -> closed loop (offline, or the ROS graph) -> bag -> summary.

The offline run is the same closed loop as the nodes (the same Plant, Law and
integrator, :mod:`robot_hinf_control.simulation.simulate`, sampled variant by default) in one
process, written to a bag in the exact format of the recorder (interfaces.md), so every
downstream tool treats both alike.
"""

from __future__ import annotations

import datetime
import os
from typing import TYPE_CHECKING, Any, Callable, Iterable, Mapping, cast

import numpy as np
import yaml

from .. import params as P
from .._types import Params
from ..param_structs import ControllerParams, SimParams
from ..control.laws import Law, make_law
from ..analysis.metrics import Metrics, compute_metrics, format_summary
from ..model.plant import SimPlant, make_plant
from .simulate import SimResult, simulate
from ..control.storage import storage_series

if TYPE_CHECKING:
    from ..control.urdf_law import UrdfLaw

NODES = ('sim', 'controller', 'recorder')


PACKAGE = 'robot_hinf_control'


def config_dirs() -> list[str]:
    """Where the shipped configs are: the source tree's ``config/`` when this module runs
    from one (the configs of this very code, before any installed copy), then the package's
    share folder of every ament prefix (colcon: ``<prefix>/share/robot_hinf_control/config``),
    of the install prefix this module lies in and of ``sys.prefix`` (a pip install)."""
    import sys

    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the package's root
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    up = here
    for _ in range(5):  # <prefix>/lib/python3.X/site-packages/robot_hinf_control
        up = os.path.dirname(up)
        prefixes.append(up)
    prefixes.append(sys.prefix)
    out: list[str] = []
    for d in [os.path.join(os.path.dirname(here), 'config')] + [
        os.path.join(p, 'share', PACKAGE, 'config') for p in prefixes
    ]:
        if os.path.isdir(d) and d not in out:
            out.append(d)
    return out


def find_config(path: str | os.PathLike[str]) -> str:
    """``path`` if it exists; a bare name (``paper_rigid.yaml``, ``paper_rigid``) of a shipped
    config otherwise (:func:`config_dirs`), so ``run_experiment paper_rigid.yaml`` works from
    any folder under colcon as in the source tree. ValueError naming where it looked."""
    path = os.fspath(path)
    if os.path.exists(path) or os.sep in path:
        return path
    names = [path] if path.endswith(('.yaml', '.yml')) else [path + '.yaml', path]
    dirs = config_dirs()
    for d in dirs:
        for n in names:
            if os.path.isfile(os.path.join(d, n)):
                return os.path.join(d, n)
    raise ValueError(
        f"cannot read config {path}: no such file here nor among the shipped "
        f"configs ({', '.join(dirs) or 'none installed'})"
    )


def load_config(path: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """Read a ROS params file into {node: flat parameter dict} (nested keys joined by '.');
    a bare name is a shipped config (:func:`find_config`)."""
    path = find_config(path)
    try:
        with open(path) as f:
            raw = yaml.safe_load(f) or {}
    except OSError as exc:
        raise ValueError(f'cannot read config {path}: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        raise ValueError(f'config {path} is not valid YAML: {exc}') from None
    cfg: dict[str, dict[str, Any]] = {n: {} for n in NODES}
    for node, body in raw.items():
        name = node.strip('/').split('/')[-1]
        if name not in cfg:
            raise ValueError(f"config {path}: unknown node '{node}' (expected {', '.join(NODES)})")
        body = body or {}
        if not isinstance(body, dict) or set(body) - {'ros__parameters'}:
            extra = sorted(set(body) - {'ros__parameters'}) if isinstance(body, dict) else body
            raise ValueError(
                f"config {path}: section '{node}' holds {extra!r}: its parameters "
                "belong under 'ros__parameters' (misspelled?)"
            )
        cfg[name] = P.flatten_params(body.get('ros__parameters') or {})
    return cfg


def parse_set(items: Iterable[str] | None) -> dict[str, dict[str, Any]]:
    """``--set node.param=value`` strings -> {node: {param: value}} (values parsed as YAML)."""
    out: dict[str, dict[str, Any]] = {n: {} for n in NODES}
    for item in items or ():
        key, sep, value = item.partition('=')
        node, dot, name = key.partition('.')
        if not sep or not dot or node not in out:
            raise ValueError(f"--set expects NODE.PARAM=VALUE with NODE in {', '.join(NODES)}, got '{item}'")
        out[node][name] = yaml.safe_load(value)
    return out


def merge(cfg: Mapping[str, Params], overrides: Mapping[str, Params] | None) -> dict[str, dict[str, Any]]:
    out = {n: dict(cfg.get(n, {})) for n in NODES}
    for n, d in (overrides or {}).items():
        out[n].update(d)
    return out


def resolved(cfg: Mapping[str, Params], duration: float | None = None) -> tuple[SimParams, ControllerParams]:
    """Both nodes' typed parameters, resolved once against the tables (type and range checks):
    what the plant, the law and the run take as they are."""
    sim = P.resolve('sim', cfg['sim'])
    ctrl = P.resolve('controller', cfg['controller'])
    if duration is not None:
        sim = P.changed(sim, {'duration': duration})
    if not sim.duration > 0:
        raise ValueError('an experiment needs sim.duration > 0 (or --duration)')
    if ctrl.model != sim.model:
        ctrl = ctrl.replace({'model': sim.model})
    return sim, ctrl


def default_output(config_path: str) -> str:
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime('%Y%m%dT%H%M%SZ')
    base = os.path.splitext(os.path.basename(config_path))[0]
    return os.path.join('bags', f'{base}_{stamp}')


BAG_FILES = ('metadata.yaml', '.ready', '.metadata.yaml.tmp')


def check_output(output_dir: str, force: bool = False) -> None:
    """Refuse an existing, non-empty output folder (one line naming it) unless ``force``;
    with ``force`` the earlier bag there (its ``*.mcap`` files, ``metadata.yaml``, the
    recorder's ``.ready``) is removed so the folder holds the new bag only; other files stay."""
    if not (os.path.isdir(output_dir) and os.listdir(output_dir)):
        if os.path.exists(output_dir) and not os.path.isdir(output_dir):
            raise ValueError(f'output {output_dir} exists and is not a folder')
        return
    if not force:
        raise ValueError(
            f'output folder {output_dir} exists and is not empty '
            '(--force writes into it, replacing the bag there)'
        )
    for f in os.listdir(output_dir):
        p = os.path.join(output_dir, f)
        if os.path.isfile(p) and (f in BAG_FILES or '.mcap' in f):
            os.remove(p)


def params_yaml(params: Params) -> str:
    return yaml.safe_dump(
        {k: (list(v) if isinstance(v, tuple) else v) for k, v in params.items()},
        sort_keys=True,
        default_flow_style=None,
    )


def run_offline(
    config_path: str,
    output_dir: str,
    duration: float | None = None,
    overrides: Mapping[str, Params] | None = None,
    variant: str = 'sampled',
    force: bool | None = None,
) -> tuple[str, Metrics, SimResult]:
    """Simulate in-process and write the bag; returns (bag folder, Metrics, SimResult).

    ``force``: None (library default) writes into ``output_dir`` as it is; False refuses an
    existing non-empty folder and True replaces the bag in it (:func:`check_output`, as
    ``run_experiment`` does), both only after the config has been validated."""
    cfg = merge(load_config(config_path), overrides)
    sim_p, ctrl_p = resolved(cfg, duration)
    plant = make_plant(sim_p)
    law = make_law(ctrl_p)
    if force is not None:
        check_output(output_dir, force)
    res = simulate(plant, law, sim_p['duration'], variant)
    if res.extra.get('diverged_at') is not None:
        res.extra['diverged_why'] = divergence_reason(res, plant)
    write_bag(output_dir, res, plant, law, sim_p, law.params)
    return output_dir, score(res, plant, law), res


def divergence_reason(res: SimResult, plant: SimPlant) -> str:
    """Why the sim's runaway rule (plant.Plant.runaway, the sim node's fail-safe) stopped an
    offline run, naming the joint and the limit as the sim node's line does. The run keeps the
    samples before the offending one, which is rebuilt by one more period from the last kept
    sample (the same deterministic step the simulator took)."""
    vmax = float(plant.params.get('runaway_velocity', 0.0))
    pmax = float(plant.params.get('runaway_position', 0.0))
    x = np.array(res.x[-1], dtype=float)
    why = plant.runaway(x, vmax, pmax)
    if why is None and res.u.shape[0]:
        plant.step(x, res.u[-1], res.w[-1])
        why = plant.runaway(x, vmax, pmax)
    return why or 'the law output or the estimates stopped being finite'


def divergence_line(res: SimResult) -> str | None:
    """'plant diverged at t = ... s: <reason>' of a diverged offline run (the sim node's
    words), else None."""
    t = res.extra.get('diverged_at')
    if t is None:
        return None
    return f"plant diverged at t = {t:.6g} s: {res.extra.get('diverged_why') or 'runaway'}"


def score(res: SimResult, plant: SimPlant, law: Law) -> Metrics:
    """Metrics of a SimResult (storage function from the true plant parameters)."""
    p_true = plant.true_for(cast('UrdfLaw', law).model_labels) if getattr(law, 'urdf', False) else plant.p
    v = storage_series(law, res.x, res.ref, res.thhat, p_true) if law.has_storage else None
    m = compute_metrics(res.t, res.e1, res.e2, res.u, res.w, gamma=law.gamma, v=v, iz=res.iz, iw=res.iw)
    m.diverged_at = res.extra.get('diverged_at')
    return m


def write_bag(
    folder: str, res: SimResult, plant: SimPlant, law: Law, sim_params: Params, ctrl_params: Params
) -> str:
    """Write a SimResult as the recorder would have recorded it (docs/architecture.md):
    one message per topic and control step, log time = the step's simulation time;
    effort_commands labelled with the stamp of the state they answer (``stamp_ns``), as the
    controller node's."""
    from ..bag.writer import BagWriter
    from ..bag import cdr

    t = res.t_ns
    nu = res.u.shape[1]  # actuated joints (2, or n of a URDF arm)
    applied = np.vstack([np.zeros((1, nu)), res.u[:-1]])  # u_{k-1} acts over the period ending at t_k
    efforts = plant.joint_efforts(res.x, applied)
    if plant.elastic:
        pos = np.hstack([res.x[:, 0:2], res.x[:, 4:6]])
        vel = np.hstack([res.x[:, 2:4], res.x[:, 6:8]])
    else:
        n = res.x.shape[1] // 2  # rigid: x = (q, q') of n joints
        pos, vel = res.x[:, 0:n], res.x[:, n : 2 * n]
    link = list(plant.link_joints)
    bw = BagWriter(folder, exist_ok=True)
    labels, values = plant.true_parameters()
    bw.add_topic('/sim/true_parameters', 'sensor_msgs/msg/JointState', qos='transient_local', depth=1)
    bw.write_raw(
        '/sim/true_parameters', cdr.encode_joint_state(int(t[0]), list(labels), values, [], []), int(t[0])
    )
    bw.write_joint_states('/joint_states', t, list(plant.joint_names), pos, vel, efforts)
    # stamped like the controller's (cdr.CommandEncoder): each command answers the state of
    # its stamp, so a bag pairs commands and states the same way, offline or from the graph
    enc = cdr.CommandEncoder(nu)
    commands = b''.join(enc.encode(int(s), u) for s, u in zip(t, res.u))
    bw.add_topic('/effort_commands', 'std_msgs/msg/Float64MultiArray')
    bw.write_batch('/effort_commands', np.frombuffer(commands, dtype=np.uint8).reshape(t.size, enc.length), t)
    bw.write_joint_states('/disturbance', t, list(plant.disturbance_names), None, None, res.w)
    if law.n_estimates:
        bw.write_joint_states('/controller/parameter_estimates', t, list(law.labels), res.thhat)
    bw.write_joint_states('/controller/reference', t, link, res.ref[:, 0], res.ref[:, 1], res.ref[:, 2])
    bw.write_joint_states('/controller/tracking_error', t, link, res.e1, res.e2)
    from ..model.urdf_model import urdf_text_of

    custom = {'sim_parameters': params_yaml(sim_params), 'controller_parameters': params_yaml(ctrl_params)}
    for node, params in (('sim', sim_params), ('controller', ctrl_params)):
        xml = urdf_text_of(params)
        if xml:
            custom[f'{node}_urdf'] = xml
    bw.close(custom)
    return folder


def print_summary(title: str, m: Metrics, out: Callable[[str], Any] = print) -> None:
    out(format_summary(m, title))
