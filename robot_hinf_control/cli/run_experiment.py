"""run_experiment CONFIG.yaml [--duration S] [--output DIR] [--force] [--offline] [--set NODE.PARAM=VALUE ...]
[--sweep PARAM=V1,V2,... ...] [--variant sampled|continuous]

Runs the closed loop of a params-file config: by default as three ROS processes (recorder,
controller, sim), with ``--offline`` in one process without ROS; writes the bag and prints
the metrics summary (interfaces.md, "Command-line tools").
"""

import argparse
import sys

import yaml

from ..simulation import experiment as X


def build_parser():
    p = argparse.ArgumentParser(prog='run_experiment', description=__doc__.split('\n\n')[1])
    p.add_argument(
        'config',
        help='ROS params file with sim/controller/recorder sections (a bare '
        'name such as paper_rigid.yaml: a shipped config)',
    )
    p.add_argument('--duration', type=float, help='simulated seconds (overrides sim.duration)')
    p.add_argument('--output', help='bag folder (default bags/<config>_<UTC time>)')
    p.add_argument(
        '--force',
        action='store_true',
        help='write into an existing non-empty --output folder, replacing the bag there (default: refuse it)',
    )
    p.add_argument('--offline', action='store_true', help='simulate in-process, no ROS graph')
    p.add_argument(
        '--set',
        action='append',
        default=[],
        metavar='NODE.PARAM=VALUE',
        help='override one parameter of one node, e.g. controller.law=slotine_li',
    )
    p.add_argument(
        '--sweep',
        action='append',
        default=[],
        metavar='PARAM=V1,V2,...',
        help='run every combination (PARAM = NODE.PARAM or a controller parameter)',
    )
    p.add_argument(
        '--variant',
        choices=('sampled', 'continuous'),
        default='sampled',
        help='offline only: sampled (what the nodes do) or continuous (verification)',
    )
    return p


def parse_sweeps(items):
    sweeps = {}
    for item in items:
        key, sep, values = item.partition('=')
        if not sep or not values:
            raise ValueError(f"--sweep expects PARAM=V1,V2,..., got '{item}'")
        sweeps[key] = [yaml.safe_load(v) for v in values.split(',')]
    return sweeps


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        args.config = X.find_config(args.config)  # a bare name: a shipped config
        overrides = X.parse_set(args.set)
        sweeps = parse_sweeps(args.sweep)
        if args.variant == 'continuous' and not args.offline:
            raise ValueError('--variant continuous needs --offline (a ROS graph is sampled by nature)')
        output = args.output or X.default_output(args.config)
        if sweeps:
            from ..simulation.sweep import run_sweep

            run_sweep(
                args.config,
                sweeps,
                output,
                offline=args.offline,
                duration=args.duration,
                overrides=overrides,
                variant=args.variant,
            )
            return 0
        if args.offline:
            bag, metrics, res = X.run_offline(
                args.config, output, args.duration, overrides, args.variant, force=args.force
            )
            print(f'offline run ({args.variant}) of {args.config}: bag {bag}')
            X.print_summary('summary:', metrics)
            diverged = X.divergence_line(res)
            if diverged:  # the graph run's exit code and line (README "exit codes")
                print(
                    f'run_experiment: {diverged} (bag {bag}: analyze_bag shows the run up to the divergence)',
                    file=sys.stderr,
                )
                return 3
            return 0
        from ..launch import GraphError, PlantDiverged, run_graph

        try:
            bag = run_graph(
                args.config, output, duration=args.duration, overrides=overrides, force=args.force
            )
        except PlantDiverged as exc:
            print(
                f'run_experiment: {exc.summary} (bag {exc.bag}: analyze_bag shows the run up '
                'to the divergence)',
                file=sys.stderr,
            )
            return 3
        except GraphError as exc:
            print(f'run_experiment: {exc.summary} (logs: {exc.log_dir})', file=sys.stderr)
            return 1
        print(f'ROS graph run of {args.config}: bag {bag}')
        from ..analysis.bag_runs import analyze_bag
        from ..analysis.tables import format_table

        a = analyze_bag(bag)
        for note in a.notes:  # a recording with losses says so first
            if note.startswith('THE RECORDER LOST'):
                print(f'WARNING: {note}')
        # the full table has the loop's side too: achieved rate, misses, rejected inputs
        print(format_table([a]))
        print(a.summary())
        for note in a.notes:
            print(f'  note: {note}')
        if a.residual_note:
            print(f'  note: no dissipation residual: {a.residual_note}')
        return 0
    except (ValueError, OSError) as exc:
        print(f'run_experiment: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
