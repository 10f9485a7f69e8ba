"""Baseline recognizers measured against CLPs on the same data and decision rule.

* :mod:`clp.baselines.dmp` — DMP with the phase variable (§II.A, eq. 1–4),
  amplitude- and time-scaled: τ² ẍ = K (g − x) − D τ ẋ + K (g − x0) f(s),
  s = exp(−α t / T), τ = T / T̄. It needs the true start time t0 and a
  duration T (the training set's mean T̄);
* :mod:`clp.baselines.dtw` — nearest neighbour of the observed prefix among
  the training demonstrations with open-end dynamic time warping.

Notation as in :mod:`clp`: x, ẋ positions and velocities, g the goal, x0 the
start, f the forcing term, s the phase.

Both produce :class:`clp.evaluation.Trace` objects, so decisions, sweeps and
metrics are computed exactly as for CLPs; neither stamps an error before the
CLP recognizer's causal onset-detection sample (:mod:`clp.baselines._causal`),
so a baseline cannot decide earlier than an online observer could start.
"""

from clp.baselines.dmp import DMPConfig, DMPModelSet, PhaseDMP, dmp_rollout, dmp_trace, train_dmp
from clp.baselines.dtw import DTWConfig, DTWModelSet, dtw_trace, train_dtw

__all__ = [
    "DMPConfig",
    "DMPModelSet",
    "DTWConfig",
    "DTWModelSet",
    "PhaseDMP",
    "dmp_rollout",
    "dmp_trace",
    "dtw_trace",
    "train_dmp",
    "train_dtw",
]
