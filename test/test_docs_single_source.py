"""Every measured figure in docs/ is printed in one file; the others link to it.

A figure is a number with a unit in the prose (``8.56 cm``; a group sharing one unit, ``0.3 /
0.6 s`` or ``4.9-8.6 cm``, is one figure, also matched against a table cell to two significant
digits). Centimetres and millimetres are always measured here (errors); in other units a figure
counts as measured when it has a decimal point (``0.108 s``), whole numbers there being rates,
delays and ranges we chose (``50 Hz``, ``30 ms``, ``20 %``). :data:`DESIGN_CONSTANTS` names the
few chosen values that look measured. A table row sharing :data:`SHARED_VALUES` values with a
row of another file restates its table. The README may print figures of docs/results.md (its
headline, in its first 40 lines) and design constants, nothing else.
"""

import collections
import json
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parent.parent
DOCS = ROOT / 'docs'

UNITS = r'(?:cm|mm|ms|us|%|rad/s|m/s\^2|m/s|s|Hz|dB|deg|x)'
NUMBER = r'\d+(?:\.\d+)?'
SEPARATOR = r'(?:\s*(?:/|,|\.\.|-|to)\s*)'
FIGURE = re.compile(r'(?<![\w.\-/])(' + NUMBER + r'(?:' + SEPARATOR + NUMBER + r')*)\s?('
                    + UNITS + r')(?![\w/^])')
#: Chosen values (conditions, parameters, targets, bounds), not measurements.
DESIGN_CONSTANTS = {
    ('10', 'cm'),  # the headline's target, max error per axis
    ('1', 'cm'),  # "better / worse by more than 1 cm", the comparison's threshold
    ('2.85', 'm/s'),  # the paper's section VI wind, the studies' condition
    ('7.07', 'rad/s'),  # ETH's identified attitude loop, grid A's M100 cells
    ('11.5', 'rad/s'),  # the realistic preset's attitude loop (identified on the real logs)
    ('0.1', 's'), ('0.15', 's'), ('0.2', 's'), ('0.25', 's'), ('0.3', 's'), ('0.4', 's'),
    ('0.5', 's'), ('0.6', 's'), ('1.5', 's'), ('2.5', 's'), ('0.03', 's'),  # parameters
    ('0.2', 'm/s'), ('0.5', 'm/s'), ('0.1', 'rad/s'),  # parameters
    ('0.8', 'rad/s'),  # the heading lemniscate's largest yaw rate, a property of the path
}
#: Two table rows of two files sharing this many measured values restate one table.
SHARED_VALUES = 5
#: One value measuring two different things in two files (file: what it is there). Each entry
#: must still occur in two files (``test_every_coincidence_is_still_one``).
COINCIDENT = {
    ('0.27', 's'): 'method: the learnt lead on y; safety: a stuck sensor braked after',
    ('1', 'mm'): 'interfaces: ROS-free loop against the SIL; method: margins of single cells',
    ('2', 'mm'): 'method: acceptance margins; safety: the ideal-plant tracking of a test',
    ('2.8', 'cm'): 'deployment: an RMS of the bridge tests; method: a swing of the lead',
    ('35', 'cm'): 'interfaces: the first-order emulation; robustness: a computed offset',
    ('5.0', 'cm'): 'robustness: integral action in one exact cell; safety: the blackout test',
    ('7.1', 'cm'): 'method: one engagement-ramp seed; robustness: a grid B cell',
    ('8', 'cm'): 'baselines: the regulation study; safety: test bounds',
    ('8.0', 'cm'): 'method: engagement-ramp seeds; robustness: a prototype in cell 12',
}


def _rounded(cell):
    """Return a table cell's number to two significant digits (8.56 and 8.6 are one figure)."""
    return '%.2g' % float(cell)


def figures(text):
    """Return {figure: [line, ...]} of the measured figures of a markdown text."""
    found = collections.defaultdict(list)
    for number, line in enumerate(text.splitlines(), start=1):
        if line.lstrip().startswith('|'):
            cells = [cell.strip() for cell in line.strip().strip('|').split('|')]
            values = tuple(_rounded(c) for c in cells[1:] if re.fullmatch(r'-?\d+\.\d+', c))
            if len(values) >= 2:
                found[('row', cells[0]) + values].append(number)
            for cell in cells[1:]:
                group = re.findall(NUMBER, cell)
                if re.fullmatch(NUMBER + r'(?:' + SEPARATOR + NUMBER + r')+', cell) and any(
                        '.' in value for value in group):
                    found[('group',) + tuple(map(_rounded, group))].append(number)
        for match in FIGURE.finditer(line):
            unit = match.group(2)
            values = tuple(re.findall(NUMBER, match.group(1)))
            key = (' / '.join(values), unit)
            if key in DESIGN_CONSTANTS:
                continue
            if unit in ('cm', 'mm') or any('.' in value for value in values):
                found[key].append(number)
                if len(values) >= 2:
                    # A group in cm may restate a table cell (whose unit is in the header).
                    unit_key = () if unit in ('cm', 'mm') else (unit,)
                    found[('group',) + unit_key + tuple(map(_rounded, values))].append(number)
    return found


def docs_figures(folder=DOCS):
    """Return {file name: figures(text)} of every markdown file of ``folder``."""
    return {path.name: figures(path.read_text(encoding='utf-8'))
            for path in sorted(folder.glob('*.md'))}


def printed_twice(per_file):
    """Return the figures found in more than one file, with where."""
    where = collections.defaultdict(list)
    for name, found in per_file.items():
        for key, lines in found.items():
            where[key].append('%s:%s' % (name, ','.join(map(str, lines))))
    return {key: places for key, places in where.items() if len(places) > 1}


def test_no_measured_figure_is_printed_in_two_docs_files():
    twice = {key: places for key, places in printed_twice(docs_figures()).items()
             if key not in COINCIDENT}
    report = '\n'.join('%s %s: %s' % (key[0], ' '.join(key[1:]), '  '.join(places))
                       for key, places in sorted(twice.items()))
    assert not twice, 'printed in two docs files (keep one, link from the other):\n' + report


def table_rows(text):
    """Return [(line, {measured value, ...})] of the table rows of a markdown text.

    The values are every number with a decimal point in the row's cells, to two significant
    digits, so a row restated with other labels, rounding or column layout shares them.
    """
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        if line.lstrip().startswith('|'):
            values = {_rounded(v) for v in re.findall(r'\d+\.\d+', line)} - {'0', '1'}
            rows.append((number, values))
    return rows


def shared_rows(folder=DOCS, least=SHARED_VALUES):
    """Return the pairs of table rows in two files sharing at least ``least`` values."""
    rows = {path.name: table_rows(path.read_text(encoding='utf-8'))
            for path in sorted(folder.glob('*.md'))}
    names = sorted(rows)
    found = []
    for i, first in enumerate(names):
        for second in names[i + 1:]:
            for line_a, values_a in rows[first]:
                for line_b, values_b in rows[second]:
                    if len(values_a & values_b) >= least:
                        found.append('%s:%d %s:%d' % (first, line_a, second, line_b))
    return found


def test_no_table_row_is_printed_in_two_docs_files():
    found = shared_rows()
    assert not found, 'table rows restated in another file (link instead):\n' + '\n'.join(found)


def test_every_coincidence_is_still_one():
    twice = printed_twice(docs_figures())
    assert sorted(set(COINCIDENT) - set(twice)) == []


def test_readme_prints_only_figures_of_results_md():
    results = set(re.findall(NUMBER, (DOCS / 'results.md').read_text(encoding='utf-8')))
    readme = figures((ROOT / 'README.md').read_text(encoding='utf-8'))
    foreign = sorted(key for key in readme if key[0] not in ('group', 'row')
                     and not set(key[0].split(' / ')) <= results)
    assert not foreign, 'README figures not in docs/results.md: %s' % foreign


def test_readme_is_short_and_opens_with_the_headline_of_results():
    lines = (ROOT / 'README.md').read_text(encoding='utf-8').splitlines()
    assert len(lines) <= 160
    headline = json.loads((DOCS / 'results.json').read_text(encoding='utf-8'))['headline']
    errors = headline['controllers']['rnn']['max_error_cm']
    printed = ' / '.join('%.3g' % value for value in errors) + ' cm'  # as results.md prints it
    assert printed in '\n'.join(lines[:40])


def test_the_check_finds_a_figure_printed_twice(tmp_path):
    (tmp_path / 'a.md').write_text('The max error is 8.56 cm (x), 0.9 % of it.\n')
    (tmp_path / 'b.md').write_text('As measured: 8.56 cm on x, at 50 Hz.\n'
                                   '| rnn | 6.12 | 9.03 | 0.5 |\n')
    (tmp_path / 'c.md').write_text('| rnn | 6.1 | 9.0 | 0.50 |\n10 cm target, 30 ms.\n')
    twice = printed_twice(docs_figures(tmp_path))
    assert set(twice) == {('8.56', 'cm'), ('row', 'rnn', '6.1', '9', '0.5')}


def test_the_check_finds_a_table_restated_with_other_columns(tmp_path):
    (tmp_path / 'a.md').write_text('| rnn | 0.306 | 0.919 | 2.85 | 2.22 | 8.03 | 23.1 | no |\n')
    (tmp_path / 'b.md').write_text('| lemniscate | rnn | 0.31 / 0.26 / 0.92 | 2.85 / 2.22 / 8.03 '
                                   '| 23.13 |\n| other | 2.85 | 2.22 | 23.1 |\n')
    assert shared_rows(tmp_path) == ['a.md:1 b.md:1']


def test_a_group_of_numbers_is_one_figure():
    found = figures('max 8.56 / 8.24 / 8.37 cm, 4.9-8.6 cm and 0.3 / 0.6 s; 50 Hz, 20 %\n')
    assert set(found) == {('8.56 / 8.24 / 8.37', 'cm'), ('4.9 / 8.6', 'cm'), ('0.3 / 0.6', 's'),
                          ('group', '8.6', '8.2', '8.4'), ('group', '4.9', '8.6'),
                          ('group', 's', '0.3', '0.6')}
