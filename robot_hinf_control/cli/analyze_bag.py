"""analyze_bag BAG [BAG ...] [--plots DIR] [--json FILE|-] [--window T0:T1] [--allow-truncated]
[--topic NAME=BAGTOPIC ...]

Prints one metrics table, one column per bag (interfaces.md, "Command-line tools"; every
quantity is defined in robot_hinf_control/analysis/report.py), the run_experiment summary lines
of each bag, and what each bag lacks. --plots writes the PNG figures (all bags
overlaid), --json every metric (with "-" the JSON alone goes to stdout, the table to
stderr). --topic reads a contract topic from another bag topic (a remapped recording). A bag
whose stamps go back (a sim restart mid-recording) gives one column per run (BAG#1, BAG#2).
A bag that cannot be read is reported by name on stderr; the exit code is then 1 (2: bad
command line). URDF arms (model urdf) are analysed on the joints the controller's URDF and
``joints`` name (per-joint columns, the residual from the controller's URDF with the true
parameters of sim/true_parameters; robot_hinf_control.analysis).
"""

import argparse
import json
import os
import sys


def build_parser():
    p = argparse.ArgumentParser(
        prog='analyze_bag',
        description=__doc__.split('\n\n')[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        'bags',
        nargs='+',
        metavar='BAG',
        help='bag folder (or .mcap file); a folder of bags (a sweep) means all of them',
    )
    p.add_argument('--plots', metavar='DIR', help='write PNG figures into DIR')
    p.add_argument('--json', metavar='FILE', help='write every metric as JSON ("-" = stdout)')
    p.add_argument(
        '--window',
        metavar='T0:T1',
        help='late window in seconds of stamp time (default: the last half; '
        'either side may be omitted, e.g. 5:)',
    )
    p.add_argument(
        '--allow-truncated',
        action='store_true',
        help='analyse the complete part of a truncated bag instead of failing',
    )
    p.add_argument(
        '--topic',
        action='append',
        default=[],
        metavar='NAME=BAGTOPIC',
        help='read contract topic NAME from bag topic BAGTOPIC, e.g. joint_states=/my_states (repeatable)',
    )
    return p


def expand_bags(paths):
    """A folder that is not a bag but holds bags (a sweep's output) stands for those bags."""
    out = []
    for p in paths:
        if (
            os.path.isdir(p)
            and not os.path.isfile(os.path.join(p, 'metadata.yaml'))
            and not any(f.endswith('.mcap') for f in os.listdir(p))
        ):
            subs = sorted(
                os.path.join(p, d)
                for d in os.listdir(p)
                if os.path.isfile(os.path.join(p, d, 'metadata.yaml'))
            )
            if subs:
                out.extend(subs)
                continue
        out.append(p)
    return out


def _column_names(paths):
    base = [os.path.basename(os.path.normpath(p)) or p for p in paths]
    return [b if base.count(b) == 1 else p for b, p in zip(base, paths)]


def main(argv=None):
    args = build_parser().parse_args(argv)
    from ..analysis import topics as A
    from ..analysis.bag_runs import analyze_bag_runs
    from ..analysis.metrics import format_summary
    from ..analysis.tables import format_table
    from ..analysis.evaluate import parse_window

    try:
        window = parse_window(args.window)
        topics = A.parse_topic_map(args.topic)
    except ValueError as exc:
        print(f'analyze_bag: error: {exc}', file=sys.stderr)
        return 2
    # --json -: stdout carries the JSON document only; everything else goes to stderr
    out = sys.stderr if args.json == '-' else sys.stdout
    results, failed = [], []
    for path in expand_bags(args.bags):
        try:
            results.extend(
                analyze_bag_runs(path, window, allow_truncated=args.allow_truncated, topics=topics)
            )
        except A.BagError as exc:
            print(f'analyze_bag: error: {exc}', file=sys.stderr)
            failed.append(path)
        except KeyboardInterrupt:
            return 130
        except Exception as exc:  # noqa: BLE001 - name the bag, no traceback
            print(f'analyze_bag: error: {path}: {type(exc).__name__}: {exc}', file=sys.stderr)
            failed.append(path)
    if results:
        names = _column_names([a.name for a in results])
        print(format_table(results, names), file=out)
        for name, a in zip(names, results):
            print(file=out)
            print(format_summary(a.metrics, title=f'summary {name}: {a.label}'), file=out)
            for note in a.notes:
                print(f'  note: {note}', file=out)
            if a.residual_note:
                print(f'  note: no dissipation residual: {a.residual_note}', file=out)
        try:
            if args.plots:
                from ..analysis.figures import make_figures

                paths = make_figures(results, args.plots)
                print(f'\nfigures: {", ".join(paths)}', file=out)
            if args.json:
                doc = {'bags': {n: a.as_dict() for n, a in zip(names, results)}, 'failed': failed}
                text = json.dumps(doc, indent=1, allow_nan=False)
                if args.json == '-':
                    print(text)
                else:
                    with open(args.json, 'w') as f:
                        f.write(text + '\n')
                    print(f'metrics: {args.json}', file=out)
        except OSError as exc:
            print(f'analyze_bag: error: {exc}', file=sys.stderr)
            return 1
        except Exception as exc:  # noqa: BLE001 - a figure bug must not hide the table
            print(
                f'analyze_bag: error while writing figures/JSON: {type(exc).__name__}: {exc}', file=sys.stderr
            )
            return 1
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
