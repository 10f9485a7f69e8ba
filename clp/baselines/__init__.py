"""Baseline recognizers measured against CLPs on the same data and decision rule.

* :mod:`clp.baselines.dmp` — DMP with the phase variable (§II.A): needs the
  true start and a duration (the training set's mean);
* :mod:`clp.baselines.dtw` — nearest neighbour of the observed prefix among
  the training demonstrations with open-end dynamic time warping.

Both produce :class:`clp.evaluation.Trace` objects, so decisions, sweeps and
metrics are computed exactly as for CLPs.
"""
