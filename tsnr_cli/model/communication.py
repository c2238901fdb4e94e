"""Broadcast of predicted trajectories and the assumed neighbour trajectories (SPEC 7).

Jacobi scheme: every agent solves at step k from what its neighbours sent at step
``k - 1 - D`` (D = delay in steps). With ``x~_j*(1..N | s)`` the prediction agent j
broadcast at step s, the receiver assumes, for n = 0..N-1::

    x_j^a(k+n+1) = x~_j*(n+2+D | k-1-D)          while n+2+D <= N,
                   A^(n+2+D-N) x~_j*(N | k-1-D)  beyond (zero input from the last state),

and ``x_j^a(k+n+1) = A^(k+n+1) x_j(0)`` at ``k <= D`` (nothing has arrived yet).

Drops: each directed link (receiver i, sender j) loses the message sent at step s with
probability ``drop_probability``. The receiver then keeps the last message it did get
(sent at s' < s) and uses it in the same formula with ``k - 1 - D`` replaced by ``s'``,
which shifts it by the extra steps and propagates it with A past its end; before any
message arrived it uses the initial state propagated. The draws are made in
:meth:`Mailbox.broadcast`, one ``rng.random()`` per receiver i that has j as a neighbour,
receivers in increasing order, for each call ``broadcast(k, j, ...)`` in the order of the
calls, from ``numpy.random.default_rng(seed)``; with ``drop_probability == 0`` no numbers
are drawn at all.
"""

from __future__ import annotations

import numpy as np



def neighbour_pairs(adjacency) -> list[tuple[int, int]]:
    """Unordered agent pairs (0-based, i < j) joined by a link in either direction."""
    a = np.asarray(adjacency)
    m = a.shape[0] - 1
    return [(i, j) for i in range(m) for j in range(i + 1, m) if a[i + 1, j + 1] or a[j + 1, i + 1]]


def neighbours_of(adjacency, i: int) -> list[int]:
    """0-based neighbours N_i of 0-based agent i (those it receives from)."""
    a = np.asarray(adjacency)
    return [j - 1 for j in range(1, a.shape[0]) if a[i + 1, j]]


class Mailbox:
    """Stores broadcasts and serves assumed neighbour trajectories (SPEC 7).

    Parameters
    ----------
    a : ndarray
        (6, 6) discrete state matrix used to propagate past the end of a prediction.
    x0 : ndarray
        (M, 6) initial states of agents 0..M-1 (0-based here).
    horizon : int
        Prediction horizon N.
    delay_steps : int
        Communication delay D >= 0.
    drop_probability : float
        Probability in [0, 1) that one message on one link is lost.
    seed : int
        Seed of ``numpy.random.default_rng`` for the drops.
    adjacency : ndarray, optional
        (M, M) boolean, ``adjacency[i, j]`` true when i receives from j; by default every
        agent receives from every other one (drops are drawn for those links only).
    """

    def __init__(self, a, x0, horizon, delay_steps=0, drop_probability=0.0, seed=0, adjacency=None):
        self.a = np.asarray(a, dtype=float)
        self.x0 = np.asarray(x0, dtype=float)
        self.n_agents = self.x0.shape[0]
        self.horizon = int(horizon)
        self.delay = int(delay_steps)  # >= 0 and drop_probability in [0, 1): the config schema's rules
        self.drop_probability = float(drop_probability)
        m = self.n_agents
        if adjacency is None:
            adjacency = ~np.eye(m, dtype=bool)
        self.adjacency = np.asarray(adjacency, dtype=bool)
        self._rng = np.random.default_rng(seed)
        # sent[j]: {step s: (N, 6) prediction}; delivered[i][j]: steps whose message from j
        # reached i, in increasing order (broadcasts come in step order)
        self._sent: list[dict[int, np.ndarray]] = [dict() for _ in range(m)]
        self._delivered = [[[] for _ in range(m)] for _ in range(m)]
        self._apow = [np.eye(6)]

    def _a_power(self, p: int) -> np.ndarray:
        while len(self._apow) <= p:
            self._apow.append(self.a @ self._apow[-1])
        return self._apow[p]

    def broadcast(self, k: int, j: int, x_pred: np.ndarray) -> None:
        """Agent j (0-based) sends its prediction ``x~_j*(1..N | k)`` (N, 6) at step k."""
        pred = np.array(x_pred, dtype=float).reshape(self.horizon, 6)
        self._sent[j][k] = pred
        for i in range(self.n_agents):
            if not self.adjacency[i, j]:
                continue
            if self.drop_probability > 0.0 and self._rng.random() < self.drop_probability:
                continue
            self._delivered[i][j].append(k)

    def source(self, k: int, i: int, j: int) -> int | None:
        """The step of the latest broadcast of j that receiver i may use at step k (None: none yet)."""
        target = k - 1 - self.delay
        if target >= 0:
            for t in reversed(self._delivered[i][j]):
                if t <= target:
                    return t
        return None

    def assumed(self, k: int, i: int, j: int, out: np.ndarray | None = None) -> np.ndarray:
        """Assumed trajectory ``x_j^a(k+1..k+N)`` (N, 6) that receiver i uses at step k
        (written into ``out`` when given)."""
        return self.trajectory(k, j, self.source(k, i, j), out)

    def trajectory(self, k: int, j: int, s: int | None, out: np.ndarray | None = None) -> np.ndarray:
        """Assumed trajectory of j at step k made from its broadcast of step ``s`` (None: from
        its initial state): what every receiver whose :meth:`source` is ``s`` uses."""
        n_h = self.horizon
        if out is None:
            out = np.empty((n_h, 6))
        if s is None:
            for n in range(n_h):
                out[n] = self._a_power(k + n + 1) @ self.x0[j]
            return out
        pred = self._sent[j][s]
        # x_j^a(k+n+1) = x~_j*(k+n+1-s | s): entry k+n-s of the broadcast array while it
        # lasts (one slice: with no delay and no drop, the whole trajectory), then its last
        # entry propagated
        start = k - s
        kept = max(0, min(n_h, n_h - start))
        out[:kept] = pred[start:start + kept]
        for n in range(kept, n_h):
            out[n] = self._a_power(start + n + 1 - n_h) @ pred[n_h - 1]
        return out
