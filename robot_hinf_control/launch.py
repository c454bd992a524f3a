"""Pure-Python launcher of the ROS graph of one experiment (no ros2launch needed).

``run_graph(config_path, output_dir, duration, overrides)`` starts, as separate processes
(``python -m <module> --ros-args --params-file CONFIG -p name:=value ...``):

1. ``bag_recorder`` (``output`` = ``output_dir``), and waits until it is ready (it logs
   ``recorder ready`` and creates ``<output>/.ready``);
2. ``controller_node``, and waits (at most ``ready_timeout``) until it logs ``controller
   ready`` (kernels loaded, first evaluation done: the sim must never run open loop while the
   controller is still loading) and then (at most ``discovery_timeout``) until the recorder has
   read the controller's parameters, i.e. has discovered it (DDS discovery on a busy host can
   take seconds);
3. ``sim_node`` with ``duration`` set (required > 0: an experiment ends). The sim waits for its
   subscribers and publishers to be matched before its first state, so nothing is lost.

It then waits for the sim to finish (its "sim finished" log line, after state N and its
command), sends SIGINT to the controller at once (before its ``state_timeout`` would start
zero-effort commands that answer no state), waits for the sim to exit, lets the recorder drain for ``drain_s`` and sends it SIGINT so it finalizes
the bag. Every wait has a timeout; a process that does not stop is killed. Any process that
fails (non-zero exit, early exit, timeout) raises :class:`GraphError`: its ``summary`` is one
line (which node, why: the last line of its log), ``details`` the tail of every log. A sim
that logs "plant diverged at t = ..." ends the run: the graph is stopped, the bag finalized,
and :class:`PlantDiverged` (a GraphError) is raised with that line and the bag. All processes
are stopped in any case (also on KeyboardInterrupt).

Unless ``FASTRTPS_DEFAULT_PROFILES_FILE`` is set, the processes get a Fast DDS profile with
participant announcements every 0.25 s (:func:`discovery_profile`; default 3 s): a process
that joined the running graph was otherwise sometimes matched only at the next announcement.
The nodes apply the same profile themselves (:func:`apply_dds_profile`, before
``rclpy.init``), so a graph started by hand (``ros2 run``) gets it too; a profile the user
chose wins.

``overrides`` is ``{node: {param: value}}`` (``experiment.parse_set``'s form) for the nodes
``sim``, ``controller``, ``recorder``; values are converted with the parameter table's types
(an integer for a double parameter becomes a double, lists become ``[a, b]``). As the offline
runner does, the controller's ``model`` follows the sim's.
"""

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

from . import params as P

MODULES = {
    'recorder': 'robot_hinf_control.nodes.bag_recorder',
    'controller': 'robot_hinf_control.nodes.controller_node',
    'sim': 'sim_node.node',
}
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class GraphError(RuntimeError):
    """A process of the graph failed: ``summary`` (one line), ``details`` (log tails),
    ``log_dir``; ``str()`` is both."""

    def __init__(self, summary, details='', log_dir=None):
        super().__init__(summary + ('\n' + details if details else ''))
        self.summary = summary
        self.details = details
        self.log_dir = log_dir


class PlantDiverged(GraphError):
    """The sim reported a diverged plant; ``bag`` is the finalized recording."""

    def __init__(self, summary, details='', log_dir=None, bag=None):
        super().__init__(summary, details, log_dir)
        self.bag = bag


DIVERGED = 'plant diverged at t ='


def last_line(text):
    """The last meaningful log line (ROS prefixes removed), for a one-line failure."""
    for line in reversed(text.splitlines()):
        line = line.strip()
        if not line or line.startswith(('Traceback', 'File ', '^')):
            continue
        if '] [' in line and line.startswith('['):
            line = line.rsplit(']: ', 1)[-1]
        return line
    return '(no output)'


def ros_value(node, name, value):
    """The ``-p name:=value`` text of a value, typed by the parameter table."""
    table = {p.name: p for p in P.TABLES[node]}
    v = P.coerce(node, name, value) if name in table else value
    return _yaml(v)


def _yaml(v):
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(_yaml(x) for x in v) + ']'
    if isinstance(v, str):
        return "'" + v.replace("'", "''") + "'" if v == '' or ':' in v or v[0] in '[{' else v
    return str(v)


def _param_args(node, values):
    args = []
    for name, value in values.items():
        args += ['-p', f'{name}:={ros_value(node, name, value)}']
    return args


class _Proc:
    def __init__(self, name, module, ros_args, log_dir, env):
        self.name = name
        self.log_path = os.path.join(log_dir, f'{name}.log')
        self._log = open(self.log_path, 'w')
        cmd = [sys.executable, '-m', module, '--ros-args', *ros_args]
        self.cmd = cmd
        self.proc = subprocess.Popen(
            cmd, stdout=self._log, stderr=subprocess.STDOUT, env=env, start_new_session=True
        )

    def log_text(self):
        try:
            with open(self.log_path) as f:
                return f.read()
        except OSError:
            return ''

    def tail(self, n=15):
        lines = self.log_text().splitlines()[-n:]
        return f'--- {self.name} ({self.log_path}) ---\n' + '\n'.join(lines)

    def running(self):
        return self.proc.poll() is None

    def stop(self, timeout, sig=signal.SIGINT):
        """Signal, wait ``timeout`` s, then SIGTERM and SIGKILL; returns the exit code (None if killed)."""
        if self.running():
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            pass
        for s, t in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if self.running():
                self.proc.send_signal(s)
            try:
                self.proc.wait(t)
                break
            except subprocess.TimeoutExpired:
                continue
        return None

    def close(self):
        if not self._log.closed:
            self._log.close()


DISCOVERY_XML = """<?xml version="1.0" encoding="UTF-8" ?>
<!-- robot_hinf_control: faster participant discovery for a graph started process by process -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="robot_hinf_control_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>10</sec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
          <initialAnnouncements><count>10</count><period><sec>0</sec><nanosec>50000000</nanosec></period></initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="robot_hinf_control_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""


def discovery_profile():
    """Path of a Fast DDS XML profile with participant announcements every 0.25 s (default
    3 s), 10 initial announcements 50 ms apart and writer heartbeats every 0.1 s (default 3 s).
    Measured here: a participant joining a running graph was sometimes matched only after the
    next 3 s announcement (so the sim could start before the recorder was matched to it), and
    a writer waited up to 3 s for the acknowledgement of its last samples."""
    path = os.path.join(tempfile.gettempdir(), f'robot_hinf_control_discovery_{os.getuid()}.xml')
    try:
        with open(path) as f:
            if f.read() == DISCOVERY_XML:
                return path
    except OSError:
        pass
    tmp = path + f'.{os.getpid()}'
    with open(tmp, 'w') as f:
        f.write(DISCOVERY_XML)
    os.replace(tmp, path)
    return path


PROFILE_VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
FASTDDS_RMWS = ('rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp')


def apply_dds_profile(env=None, cwd=None):
    """What every node of this package does before ``rclpy.init``: unless the user chose a
    Fast DDS profile (``FASTRTPS_DEFAULT_PROFILES_FILE``, ``FASTDDS_DEFAULT_PROFILES_FILE``,
    a ``DEFAULT_FASTRTPS_PROFILES.xml`` in the working directory, which Fast DDS loads by
    itself) or another RMW, point Fast DDS at :func:`discovery_profile`, so three nodes
    started by hand (``ros2 run``) get the 0.25 s announcements and 0.1 s heartbeats
    run_experiment gives them. Returns (profile path, True if it is ours) or (None, False)
    for another RMW."""
    env = os.environ if env is None else env
    if env.get('RMW_IMPLEMENTATION', FASTDDS_RMWS[0]) not in FASTDDS_RMWS:
        return None, False
    for var in PROFILE_VARS:
        if env.get(var):
            return env[var], False
    local = os.path.join(cwd or os.getcwd(), 'DEFAULT_FASTRTPS_PROFILES.xml')
    if os.path.isfile(local):
        return local, False
    try:
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = discovery_profile()
    except OSError:  # no writable temporary folder: Fast DDS's defaults
        return None, False
    return env['FASTRTPS_DEFAULT_PROFILES_FILE'], True


def _child_env(extra=None):
    env = dict(os.environ)
    env['PYTHONPATH'] = ROOT + (os.pathsep + env['PYTHONPATH'] if env.get('PYTHONPATH') else '')
    env.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', discovery_profile())
    env.setdefault('PYTHONUNBUFFERED', '1')
    env.setdefault('RCUTILS_LOGGING_BUFFERED_STREAM', '0')
    env.update(extra or {})
    return env


def _graph_params(config_path, duration, overrides):
    """(config path, per-node overrides, resolved sim parameters) of one graph run."""
    from .simulation.experiment import find_config, load_config, merge

    config_path = find_config(config_path)
    cfg = merge(load_config(config_path), overrides or {})
    over = {n: dict((overrides or {}).get(n, {})) for n in MODULES}
    if duration is not None:
        over['sim']['duration'] = float(duration)
    sim_p = P.resolve('sim', {**cfg['sim'], **over['sim']})
    ctrl_p = P.resolve('controller', {**cfg['controller'], **over['controller']})
    if not sim_p['duration'] > 0:
        raise ValueError('run_graph needs sim.duration > 0 (or duration=...)')
    if ctrl_p['model'] != sim_p['model']:
        over['controller']['model'] = sim_p['model']
    return config_path, over, sim_p


class _Graph:
    """The three processes of one run: started in order, watched, stopped; every failure is a
    GraphError naming the process, with the tails of every log."""

    def __init__(self, config_path, over, log_dir, env):
        self.config_path, self.over, self.log_dir, self.env = config_path, over, log_dir, env
        self.procs = {}

    def start(self, name):
        args = ['--params-file', self.config_path, *_param_args(name, self.over[name])]
        self.procs[name] = _Proc(name, MODULES[name], args, self.log_dir, self.env)
        return self.procs[name]

    def tails(self):
        return '\n'.join(p.tail() for p in self.procs.values())

    def fail(self, msg, who=None):
        if who is not None:
            msg = f'{msg}: {last_line(self.procs[who].log_text())}'
        raise GraphError(msg, self.tails(), self.log_dir)

    def check_alive(self, *names):
        for name in names:
            p = self.procs[name]
            if not p.running():
                self.fail(f'{name} exited with {p.proc.returncode}', name)

    def wait_ready(self, name, ready, timeout, not_ready, alive=()):
        p = self.procs[name]
        end = time.monotonic() + timeout
        while not ready():
            if not p.running():
                self.fail(f'{name} failed at start-up (exit {p.proc.returncode})', name)
            self.check_alive(*alive)
            if time.monotonic() > end:
                self.fail(f'{name} {not_ready} after {timeout} s', name)
            time.sleep(0.05)

    def run_sim(self, run_timeout):
        """Until the sim says it finished (None) or that the plant diverged (its line)."""
        sim = self.procs['sim']
        end = time.monotonic() + run_timeout
        while True:
            text = sim.log_text()
            if 'sim finished' in text:
                return None
            if DIVERGED in text:
                return DIVERGED + text.split(DIVERGED, 1)[1].splitlines()[0]
            if not sim.running():
                self.fail(f'sim exited with {sim.proc.returncode} before it finished', 'sim')
            self.check_alive('controller', 'recorder')
            if time.monotonic() > end:
                self.fail(f'sim did not finish within {run_timeout} s', 'sim')
            time.sleep(0.05)

    def stop(self, diverged, stop_timeout, drain_s):
        """Controller first (before its state_timeout fires), then the sim, then the recorder
        once the last messages had time to arrive (it finalizes the bag)."""
        ctrl, sim, rec = self.procs['controller'], self.procs['sim'], self.procs['recorder']
        rc = ctrl.stop(stop_timeout)
        if rc != 0:
            self.fail(f'controller did not stop cleanly on SIGINT (exit {rc})', 'controller')
        if diverged is not None:
            sim.stop(stop_timeout)
        else:
            try:
                sim_rc = sim.proc.wait(stop_timeout)
            except subprocess.TimeoutExpired:
                self.fail(f'sim did not exit within {stop_timeout} s of finishing', 'sim')
            if sim_rc != 0:
                self.fail(f'sim exited with {sim_rc}', 'sim')
        time.sleep(drain_s)
        rc = rec.stop(stop_timeout)
        if rc != 0:
            self.fail(f'recorder did not finalize the bag cleanly on SIGINT (exit {rc})', 'recorder')

    def close(self):
        for name in ('sim', 'controller', 'recorder'):
            p = self.procs.get(name)
            if p is not None:
                if p.running():
                    p.proc.send_signal(signal.SIGCONT)  # in case it was stopped
                    p.stop(10.0)
                p.close()


def run_graph(
    config_path,
    output_dir,
    duration=None,
    overrides=None,
    *,
    log_dir=None,
    ready_timeout=120.0,
    discovery_timeout=15.0,
    run_timeout=None,
    stop_timeout=30.0,
    drain_s=0.5,
    env=None,
    force=False,
):
    """Run recorder, controller and sim on ``config_path``; returns the bag folder.

    ``duration`` (s of simulation time) overrides ``sim.duration``; ``run_timeout`` bounds the
    wait for the sim (default 120 s + 20 x duration); logs go to ``log_dir`` (default a fresh
    temporary folder, named in any error). An existing non-empty ``output_dir`` is refused
    unless ``force`` (then the bag in it is replaced: experiment.check_output).
    """
    config_path, over, sim_p = _graph_params(config_path, duration, overrides)
    output_dir = os.path.abspath(output_dir)
    from .simulation.experiment import check_output

    check_output(output_dir, force)  # non-empty: refused, unless force (old bag removed)
    over['recorder']['output'] = output_dir
    os.makedirs(os.path.dirname(output_dir) or '.', exist_ok=True)
    log_dir = log_dir or tempfile.mkdtemp(prefix='run_graph_')
    os.makedirs(log_dir, exist_ok=True)
    graph = _Graph(os.path.abspath(config_path), over, log_dir, _child_env(env))
    if run_timeout is None:
        run_timeout = 120.0 + 20.0 * float(sim_p['duration'])
    # a SIGTERM to the launcher must stop the graph too: its processes are in their own
    # sessions (so a terminal's Ctrl-C reaches only the launcher) and would otherwise run on
    previous = None
    if threading.current_thread() is threading.main_thread():

        def on_term(signum, _frame):
            raise KeyboardInterrupt(f'signal {signum}')

        previous = signal.signal(signal.SIGTERM, on_term)
    try:
        rec = graph.start('recorder')
        graph.wait_ready(
            'recorder',
            lambda: os.path.exists(os.path.join(output_dir, '.ready')) or 'recorder ready' in rec.log_text(),
            ready_timeout,
            'not ready',
        )
        ctrl = graph.start('controller')
        graph.wait_ready(
            'controller',
            lambda: 'controller ready' in ctrl.log_text(),
            ready_timeout,
            'not ready to compute',
            alive=('recorder',),
        )
        # the recorder has discovered the controller once it has read its parameters; only
        # then start the sim (whose start-up waits for every subscriber it has discovered)
        end = time.monotonic() + discovery_timeout
        while 'parameters of controller' not in rec.log_text() and time.monotonic() < end:
            graph.check_alive('controller', 'recorder')
            time.sleep(0.05)
        graph.start('sim')
        diverged = graph.run_sim(run_timeout)
        graph.stop(diverged, stop_timeout, drain_s)
        if diverged is not None:
            raise PlantDiverged(diverged, graph.tails(), log_dir, output_dir)
        return output_dir
    finally:
        graph.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def main(argv=None):
    """``python -m robot_hinf_control.launch CONFIG OUTPUT [DURATION]`` (debugging aid)."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) < 2:
        print('usage: python -m robot_hinf_control.launch CONFIG OUTPUT [DURATION]', file=sys.stderr)
        return 2
    print(run_graph(argv[0], argv[1], float(argv[2]) if len(argv) > 2 else None))
    return 0


if __name__ == '__main__':
    sys.exit(main())
