"""The ``figures`` section: the paper's figures drawn from the quality runs, as small PNGs."""

import os

from quadrnn_ros.tools.bench.common import module_missing


def compact_png(path, colours=64):
    """Rewrite the PNG at ``path`` with a palette of ``colours`` (about 4x smaller)."""
    from PIL import Image
    with Image.open(path) as image:
        palette = image.convert('RGB').quantize(colors=colours, method=Image.Quantize.MEDIANCUT)
    palette.save(path, optimize=True)


def draw_figures(kept, figures_dir, report_dir, progress):
    """Draw the paper's figures from the quality runs with :mod:`quadrnn_ros.tools.plotting`.

    Each file is listed with its ``path`` (as written) and its ``link`` (relative to
    ``report_dir``, the folder of the report).
    """
    missing = module_missing('quadrnn_ros.tools.plotting')
    if missing:
        return missing
    import matplotlib
    matplotlib.use('Agg')
    from quadrnn_ros.tools import plotting
    files = []
    for name, results in kept.items():
        if not results:
            continue
        progress(f'figures: {name}')
        for path in plotting.scenario_figures(name, results, figures_dir):
            compact_png(path)
            stem = os.path.splitext(os.path.basename(path))[0]
            files.append({'path': path, 'link': os.path.relpath(path, report_dir),
                          'title': stem.replace('_', ' ')})
    return {'what': ('Drawn by `quadrnn_ros.tools.plotting.scenario_figures` from the runs of the '
                     'control-quality section: the regulation study, and the lemniscate at the '
                     'wind closest to that of the paper; saved as palette PNGs of 64 colours.'),
            'files': files}
