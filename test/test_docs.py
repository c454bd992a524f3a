"""The documentation the code cites exists.

* Every equation tag ("(I1)", "(21)", "(Phi3)", "eq. 15") and section ("§2.6") cited in a
  docstring or comment of the package (robot_hinf_control/, sim_node/, and also test/,
  scripts/, bench/) is defined in docs/control-law.md: a tag is defined where it is printed
  in bold (**(I1)**) or closes a line of a displayed formula (a fenced block), a section by a
  numbered heading ("### 2.6 ...").
* Every "control-law.md §x" in the Markdown and YAML files names an existing section.
* No file of the repository (outside .git, .venv, bags and build products) points to the old
  shared design folder any more: the contract is docs/interfaces.md, the mathematics
  docs/control-law.md. (../shared/tools/check_bag.py is optional tooling and may be named.)

Pure text checks, well under a second.
"""

import ast
import os
import re


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONTROL_LAW = os.path.join(ROOT, 'docs', 'control-law.md')
INTERFACES = os.path.join(ROOT, 'docs', 'interfaces.md')
CODE_DIRS = ('robot_hinf_control', 'sim_node', 'test', 'scripts', 'bench')
SKIP_DIRS = {'.git', '.venv', 'bags', '__pycache__', '.pytest_cache', 'build', 'install', 'log'}
OLD_FOLDER = 'shared' + '/design/'  # split, so that this file does not match itself

# "(I1)", "(D)", "(CS)", "(P1)", "(Phi3)", "(B)", "(HJI)": a capital, at most two more letters,
# optional digits; "(21)": one or two digits, optionally a letter. Not after a name, quote or
# bracket, so calls and indexing such as q(0), x'(0), f(2) are not tags.
_NOT_AFTER = r"(?<![\w')\]])"
TAG = re.compile(_NOT_AFTER + r"\((?P<tag>[A-Z][A-Za-z]{0,2}[0-9]*|[0-9]{1,2}[a-z]?)\)(?!\w)")
EQ = re.compile(r"\beqs?\.\s*(?P<num>[0-9]{1,2}[a-z]?)\b")  # "eq. 15", "eqs. 24"
SECTION = re.compile(r"§(?P<sec>[0-9]+(?:\.[0-9]+)*)")
HEADING = re.compile(r"^#{2,6}\s+(?P<sec>[0-9]+(?:\.[0-9]+)*)\.?\s")
BOLD_TAG = re.compile(r"\*\*\((?P<tag>[^()*\s]+)\)\*\*")
LINE_END_TAG = re.compile(r"\((?P<tag>[^()\s]+)\)\s*$")

# Parenthesised letters or numbers in docstrings/comments that are not citations.
NOT_CITATIONS = (
    re.compile(r"header \(4\) \+ stamp \(8\)"),  # bag/cdr.py: byte counts
    re.compile(r"thhat[46] \(2\)"),  # elastic_law.py: block lengths
)


def definitions(path=CONTROL_LAW):
    """(tags, sections) defined in docs/control-law.md."""
    tags, sections = set(), set()
    fenced = False
    with open(path, encoding='utf-8') as f:
        for line in f:
            if line.lstrip().startswith('```'):
                fenced = not fenced
                continue
            m = HEADING.match(line)
            if m and not fenced:
                sections.add(m.group('sec'))
            tags.update(m.group('tag') for m in BOLD_TAG.finditer(line))
            if fenced:
                m = LINE_END_TAG.search(line)
                if m:
                    tags.add(m.group('tag'))
    return tags, sections


_STRING = re.compile(r"'(?:[^'\\\n]|\\.)*'|\"(?:[^\"\\\n]|\\.)*\"")


def doc_texts(path):
    """(line, text) of every comment and every string statement (docstrings) of a file.

    Docstrings from the statements of the syntax tree (expressions are not walked: fast);
    comments are what follows a '#' outside a one-line string literal (a '#' inside a
    triple-quoted string counts too, which only adds docstring text that is checked anyway).
    """
    with open(path, encoding='utf-8') as f:
        src = f.read()
    out = []
    for n, line in enumerate(src.splitlines(), 1):
        if '#' in line:
            code = _STRING.sub(lambda m: 'x' * len(m.group(0)), line)
            i = code.find('#')
            if i >= 0:
                out.append((n, line[i:]))
    stack = [ast.parse(src, path)]
    while stack:
        node = stack.pop()
        for field in ('body', 'orelse', 'finalbody', 'handlers'):
            for child in getattr(node, field, ()) or ():
                if (
                    isinstance(child, ast.Expr)
                    and isinstance(child.value, ast.Constant)
                    and isinstance(child.value.value, str)
                ):
                    out.append((child.lineno, child.value.value))
                elif isinstance(child, ast.AST):
                    stack.append(child)
    return out


def citations(text):
    """Tags and sections cited in one docstring or comment."""
    for pat in NOT_CITATIONS:
        text = pat.sub(' ', text)
    tags = {m.group('tag') for m in TAG.finditer(text)}
    tags |= {m.group('num') for m in EQ.finditer(text)}
    sections = {m.group('sec') for m in SECTION.finditer(text)}
    return tags, sections


def python_files():
    for d in CODE_DIRS:
        for dirpath, dirnames, filenames in os.walk(os.path.join(ROOT, d)):
            dirnames[:] = sorted(x for x in dirnames if x not in SKIP_DIRS)
            for name in sorted(filenames):
                if name.endswith('.py'):
                    yield os.path.join(dirpath, name)


def undefined_citations(files=None, defined=None):
    """['path:line: (tag)' ...] for every citation docs/control-law.md does not define."""
    tags, sections = defined or definitions()
    bad = []
    for path in files or python_files():
        rel = os.path.relpath(path, ROOT)
        for line, text in doc_texts(path):
            t, s = citations(text)
            bad += [f'{rel}:{line}: ({x})' for x in sorted(t - tags)]
            bad += [f'{rel}:{line}: §{x}' for x in sorted(s - sections)]
    return bad


def test_docs_exist_with_the_reserved_section():
    assert os.path.isfile(CONTROL_LAW) and os.path.isfile(INTERFACES)
    with open(INTERFACES, encoding='utf-8') as f:
        text = f.read()
    assert '## Extensions since the original contract' in text
    assert '## Realtime loop and failure handling' in text


def test_definitions_cover_the_core_tags():
    tags, sections = definitions()
    assert {'I1', 'I2', 'D', 'CS', '10', '15', '21', '24', '27', 'Phi3', 'Phi5'} <= tags
    assert {'0.2', '1.3', '1.4', '1.5', '2', '2.5', '2.6', '2.8', '5', '6.1', '6.4'} <= sections


def test_every_cited_tag_and_section_is_defined():
    bad = undefined_citations()
    assert not bad, (
        'cited in docstrings/comments but not defined in docs/control-law.md '
        '(bold **(tag)**, a tag closing a formula line, or a numbered heading):\n' + '\n'.join(bad)
    )


def test_markdown_and_yaml_sections_exist():
    _, sections = definitions()
    ref = re.compile(r"control-law\.md\)?\s*(§[0-9.]+(?:\s*(?:/|,|and)\s*§[0-9.]+)*)")
    bad = []
    for dirpath, dirnames, filenames in os.walk(ROOT):
        dirnames[:] = sorted(x for x in dirnames if x not in SKIP_DIRS)
        for name in filenames:
            if not name.endswith(('.md', '.yaml', '.yml')):
                continue
            path = os.path.join(dirpath, name)
            with open(path, encoding='utf-8') as f:
                for n, line in enumerate(f, 1):
                    for m in ref.finditer(line):
                        for s in SECTION.finditer(m.group(1)):
                            if s.group('sec') not in sections:
                                bad.append(f'{os.path.relpath(path, ROOT)}:{n}: §{s.group("sec")}')
    assert not bad, 'sections not in docs/control-law.md:\n' + '\n'.join(bad)


def test_nothing_points_to_the_old_shared_design_folder():
    needle = OLD_FOLDER.encode()
    bad = []
    for dirpath, dirnames, filenames in os.walk(ROOT):
        dirnames[:] = sorted(x for x in dirnames if x not in SKIP_DIRS and not x.endswith('.egg-info'))
        for name in filenames:
            if name.endswith(('.pyc', '.png', '.mcap')):
                continue
            path = os.path.join(dirpath, name)
            try:
                with open(path, 'rb') as f:
                    data = f.read()
            except OSError:
                continue
            if needle in data:
                bad.append(os.path.relpath(path, ROOT))
    assert not bad, (
        f'{OLD_FOLDER} no longer exists next to a clone; point to '
        f'docs/control-law.md / docs/interfaces.md instead: {bad}'
    )


# ------------------------------------------------------------------- the checks can fail


def test_the_checker_finds_bogus_citations(tmp_path):
    p = tmp_path / 'bogus.py'
    p.write_text(
        '"""Uses (I9), paper eq. 42 and §9.7; (I1) and §2.6 are fine."""\n'
        'x = f(2)  # indexing q(0) and (42) in a comment\n'
    )
    bad = undefined_citations([str(p)])
    got = {b.split(': ', 1)[1] for b in bad}
    assert got == {'(I9)', '(42)', '§9.7'}, bad


def test_the_parser_sees_definitions(tmp_path):
    md = tmp_path / 'law.md'
    md.write_text(
        '## 3. Three\n### 3.1 Sub\nsee **(Q7)**\n```\nv = 1     (17)\n```\ntext (18) is only mentioned\n'
    )
    tags, sections = definitions(str(md))
    assert tags == {'Q7', '17'} and sections == {'3', '3.1'}


# ------------------------------------------------------ links and generated tables

LINK = re.compile(r"(?<!!)\[[^\]]*\]\((?P<target>[^)\s]+)\)|!\[[^\]]*\]\((?P<image>[^)\s]+)\)")


def _slug(heading):
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces to '-'."""
    s = heading.strip().lower()
    s = re.sub(r"[^\w\- ]", '', s)
    return s.replace(' ', '-')


def anchors(path):
    out, fenced = set(), False
    with open(path, encoding='utf-8') as f:
        for line in f:
            if line.lstrip().startswith('```'):
                fenced = not fenced
            elif not fenced and re.match(r"#{1,6}\s", line):
                slug, n = _slug(line.lstrip('#')), 1
                while slug in out:  # repeated headings get -1, -2, ...
                    slug, n = f'{_slug(line.lstrip("#"))}-{n}', n + 1
                out.add(slug)
    return out


def broken_links(paths):
    """['file:line: target (why)'] for every relative link or image that does not resolve."""
    bad = []
    for path in paths:
        fenced = False
        with open(path, encoding='utf-8') as f:
            for n, line in enumerate(f, 1):
                if line.lstrip().startswith('```'):
                    fenced = not fenced
                if fenced:
                    continue
                for m in LINK.finditer(line):
                    target = m.group('target') or m.group('image')
                    if re.match(r"[a-z]+:", target):  # http:, https:, mailto:
                        continue
                    file_part, _, anchor = target.partition('#')
                    dest = (
                        os.path.normpath(os.path.join(os.path.dirname(path), file_part))
                        if file_part
                        else path
                    )
                    where = f'{os.path.relpath(path, ROOT)}:{n}: {target}'
                    if not os.path.exists(dest):
                        bad.append(f'{where} (no such file)')
                    elif anchor and dest.endswith('.md') and anchor not in anchors(dest):
                        bad.append(f'{where} (no heading with that anchor)')
    return bad


def user_docs():
    docs = os.path.join(ROOT, 'docs')
    return [os.path.join(ROOT, 'README.md'), os.path.join(ROOT, 'CONTRIBUTING.md')] + sorted(
        os.path.join(docs, x) for x in os.listdir(docs) if x.endswith('.md')
    )


def test_every_relative_link_in_the_readme_and_docs_resolves():
    bad = broken_links(p for p in user_docs() if os.path.isfile(p))
    assert not bad, 'broken relative links:\n' + '\n'.join(bad)


def test_the_link_checker_finds_broken_links(tmp_path):
    (tmp_path / 'b.md').write_text('# A title, here\n## Sub (x)\n')
    (tmp_path / 'a.md').write_text(
        '[ok](b.md) [ok](b.md#a-title-here) [ok](b.md#sub-x) '
        '[web](https://x.invalid/y)\n[no](c.md) [no](b.md#nope)\n'
        '```\n[in code](z.md)\n```\n![img](fig.png)\n'
    )
    got = [b.split(': ', 1)[1] for b in broken_links([str(tmp_path / 'a.md')])]
    assert got == [
        'c.md (no such file)',
        'b.md#nope (no heading with that anchor)',
        'fig.png (no such file)',
    ], got


def test_the_readme_is_a_front_door():
    with open(os.path.join(ROOT, 'README.md'), encoding='utf-8') as f:
        text = f.read()
    assert text.count('\n') <= 220, 'README.md: keep it short, move details to docs/'
    assert 'bash scripts/main.sh' in text and 'bash scripts/test.sh' in text
    # the nodes' --help points at these two sections (robot_hinf_control/nodes/usage.py)
    assert '\n### The nodes\n' in text and '\n## Parameters\n' in text
    assert not re.search(r"\bissue \d+", text, re.I), 'no issue numbers in user docs'


def test_parameter_tables_in_docs_are_current():
    """docs/parameters.md's tables are what scripts/readme_params.py renders from params.py."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        'readme_params', os.path.join(ROOT, 'scripts', 'readme_params.py')
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    with open(mod.PARAMETERS_MD, encoding='utf-8') as f:
        text = f.read()
    for node in mod.NODES:
        assert f'<!-- params:{node} -->' in text and f'<!-- /params:{node} -->' in text
    assert mod.render(text) == text, (
        'docs/parameters.md parameter tables are stale: run .venv/bin/python scripts/readme_params.py'
    )


def test_the_ros_marker_follows_imports(tmp_path):
    """test/conftest.py: what starts nodes, processes or DDS is `ros`, the pure core is not."""
    import conftest

    cases = {
        'pure': 'import numpy\nfrom robot_hinf_control.control import laws\n',
        'rclpy': 'def f():\n    import rclpy\n',
        'proc': 'from subprocess import run\n',
        'shell': 'from robot_hinf_control.nodes import usage\n',
        'launch': 'from robot_hinf_control import launch\n',
        'helper': 'import ros_fixtures\n',
    }
    got = {}
    for name, src in cases.items():
        p = tmp_path / f'{name}.py'
        p.write_text(src)
        got[name] = conftest.is_ros_module(str(p))
    assert got == {
        'pure': False,
        'rclpy': True,
        'proc': True,
        'shell': True,
        'launch': True,
        'helper': True,
    }, got
