"""Rewrite the parameter tables of docs/parameters.md from robot_hinf_control.params (the one source).

    .venv/bin/python scripts/readme_params.py          # rewrite in place
    .venv/bin/python scripts/readme_params.py --check  # exit 1 if the tables are stale

The tables sit between `<!-- params:NODE -->` and `<!-- /params:NODE -->` markers, one pair
per node (sim, controller, recorder); the text around them is written by hand.
"""

import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
from robot_hinf_control.params import markdown_table  # noqa: E402

PARAMETERS_MD = os.path.join(ROOT, 'docs', 'parameters.md')
NODES = ('sim', 'controller', 'recorder')


def render(text):
    for node in NODES:
        begin, end = f'<!-- params:{node} -->', f'<!-- /params:{node} -->'
        pattern = re.compile(re.escape(begin) + '.*?' + re.escape(end), re.S)
        if not pattern.search(text):
            raise SystemExit(f'{PARAMETERS_MD}: no {begin} ... {end} markers')
        text = pattern.sub(lambda _: f'{begin}\n{markdown_table(node)}\n{end}', text)
    return text


def main():
    with open(PARAMETERS_MD, encoding='utf-8') as f:
        old = f.read()
    new = render(old)
    if '--check' in sys.argv:
        if new != old:
            print('docs/parameters.md parameter tables are stale: run scripts/readme_params.py')
            return 1
        return 0
    with open(PARAMETERS_MD, 'w', encoding='utf-8') as f:
        f.write(new)
    return 0


if __name__ == '__main__':
    sys.exit(main())
