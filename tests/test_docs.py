"""The docs against the project: the README links every docs page and stays short, every
relative link resolves (file and heading), the driver-contract page's topic table and the
exit-status table agree with the code, every `ros2 run` and `ros2 launch` names something that
exists, and benchmark figures have their one place."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from builtin_interfaces.msg import Time
from test_packaging import console_scripts

from pneu_contract import contract, messages
from pneu_runtime.status import ExitStatus

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / 'README.md'
DOCS = ROOT / 'docs'
PAGES = sorted(DOCS.glob('*.md'))
PACKAGE_READMES = sorted((ROOT / 'src').glob('*/README.md'))
ALL_DOCS = [README, *PAGES, *PACKAGE_READMES]
DOC_IDS = [str(p.relative_to(ROOT)) for p in ALL_DOCS]
MAX_README_LINES = 150
LINK = re.compile(r'\[[^\]]*\]\(([^)\s]+)\)')
BENCH_BEGIN, BENCH_END = '<!-- make bench: begin -->', '<!-- make bench: end -->'


def without_code(text: str) -> str:
    """``text`` without its fenced code blocks (a link inside one is no link)."""
    return re.sub(r'^```.*?^```', '', text, flags=re.S | re.M)


def slug(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r'[`*_]', '', heading.strip().lower())
    return re.sub(r'[^\w\- ]', '', text).replace(' ', '-')


def anchors(path: Path) -> set:
    return {slug(line.lstrip('#')) for line in without_code(path.read_text()).splitlines()
            if line.startswith('#')}


def table(text: str, first_header: str) -> list[list[str]]:
    """The body rows (cells stripped) of the Markdown table whose first header is
    ``first_header``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines)
                 if line.startswith('|') and line.strip('| ').split('|')[0].strip()
                 == first_header)
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith('|'):
            break
        rows.append([cell.strip() for cell in line.strip().strip('|').split('|')])
    return rows


def code(cell: str) -> str:
    """The first backticked text of a cell."""
    match = re.search(r'`([^`]+)`', cell)
    assert match, f'no `name` in table cell {cell!r}'
    return match.group(1)


@pytest.mark.parametrize('page', PAGES, ids=[p.name for p in PAGES])
def test_every_docs_page_is_linked_from_the_readme(page):
    links = {target.split('#')[0] for target in LINK.findall(README.read_text())}
    assert f'docs/{page.name}' in links


def test_the_readme_is_short():
    lines = len(README.read_text().splitlines())
    assert lines <= MAX_README_LINES, f'README.md has {lines} lines (at most {MAX_README_LINES})'


@pytest.mark.parametrize('doc', ALL_DOCS, ids=DOC_IDS)
def test_relative_links_resolve(doc):
    broken = []
    for target in LINK.findall(without_code(doc.read_text())):
        if re.match(r'[a-z]+:', target):
            continue  # https:, mailto: ...
        file, _, anchor = target.partition('#')
        path = (doc.parent / file).resolve() if file else doc
        if not path.exists():
            broken.append(f'{target}: no such file')
        elif anchor and path.suffix == '.md' and anchor not in anchors(path):
            broken.append(f'{target}: no heading #{anchor} in {path.name}')
    assert not broken, f'{doc.relative_to(ROOT)}: ' + '; '.join(broken)


def contract_topics() -> set:
    """Every topic name ``pneu_contract.contract`` defines (``*_TOPIC`` and ``*_TOPICS``)."""
    found = set()
    for name, value in vars(contract).items():
        if name.endswith('_TOPIC'):
            found.add(value)
        elif name.endswith('_TOPICS'):
            found.update(value)
    return found


def message_types() -> dict:
    """{topic: ROS type name} of the messages ``pneu_contract.messages`` builds for each."""
    state, pressure_1, pressure_2 = messages.state_messages(0, 0.0, 0.0, 1e5, 1e5, 0.0)
    built = {
        contract.STATE_TOPIC: state,
        contract.PRESSURE_TOPICS[0]: pressure_1,
        contract.PRESSURE_TOPICS[1]: pressure_2,
        contract.COMMAND_TOPIC: messages.command_message(0, 2.5),
        contract.SETPOINT_TOPIC: messages.setpoint_message(0.0),
        contract.DIAGNOSTICS_TOPIC: messages.diagnostics_message(Time(), 'n', 'h', 'ok', '', {}),
        contract.CLOCK_TOPIC: messages.clock_message(0),
        contract.RECORDED_TOPIC: messages.time_message(0),
    }
    return {topic: f'{type(m).__module__.split(".")[0]}/msg/{type(m).__name__}'
            for topic, m in built.items()}


def driver_topic_table() -> dict:
    """{topic: (type, required)} of docs/driver-contract.md's topic table."""
    rows = table((DOCS / 'driver-contract.md').read_text(), 'topic')
    return {code(row[0]): (code(row[1]), row[3]) for row in rows}


def test_the_driver_contract_table_names_every_contract_topic():
    assert sorted(driver_topic_table()) == sorted(contract_topics())


@pytest.mark.parametrize('topic', sorted(contract_topics()), ids=sorted(contract_topics()))
def test_the_driver_contract_table_matches_the_contract(topic):
    page = driver_topic_table()
    if topic not in page:
        pytest.fail(f'{topic} is not in the topic table of docs/driver-contract.md')
    kind, required = page[topic]
    assert kind == message_types()[topic]
    assert kind == contract.TOPIC_TYPES[topic]  # what check_driver demands of a driver
    # Required: what check_driver checks a driver for, less the optional streams.
    must = topic in contract.DRIVER_TOPICS and topic not in contract.OPTIONAL_STREAMS
    assert required == ('yes' if must else 'no')
    if topic in contract.REQUIRED_STREAMS:
        assert required == 'yes'


def test_the_exit_status_table_equals_exit_status():
    rows = table((DOCS / 'running.md').read_text(), 'status')
    page = [(int(row[0]), code(row[1])) for row in rows]
    assert page == [(int(s), s.name) for s in ExitStatus]
    assert all(row[2] for row in rows), 'every exit status needs its meaning'


def commands(pattern: str) -> list[tuple[str, str, str]]:
    """(doc, first word, second word) of every match of ``pattern`` in the docs."""
    return [(str(doc.relative_to(ROOT)), *match)
            for doc in ALL_DOCS for match in re.findall(pattern, doc.read_text())]


RUNS = commands(r'ros2 run ([a-z_]+) ([a-z_|]+)')


@pytest.mark.parametrize('doc, package, executables', RUNS,
                         ids=[f'{d}:{p}:{e}' for d, p, e in RUNS])
def test_ros2_run_names_a_declared_executable(doc, package, executables):
    declared = console_scripts()
    for executable in executables.split('|'):  # `ros2 run pkg a|b` names a and b
        assert (package, executable) in declared, f'{doc}: ros2 run {package} {executable}'


LAUNCHES = commands(r'ros2 launch ([a-z_]+) ([\w.]+\.(?:xml|py|yaml))')


@pytest.mark.parametrize('doc, package, launch_file', LAUNCHES,
                         ids=[f'{d}:{p}:{f}' for d, p, f in LAUNCHES])
def test_ros2_launch_names_an_existing_launch_file(doc, package, launch_file):
    assert (ROOT / 'src' / package / 'launch' / launch_file).is_file(), \
        f'{doc}: ros2 launch {package} {launch_file}'


def test_benchmark_figures_have_one_block_on_the_benchmarks_page():
    """``make bench`` writes its figures between the two markers, and only there."""
    text = (DOCS / 'benchmarks.md').read_text()
    assert text.count(BENCH_BEGIN) == 1 and text.count(BENCH_END) == 1
    assert text.index(BENCH_BEGIN) < text.index(BENCH_END)
    elsewhere = [str(d.relative_to(ROOT)) for d in ALL_DOCS if d.name != 'benchmarks.md'
                 and BENCH_BEGIN in d.read_text()]
    assert not elsewhere


SWEEP_REPORT = DOCS / 'sweep-report'


@pytest.mark.parametrize('column, study', [(1, 'random'), (2, 'sobol')],
                         ids=['random', 'sobol'])
def test_the_sweep_reports_probabilities_are_those_of_its_summaries(column, study):
    """The hand-written report quotes P(holds) and its 95 % interval of each conclusion; they
    must be the committed summary.json's (to its 3 decimals), so a study written again cannot
    leave a stale figure on the page."""
    import json

    summary = json.loads((SWEEP_REPORT / study / 'summary.json').read_text())
    rows = table((SWEEP_REPORT / 'README.md').read_text(), 'conclusion')
    assert len(rows) == len(summary['conclusions'])
    for row, found in zip(rows, summary['conclusions'].values(), strict=True):
        low, high = found['interval_95']
        assert row[column].split()[0] == f'{found["probability"]:.3f}', row
        assert f'({low:.3f}-{high:.3f})' in row[column], row
    for row in table((SWEEP_REPORT / 'README.md').read_text(),
                     'conclusion, judged on every response'):
        found = summary['conclusions'][row[0].strip('()')]['on_every_response']
        low, high = found['interval_95']
        assert row[column] == (f'{found["probability"]:.3f} ({low:.3f}-{high:.3f}) of '
                               f'{found["tested"]:,}'), row


def test_the_sweep_pages_dask_settings_are_the_sweeps_own():
    """docs/sweep.md's configuration file for a cluster started by hand holds exactly the
    settings the sweep's own LocalCluster starts with (engine.QUIET_DASK)."""
    import yaml

    from pneu_offline.sweep import engine

    block = re.search(r'```yaml\n(distributed:.*?)```', (DOCS / 'sweep.md').read_text(),
                      re.S).group(1)

    def dotted(tree, prefix=''):
        for key, value in tree.items():
            if isinstance(value, dict):
                yield from dotted(value, f'{prefix}{key}.')
            else:
                yield f'{prefix}{key}', value

    assert dict(dotted(yaml.safe_load(block))) == engine.QUIET_DASK
