"""The benchmark behind ``python -m quadrnn_ros bench``: one module per part of the report.

:func:`main` and :func:`run_bench` (:mod:`.runner`) measure the chosen sections and rewrite
``docs/results.md``. Each section is a function that returns a JSON-ready dict; a section whose
module does not exist yet returns ``{'status': 'not measured', 'reason': '<module> missing'}``,
never a number:

* ``machine`` (:mod:`.machine`): CPU, cores, Python/numpy/rclpy versions, date, git commit.
* ``headline`` (:mod:`.headline`): the section VI headline on the realistic plant: the lockstep
  sim-in-the-loop (:func:`quadrnn_ros.tools.sil.fly`, its default realistic M100) flying the
  40 s lemniscate in the paper's 2.85 m/s wind over several seeds (sensor noise, turbulence,
  RNN initial weights), rnn and classical; the maximum error over the seeds beside the paper's
  hardware figures, and the paper's "less u1 effort" claim checked on these flights and on the
  regulation study.
* ``matrix`` (:mod:`.matrix`): the robustness matrix (:mod:`quadrnn_ros.tools.robustness`)
  summarised: a table per controller and a heat map of the max error per cell; reused from
  ``docs/robustness_matrix.json`` when that file is current (its cells and controllers are
  today's), else flown here.
* ``compute`` (:mod:`.compute`, the latency in :mod:`.latency`): controller tick for 3/5/10/20
  neurons (plus classical and pid), physics step, the offline regulation run's wall time and
  real-time factor, state-in to setpoint-out latency of the controller node (one process, two
  processes), and the sim-in-the-loop real-time factor.
* ``profile`` (:mod:`.sil_profile`): the sim-in-the-loop under cProfile, the top 20 functions
  by own time of ``make demo``'s flight, today and (carried over) before the SIL speed-up.
* ``quality`` (:mod:`.quality`): rnn, classical and pid on the regulation study and on the
  lemniscate at several mean wind speeds; per-axis RMS and max error, RMS effort, ratios.
* ``robustness`` (:mod:`.campaign`): the Monte Carlo fault campaign's summary.
* ``figures`` (:mod:`.figures`): the paper's figures of the regulation study and of the
  lemniscate at the paper's wind, drawn by :mod:`quadrnn_ros.tools.plotting` from the quality
  runs.

Every derived figure (centimetres, ratios, real-time factors, PASS/MISS against the targets,
:data:`.common.TARGETS`) is computed in these modules and stored in the dict;
:mod:`quadrnn_ros.tools.report` only formats it. All flights are simulated.
"""

from quadrnn_ros.tools.bench.runner import main, run_bench

__all__ = ['main', 'run_bench']
