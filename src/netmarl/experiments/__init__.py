"""Experiment tooling: sweeps (local pool or Ray), figures and the reproduction report.

* :mod:`netmarl.experiments.sweep`: the sweep file schema, its expansion into run points and the
  executors (``netmarl sweep``);
* :mod:`netmarl.experiments.collect`: read a runs root into the small tables the figures and the
  report are made from (and export them as CSV);
* :mod:`netmarl.experiments.stats`: moving average, interquartile mean, bootstrap intervals;
* :mod:`netmarl.experiments.plots`: the paper's figures (``netmarl plot``);
* :mod:`netmarl.experiments.report`: Tables 1 and 2 beside the paper's numbers
  (``netmarl report``).

Nothing here is imported by the training code; importing this package has no side effects.
"""

__all__: list[str] = []
