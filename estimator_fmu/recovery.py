"""Recovery from the training catalogue: moving an ensemble that settled in a wrong state.

After a strong compact gust, the ensemble can settle in a steady state that is far from the truth
(an α near 0° while the airfoil is at 30°). It then stays there, because the right state lies far
outside its spread. The data show such a loss: the innovations stay large long after the flow has
settled (docs/journal/2026-12-15-estimator-verification.md, "Where the α error comes from").

The catalogue is a set of latent states of the training split: its encoded snapshots, stored with
the model (the card's ``recovery_catalogue`` block and ``catalogue.safetensors``). Its pressure-head
Cp is computed once, at start. Every :data:`EVERY` cycles the check compares the reading y (after
the gate and the stuck-sensor check, network units) with the catalogue. The misfit of a Cp vector c
over the observed sensors u is

    J(c) = mean_{j ∈ u} (c_j − y_j)² / Σ_y,j.

It is computed for the mean over the analysis members of their pressure head, J_e, and for each
catalogue state. A check *fails* when J_e > :data:`FLOOR` and ``ratio`` · J_best < J_e, i.e. when
some training state explains the reading ``ratio`` times better than the ensemble does. After
:data:`PERSIST` failed checks in a row, the ensemble is moved, its anomalies kept, to the mean of
the :data:`K` best catalogue states (ties: the lower index first), and the count restarts. A check
with no observed pressure reading restarts the count. ``ratio`` 0 turns the recovery off; so does a
model without a catalogue.

The C unit (``native/lgn_session.c``) implements the same rule with the same constants (emitted by
``native/codegen.py`` from this module) and the same catalogue Cp (computed here, stored in the C).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: cycles between two checks
EVERY = 10
#: the ensemble's whitened misfit below which nothing moves (normalised units)
FLOOR = 0.1
#: failed checks in a row before the ensemble moves
PERSIST = 3
#: catalogue states averaged into the target
K = 10
#: file of the catalogue in a model folder
FILE = "catalogue.safetensors"


def catalogue_cp(model, xi: np.ndarray | None = None) -> np.ndarray:
    """(N, d) the pressure head on the model's catalogue states (or on ``xi`` (N, n)), network units,
    float64: the table both units compare readings with (``fastpath.DenseStack``, the session's own head)."""
    from .fastpath import DenseStack
    from .networks import LOADS_OUTPUTS

    xi = np.asarray(model.catalogue if xi is None else xi, np.float64)
    head = DenseStack(model.loads, np.float64, xi.shape[0], backend="numpy")
    return np.array(head(xi)[:, LOADS_OUTPUTS["cp"]], copy=True)


def misfit(C: np.ndarray, y: np.ndarray, R: np.ndarray) -> np.ndarray:
    """J of each row of C (B, d) against reading y (d,) over its observed components (not NaN)."""
    u = ~np.isnan(y)
    return np.mean((C[:, u] - y[u]) ** 2 / R[u], axis=1)


def best_states(J: np.ndarray, k: int = K) -> np.ndarray:
    """The k indices of the smallest J, ascending; ties: the lower index first."""
    return np.argsort(J, kind="stable")[:k]


@dataclass
class Recovery:
    """The check's state over one run. ``xi`` (N, n): catalogue states; ``cp`` (N, d): their pressure
    head (network units); ``ratio`` > 0. The estimator uses the module's constants; ``every``,
    ``floor``, ``persist`` and ``k`` are open for studies (``bench/alpha_loss.py``)."""

    xi: np.ndarray
    cp: np.ndarray
    ratio: float
    every: int = EVERY
    floor: float = FLOOR
    persist: int = PERSIST
    k: int = K
    count: int = 0
    total: int = 0
    last: tuple[float, float] = field(default=(float("nan"), float("nan")))

    def check(self, k: int, y: np.ndarray, R: np.ndarray, cp_members: np.ndarray) -> np.ndarray | None:
        """At cycle k: the target mean state when the ensemble must move, else None. ``y`` and ``R``:
        the pressure reading and Σ_y (d,); ``cp_members`` (M, d): the analysis members' pressure head."""
        if k % self.every:
            return None
        if not np.any(~np.isnan(y)):
            self.count = 0
            return None
        J_e = float(misfit(cp_members.mean(axis=0)[None], y, R)[0])
        J = misfit(self.cp, y, R)
        idx = best_states(J, self.k)
        self.last = (J_e, float(J[idx[0]]))
        self.count = self.count + 1 if (J_e > self.floor and self.ratio * J[idx[0]] < J_e) else 0
        if self.count < self.persist:
            return None
        self.count = 0
        self.total += 1
        return self.xi[idx].sum(axis=0) / len(idx)
