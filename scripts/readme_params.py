"""Rewrite the README's parameter tables from robot_hinf_control.params (the one source).

    .venv/bin/python scripts/readme_params.py          # rewrite in place
    .venv/bin/python scripts/readme_params.py --check  # exit 1 if the README is stale
"""
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from robot_hinf_control.params import markdown_table  # noqa: E402

README = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'README.md')


def render(text):
    for node in ('sim', 'controller', 'recorder'):
        begin, end = f'<!-- params:{node} -->', f'<!-- /params:{node} -->'
        pattern = re.compile(re.escape(begin) + '.*?' + re.escape(end), re.S)
        text = pattern.sub(lambda _: f'{begin}\n{markdown_table(node)}\n{end}', text)
    return text


def main():
    with open(README) as f:
        old = f.read()
    new = render(old)
    if '--check' in sys.argv:
        if new != old:
            print('README parameter tables are stale: run scripts/readme_params.py')
            return 1
        return 0
    with open(README, 'w') as f:
        f.write(new)
    return 0


if __name__ == '__main__':
    sys.exit(main())
