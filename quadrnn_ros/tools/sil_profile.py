"""Where a SIL flight's time goes: the top functions by own time under cProfile.

``python -m quadrnn_ros sil --profile N`` flies under :mod:`cProfile` and prints the N
functions that took the most time of their own (not counting the functions they called);
:func:`profile_flight` returns the same table as a dict for the benchmark report
(:mod:`quadrnn_ros.tools.bench.profile`, ``docs/results.md``). cProfile slows pure-Python code
several times more than the C it calls, so the shares say where to look, not what a flight
costs without the profiler (its ``wall_s`` and real-time factor are under the profiler too).
"""

import cProfile
import os
import pstats

#: Rows of the table by default.
TOP = 20


def _function_name(key):
    """Return a short readable name of a pstats function key (file, line, name)."""
    filename, line, name = key
    if filename == '~':
        return name  # a built-in: '{built-in method ...}' or '{method ... of ... objects}'
    parts = filename.replace(os.sep, '/').split('/')
    for anchor in ('site-packages', 'quadrnn_ros'):
        if anchor in parts:
            index = len(parts) - 1 - parts[::-1].index(anchor)
            parts = parts[index + 1:] if anchor == 'site-packages' else parts[index:]
            break
    else:
        parts = parts[-2:]
    return f"{'/'.join(parts)}:{line}({name})"


def profile_table(stats, top=TOP):
    """Return {'total_s', 'rows'} of a :class:`pstats.Stats`: the ``top`` functions by own time.

    Each row: ``function`` (file:line(name)), ``calls``, ``own_s`` (time in the function
    itself), ``own_percent`` (of ``total_s``, the profiled time), ``cumulative_s`` (with what
    it called).
    """
    total = float(stats.total_tt)
    entries = sorted(stats.stats.items(), key=lambda item: item[1][2], reverse=True)[:top]
    rows = []
    for key, (_, calls, own, cumulative, _) in entries:
        rows.append({'function': _function_name(key), 'calls': int(calls), 'own_s': float(own),
                     'own_percent': 100.0 * float(own) / total if total > 0.0 else 0.0,
                     'cumulative_s': float(cumulative)})
    return {'total_s': total, 'rows': rows}


def profile_flight(duration=40.0, bring_up=True, seed=0, top=TOP, **kwargs):
    """Fly :func:`quadrnn_ros.tools.sil.fly` under cProfile; return its table and figures.

    Returns ``profile_table``'s dict plus ``duration_s`` (the flight phase), ``bring_up``,
    ``seed``, ``simulated_s`` (everything simulated: with the bring-up, the take-off and
    landing too), ``wall_s`` and ``real_time_factor`` of the flight loop under the profiler.
    """
    from quadrnn_ros.tools.sil import fly
    profiler = cProfile.Profile()
    profiler.enable()
    try:
        flight = fly(duration=duration, seed=seed, bring_up=bring_up, **kwargs)
    finally:
        profiler.disable()
    metrics = flight.metrics
    table = profile_table(pstats.Stats(profiler), top)
    simulated = metrics['real_time_factor'] * metrics['wall_s']
    table.update({'duration_s': float(duration), 'bring_up': bool(bring_up), 'seed': int(seed),
                  'simulated_s': float(simulated), 'wall_s': float(metrics['wall_s']),
                  'real_time_factor': float(metrics['real_time_factor'])})
    return table


def format_table(table):
    """Return the table as aligned text lines (the ``sil --profile`` output)."""
    lines = [f"profiled {table['total_s']:.2f} s; top {len(table['rows'])} functions by own "
             'time:', f"  {'own [s]':>8}  {'share':>6}  {'cumul. [s]':>10}  {'calls':>9}  "
             'function']
    for row in table['rows']:
        lines.append(f"  {row['own_s']:8.3f}  {row['own_percent']:5.1f}%  "
                     f"{row['cumulative_s']:10.3f}  {row['calls']:9d}  {row['function']}")
    return lines
