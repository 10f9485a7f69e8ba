"""Data support: whether the observed state is one an action's demonstrations went through.

The cumulative error (:mod:`clp.cumulative_error`) asks whether the mental
simulation of a hypothesis stays close to the observation. A learned forcing
term only knows the states its demonstrations visited: started from a state
far from them, it fades to the spring–damper (:func:`clp.learning.lwpr_forcing`)
and simulates a plain reach to the goal, which can look like the observation
as well as the action that was really performed. This term asks the model
itself: how far is the observed state from every receptive field of the
action's LWPR?

Per observed sample a and hypothesis i (action a_i, goal g_i):

    q_ai = min over α ∈ A of min_k (z − c_k)ᵀ D_k (z − c_k),  z = [x_a − g_i, ẋ_a / α]

(the smallest Mahalanobis distance to a trustworthy receptive field, in LWPR's
normalised inputs, with the observed velocity brought to the demonstrations'
tempo by the best of a few tempos A), and

    s_ai = w_a · min(q_ai, q_max) / 2,

the sample's weight w_a being the one of the cumulative error (the path the
hand moved in ℓ, or the interval). ½ q is −log of the receptive field's
activation: an observed state at a centre adds nothing, one far from every
field adds at most q_max / 2 per unit of path. The recognizer adds μ Σ s to
each hypothesis' error (μ, ``support_weight``, chosen on the training split;
0 leaves the paper's comparison of simulations alone). Everything here reads
only the observation so far: the term is causal and skips occluded samples.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from clp.learning import support_distance
from clp.lwpr import LWPR

Array = NDArray[np.float64]

#: Largest q counted per sample: a state this far from every receptive field
#: (exp(−q/2) ≈ 5e-5 of a centre's activation) is simply "unsupported".
DISTANCE_CAP = 20.0


class DataSupport:
    """The support term of every hypothesis, for the forcing models of their actions.

    Args:
        models: each hypothesis' action's LWPR (forcing model), in hypothesis order.
        goals: each hypothesis' goal, shape (n_hypotheses, d).
        tempos: the tempos A at which the observed velocity is compared (α > 0).
        cap: q_max.
    """

    def __init__(
        self,
        models: Sequence[LWPR],
        goals: Array,
        tempos: Array,
        cap: float = DISTANCE_CAP,
    ) -> None:
        goals = np.asarray(goals, dtype=float)
        if goals.ndim != 2 or goals.shape[0] != len(models):
            raise ValueError(f"goals has shape {goals.shape}, expected ({len(models)}, d)")
        tempos = np.asarray(tempos, dtype=float)
        if tempos.ndim != 1 or not tempos.size or not np.all(tempos > 0):
            raise ValueError(f"tempos must be a non-empty list of values > 0, got {tempos}")
        if not cap > 0:
            raise ValueError(f"cap must be > 0, got {cap}")
        self._distances = [support_distance(m) for m in models]
        self._goals = goals
        self._tempos = tempos
        self._cap = float(cap)

    def distances(self, x: Array, v: Array) -> Array:
        """q of every sample and hypothesis, capped; x, v shape (m, d), out (m, n_hypotheses)."""
        x = np.asarray(x, dtype=float)
        v = np.asarray(v, dtype=float)
        out = np.full((len(x), len(self._distances)), self._cap)
        for i, distance in enumerate(self._distances):
            rel = x - self._goals[i]
            for alpha in self._tempos:
                np.minimum(out[:, i], distance(np.hstack([rel, v / alpha])), out=out[:, i])
        return out

    def increments(self, x: Array, v: Array, weights: Array) -> Array:
        """s of every sample and hypothesis: weights (m,) times half the capped distance."""
        return np.asarray(weights, dtype=float)[:, None] * 0.5 * self.distances(x, v)
