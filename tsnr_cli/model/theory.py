"""Schur checks, Theorem 1 quantities and safety-constraint tightening (SPEC 5, 6, 11).

Pure functions: arrays and floats in, frozen dataclasses (or named tuples) out. Nothing
here reads a configuration or writes a file; ``tsnr check`` wires them together.

Reconstruction of Theorem 1 (paper section 3.4.1, lines 165-200 of the text extraction)
-------------------------------------------------------------------------------------
The extraction lost minus signs, divisions and subscripts. Re-deriving the proof fixes
every printed expression. With ``e = tau - x`` and the observer error
``chi = [x_e; psi]`` (SPEC 5, 6)::

    chi(k+1) = A_chi chi + B_chi f,     e(k+1) = A_e e + B_e x_e - B f,
    A_e = A - B K,  B_e = -B K,         x_e = [I, 0] chi,  so  B_e x_e = [B_e, 0] chi.

For ``V = 1/2 chi'Q_chi chi + 1/2 e'Q_e e`` the exact difference is::

    dV = -1/2 chi'(Q_chi - A_chi'Q_chi A_chi - [B_e,0]'Q_e[B_e,0]) chi    (>= delta2 |chi|^2)
         -1/2 e'(Q_e - A_e'Q_e A_e) e                                      (>= delta1 |e|^2)
         + f'(B_chi'Q_chi A_chi - B'Q_e[B_e,0]) chi                        (<= delta3 fbar |chi|)
         + 1/2 f'(B'Q_e B + B_chi'Q_chi B_chi) f                           (<= 1/2 delta4 fbar^2)
         + e'A_e'Q_e B_e x_e                                               (<= lambda1 |e||chi|)
         - e'A_e'Q_e B f                                                   (<= lambda2 |e| fbar)

(the ``[B_e,0]`` term of delta2 and the ``B'Q_e[B_e,0]`` part of delta3 come from
expanding ``1/2 (B_e x_e - B f)'Q_e(B_e x_e - B f)``). The paper prints delta3 as a
``lambda_max`` of a 3 x 12 matrix, which has no eigenvalues; the Cauchy-Schwarz step
needs its spectral norm, which SPEC 11 states and we use. Young's inequality
``xy <= alpha/2 x^2 + 1/(2 alpha) y^2`` on the last two lines gives::

    dV <= -1/2 a |e|^2 - 1/2 b |chi|^2 + delta3 fbar |chi| + c,
    a = delta1 - lambda1 alpha1 - lambda2 alpha2,
    b = delta2 - lambda1 / alpha1,
    c = 1/2 (delta4 + lambda2 / alpha2) fbar^2.

The printed ``b = delta2 lambda1 alpha1`` and ``c = 1/2 (delta4 + lambda2 alpha2) fbar^2``
lost a minus sign and two slashes: condition (ii) is printed ``delta2 - lambda1/alpha1``,
the Young term of the disturbance cross-term is ``lambda2 fbar^2 / (2 alpha2)``, and the
printed rho formula carries ``lambda2/alpha2``. With ``a >= 0`` the ``|e|`` term can be
dropped, and the right-hand side is negative once ``|chi|`` exceeds the positive root of
``1/2 b r^2 - delta3 fbar r - c = 0``::

    rho_i = fbar (delta3 + sqrt(delta3^2 + b (delta4 + lambda2/alpha2))) / b,

which is the printed formula with its fraction bar restored (``2 b c = b (delta4 +
lambda2/alpha2) fbar^2``).

From rho_i to metres. The paper goes no further than this norm threshold on chi: Remark 1
uses rho_i itself as the radius, in metres, of the tube ``||x_ij(k+1) - x~_ij(1|k)|| <=
rho_i + rho_j`` around the nominal prediction. The only norm relation behind that is that
the position estimation error is a sub-vector of chi (``||p_e|| <= ||x_e|| <= ||chi||``),
so we report rho_i unchanged as a length in metres, as the paper does. Two caveats, which
we document rather than "fix" (``tsnr check`` reports the paper's number):

* rho_i is the chi-extent of the region where dV may be non-negative (the maximum of
  ``|chi|`` over ``{1/2 a |e|^2 + 1/2 b |chi|^2 - delta3 fbar |chi| <= c}`` is attained at
  ``e = 0``), not a forward-invariant set, so it is not a certified ultimate bound;
* with the observer embedding the one-step deviation is
  ``x(k+1) - x~(1|k) = B f(k) + zeta(k) = x_e(k+1) - A x_e(k)``, which can exceed
  ``|chi|`` by up to a factor ``1 + ||A||``.

Feasibility (decided analytically; proof)
-----------------------------------------
Claim: alpha1, alpha2 > 0 with a > 0 and b > 0 exist if and only if
``delta1 > 0``, ``delta2 > 0`` and ``lambda1^2 < delta1 delta2``.

*Necessity.* lambda1, lambda2 are norms, hence >= 0. ``a > 0`` gives
``delta1 > lambda1 alpha1 + lambda2 alpha2 >= 0``; ``b > 0`` gives
``delta2 > lambda1/alpha1 >= 0``. If lambda1 > 0, ``b > 0`` means
``alpha1 > lambda1/delta2`` and ``a > 0`` means ``lambda1 alpha1 < delta1``; together
``lambda1^2/delta2 < lambda1 alpha1 < delta1``, i.e. ``lambda1^2 < delta1 delta2``.
If lambda1 = 0 that inequality is ``0 < delta1 delta2``, already implied.

*Sufficiency.* Take ``alpha1 = sqrt(delta1/delta2)`` (the geometric mean of the two
bounds ``lambda1/delta2`` and ``delta1/lambda1``): then ``b = delta2 - lambda1
sqrt(delta2/delta1) > 0`` and ``lambda1 alpha1 = lambda1 sqrt(delta1/delta2) < delta1``,
both because ``lambda1 < sqrt(delta1 delta2)``; any ``alpha2`` with ``lambda2 alpha2 <
delta1 - lambda1 alpha1`` (all alpha2 > 0 if lambda2 = 0) then gives ``a > 0``. Feasibility
implies both Schur conditions: delta1 > 0 makes Q_e a Lyapunov matrix of A_e and delta2 > 0
makes Q_chi one of A_chi.

Best alphas (closed form; derivation)
-------------------------------------
rho_i falls as b grows (both ``delta3/b`` and ``sqrt(delta3^2/b^2 + m/b)`` fall, with
``m = delta4 + lambda2/alpha2 > 0``), so it falls with alpha1, and it falls with alpha2.
Its infimum over the open feasible set therefore lies on the edge ``a = 0``. A radius r
is achievable iff some alpha gives ``b r^2 - 2 delta3 fbar r - m fbar^2 >= 0`` (the
quadratic whose positive root is rho_i). On ``a = 0`` write ``s = lambda1 alpha1``,
``lambda2 alpha2 = delta1 - s``; the left side is concave in s and is maximal at
``s = r lambda1 delta1 / (r lambda1 + fbar lambda2)`` with maximum
``r^2 delta2 - fbar^2 delta4 - (r lambda1 + fbar lambda2)^2 / delta1``. Hence the
smallest achievable r is the positive root of
``D r^2 - 2 fbar P r - fbar^2 S = 0`` with ``D = delta1 delta2 - lambda1^2 > 0``,
``P = delta1 delta3 + lambda1 lambda2``, ``S = delta1 delta4 + lambda2^2``::

    rho_i* = fbar (P + sqrt(P^2 + D S)) / D,
    alpha1* = rho_i* delta1 / (rho_i* lambda1 + fbar lambda2),
    alpha2* = fbar delta1 / (rho_i* lambda1 + fbar lambda2),

and the paper's formula evaluated at (alpha1*, alpha2*) equals rho_i*. The infimum sits on
``a = 0``, which the theorem's strict condition (i) excludes; strictly feasible alphas
approach it arbitrarily closely, and the dV bound that defines rho_i holds at ``a = 0``
too (only the convergence of e needs ``a > 0``). We report rho_i* and the alphas on the
edge, with ``a = 0``. When ``rho_i* lambda1 + fbar lambda2 = 0`` (no disturbance, or
lambda1 = lambda2 = 0) rho_i does not depend on the alphas and we report the interior
point of the sufficiency proof.

What the paper's parameters give
--------------------------------
With w0 = 7.2388e-5, T = 0.1, K = [9.4 I, 10.4 I], Q_e = I6, Q_chi = I12 both A_e (radius
0.905) and A_chi (0.274 for gamma = 0.1 and 0.5, 0.918 for gamma = 1) are Schur, yet
Theorem 1 fails for every gamma and every fbar: ``delta1 = 1 - ||A_e||_2^2 = -0.796``
(``||A_e||_2 = 1.34``) and ``delta2 ~ -0.98`` (``||B_e||_2^2 = ||B K||_2^2 = 1.97`` alone
exceeds Q_chi = I). Schur stability does not make the identity a Lyapunov weight; the
paper's claim that its set-up satisfies Theorem 1 is not borne out, and ``tsnr check``
says so (unit test ``test_paper_parameters_fail_theorem1_and_say_so``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import numpy as np

from tsnr_cli.jsonable import json_ready

__all__ = [
    "PairTightening",
    "Theorem1Result",
    "TightenedInterval",
    "auxiliary_error_matrices",
    "SaturationLevelSet",
    "check_to_dict",
    "compensation_gain",
    "designed_lyapunov_weights",
    "format_check_table",
    "format_saturation",
    "observer_error_matrices",
    "observer_estimate_map",
    "pairwise_rho",
    "spectral_radius",
    "theorem1",
    "tighten_pairs",
    "tightened_interval",
    "ultimate_bound",
    "unsaturated_level_set",
]

_SYMMETRY_RTOL = 1e-9


# ------------------------------------------------------------------------ array checks


def _matrix(name: str, value, shape: tuple[int, int] | None = None) -> np.ndarray:
    """``value`` as a finite 2-D float array, of ``shape`` when given."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a 2-D matrix, got an array of shape {arr.shape}")
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite entries")
    return arr


def _square(name: str, value, n: int | None = None) -> np.ndarray:
    arr = _matrix(name, value)
    if arr.shape[0] != arr.shape[1]:
        raise ValueError(f"{name} must be square, got shape {arr.shape}")
    if n is not None and arr.shape != (n, n):
        raise ValueError(f"{name} must have shape {(n, n)}, got {arr.shape}")
    return arr


def _symmetric(name: str, value, n: int) -> np.ndarray:
    arr = _square(name, value, n)
    scale = max(1.0, float(np.max(np.abs(arr))))
    if np.max(np.abs(arr - arr.T)) > _SYMMETRY_RTOL * scale:
        raise ValueError(f"{name} must be symmetric (a weighting matrix)")
    return arr


# --------------------------------------------------------------------- system matrices


def spectral_radius(m) -> float:
    """Largest eigenvalue modulus of a square matrix.

    Parameters
    ----------
    m : array_like, shape (n, n)
        Square real matrix.

    Returns
    -------
    float
        ``max |lambda_i(m)|``; a discrete-time system matrix is Schur iff this is < 1.
    """
    arr = _square("matrix", m)
    if arr.size == 0:
        raise ValueError("matrix must not be empty")
    return float(np.max(np.abs(np.linalg.eigvals(arr))))


def observer_error_matrices(a, b, a_psi, b_psi, c_psi, d_psi) -> tuple[np.ndarray, np.ndarray]:
    """Observer error dynamics ``chi(k+1) = A_chi chi(k) + B_chi f(k)`` (SPEC 5).

    Parameters
    ----------
    a, b : array_like, shapes (n, n) and (n, m)
        Discrete plant ``x(k+1) = A x + B u + B f``.
    a_psi, b_psi, c_psi, d_psi : array_like, shape (n, n)
        Observer matrices (paper: ``0.5 I, 0.1 I, -0.75 I, -A``).

    Returns
    -------
    a_chi : ndarray, shape (2n, 2n)
        ``[[A + D_psi, C_psi], [B_psi, A_psi]]``.
    b_chi : ndarray, shape (2n, m)
        ``[B; 0]``.
    """
    a = _square("A", a)
    n = a.shape[0]
    b = _matrix("B", b)
    if b.shape[0] != n:
        raise ValueError(f"B must have {n} rows like A, got shape {b.shape}")
    a_psi = _square("A_psi", a_psi, n)
    b_psi = _square("B_psi", b_psi, n)
    c_psi = _square("C_psi", c_psi, n)
    d_psi = _square("D_psi", d_psi, n)
    a_chi = np.block([[a + d_psi, c_psi], [b_psi, a_psi]])
    b_chi = np.vstack([b, np.zeros_like(b)])
    return a_chi, b_chi


def observer_estimate_map(a, b, a_psi, b_psi, c_psi, d_psi) -> np.ndarray:
    """``M`` (n, n) with ``-M zeta = B f`` exactly once the observer settles on a constant f.

    SPEC 5 reads ``-zeta`` as the estimate of ``B f``; in steady state ``chi = (I - A_chi)^-1
    B_chi f`` (A_chi is Schur, so the inverse exists) and ``-zeta = E f`` with the DC gain
    ``E = -[D_psi, C_psi] (I - A_chi)^-1 B_chi``, which is near ``B`` but not equal (with the
    paper's values the position rows carry ``(A - I) B f / 1.15``, 1 % of the estimate; with
    A_psi = I the integrator makes it exact). ``M = B pinv(E)`` maps zeta to the correction
    whose steady state is exact, as offset-free MPC needs.
    """
    a_chi, b_chi = observer_error_matrices(a, b, a_psi, b_psi, c_psi, d_psi)
    n = a_chi.shape[0] // 2
    e = -np.hstack([_square("D_psi", d_psi, n), _square("C_psi", c_psi, n)]) @ np.linalg.solve(
        np.eye(2 * n) - a_chi, b_chi)
    return np.asarray(b, dtype=float) @ np.linalg.pinv(e)


def auxiliary_error_matrices(a, b, k_gain) -> tuple[np.ndarray, np.ndarray]:
    """Tracking error dynamics under the auxiliary law: ``e(k+1) = A_e e + B_e x_e - B f`` (SPEC 6).

    Parameters
    ----------
    a, b : array_like, shapes (n, n) and (n, m)
        Discrete plant.
    k_gain : array_like, shape (m, n)
        Auxiliary feedback gain K of ``uhat = K (tau - x_o) + u_n`` (paper: ``[9.4 I, 10.4 I]``).

    Returns
    -------
    a_e : ndarray, shape (n, n)
        ``A - B K``.
    b_e : ndarray, shape (n, n)
        ``-B K``.
    """
    a = _square("A", a)
    n = a.shape[0]
    b = _matrix("B", b)
    if b.shape[0] != n:
        raise ValueError(f"B must have {n} rows like A, got shape {b.shape}")
    k_gain = _matrix("K", k_gain, (b.shape[1], n))
    bk = b @ k_gain
    return a - bk, -bk


# ---------------------------------------------------------------------------- Theorem 1


@dataclass(frozen=True)
class Theorem1Result:
    """Theorem 1 quantities of one agent (SPEC 11); see the module docstring for the maths.

    Attributes
    ----------
    radius_chi, radius_e : float
        Spectral radii of A_chi and A_e (Schur iff < 1).
    delta1, delta2, delta3, delta4, lambda1, lambda2 : float
        Exactly SPEC 11's definitions (norms are spectral 2-norms).
    fbar : float
        Disturbance bound ``||f||_2 <= fbar`` [m/s^2] the bound was computed for.
    feasible : bool
        Whether alpha1, alpha2 > 0 with a > 0 and b > 0 exist, i.e. whether
        ``delta1 > 0``, ``delta2 > 0`` and ``lambda1^2 < delta1 delta2``.
    feasibility_margin : float
        ``delta1 delta2 - lambda1^2`` (meaningful as a margin when delta1, delta2 > 0).
    alpha1, alpha2 : float
        Young's-inequality constants minimising rho_i (nan when infeasible).
    a, b : float
        ``delta1 - lambda1 alpha1 - lambda2 alpha2`` (0 at the infimum, see the module
        docstring) and ``delta2 - lambda1/alpha1`` at those alphas (nan when infeasible).
    rho : float
        The paper's ultimate bound rho_i at the best alphas, read as metres as in the
        paper's Remark 1 (nan when infeasible).
    reason : str or None
        Which condition fails and by how much; None when feasible.
    """

    radius_chi: float
    radius_e: float
    delta1: float
    delta2: float
    delta3: float
    delta4: float
    lambda1: float
    lambda2: float
    fbar: float
    feasible: bool
    feasibility_margin: float
    alpha1: float
    alpha2: float
    a: float
    b: float
    rho: float
    reason: str | None

    def __post_init__(self):
        if self.feasible != (self.reason is None):
            raise ValueError("a Theorem1Result has a reason exactly when it is infeasible")
        if self.feasible and not math.isfinite(self.rho):
            raise ValueError("a feasible Theorem1Result needs a finite rho")

    @property
    def chi_schur(self) -> bool:
        """Whether A_chi is Schur (SPEC 5 validation)."""
        return self.radius_chi < 1.0

    @property
    def e_schur(self) -> bool:
        """Whether A_e is Schur (SPEC 6 validation)."""
        return self.radius_e < 1.0


def ultimate_bound(delta3: float, delta4: float, lambda2: float, b: float, alpha2: float,
                   fbar: float) -> float:
    """The paper's ``rho_i = fbar (delta3 + sqrt(delta3^2 + b (delta4 + lambda2/alpha2))) / b``.

    Parameters
    ----------
    delta3, delta4, lambda2 : float
        Theorem 1 quantities.
    b : float
        ``delta2 - lambda1/alpha1``; must be > 0.
    alpha2 : float
        Young's constant of the disturbance cross-term; must be > 0.
    fbar : float
        Disturbance bound [m/s^2], >= 0.

    Returns
    -------
    float
        Positive root of ``1/2 b r^2 - delta3 fbar r - 1/2 (delta4 + lambda2/alpha2) fbar^2``.
    """
    if not (b > 0 and alpha2 > 0 and fbar >= 0):
        raise ValueError(f"ultimate bound needs b > 0, alpha2 > 0, fbar >= 0; got "
                         f"b={b!r}, alpha2={alpha2!r}, fbar={fbar!r}")
    m = delta4 + lambda2 / alpha2
    return fbar * (delta3 + math.sqrt(delta3**2 + b * m)) / b


def _infeasibility_reason(d1: float, d2: float, l1: float, r_e: float, r_chi: float) -> str:
    parts = []
    if not d1 > 0:
        parts.append(f"delta1 = {d1:.4g} <= 0: Q_e - A_e'Q_e A_e is not positive definite "
                     f"(Q_e is no Lyapunov matrix of A_e, spectral radius {r_e:.4g}); "
                     f"condition (i) needs delta1 > lambda1 alpha1 + lambda2 alpha2 >= 0")
    if not d2 > 0:
        parts.append(f"delta2 = {d2:.4g} <= 0: Q_chi - A_chi'Q_chi A_chi - [B_e,0]'Q_e[B_e,0] "
                     f"is not positive definite (A_chi spectral radius {r_chi:.4g}); "
                     f"condition (ii) needs delta2 > lambda1/alpha1 >= 0")
    if not parts:
        parts.append(f"lambda1^2 = {l1**2:.4g} >= delta1*delta2 = {d1 * d2:.4g} (short by "
                     f"{l1**2 - d1 * d2:.4g}): (i) needs alpha1 < delta1/lambda1 = {d1 / l1:.4g} "
                     f"and (ii) needs alpha1 > lambda1/delta2 = {l1 / d2:.4g}")
    return "Theorem 1 fails: " + "; ".join(parts)


def compensation_gain(a, b, a_psi, b_psi, c_psi, d_psi) -> np.ndarray:
    """``F`` (m, n) of the auxiliary law's disturbance compensation ``uhat += F zeta``.

    ``F = pinv(B) M`` with ``M`` of :func:`observer_estimate_map`: the input that cancels the
    observer's (steady-state exact) estimate ``-M zeta`` of ``B f``. With it the tracking
    error obeys ``e(k+1) = A_e e + G chi - B f`` with the coupling
    ``G = [B_e, 0] - M [D_psi, C_psi]`` (``B F = M`` as M maps into the range of B), which
    is what :func:`theorem1` takes as ``coupling``.
    """
    return np.linalg.pinv(_matrix("B", b)) @ observer_estimate_map(a, b, a_psi, b_psi, c_psi, d_psi)


def theorem1(a, b, k_gain, a_psi, b_psi, c_psi, d_psi, q_e, q_chi, fbar: float,
             compensated: bool = False) -> Theorem1Result:
    """Theorem 1 quantities, its feasibility and the ultimate bound for one agent (SPEC 11).

    Parameters
    ----------
    a, b : array_like, shapes (n, n) and (n, m)
        Discrete plant (``dynamics.discretise``).
    k_gain : array_like, shape (m, n)
        Auxiliary gain K.
    a_psi, b_psi, c_psi, d_psi : array_like, shape (n, n)
        Observer matrices.
    q_e : array_like, shape (n, n)
        Symmetric weight of the tracking-error part of V.
    q_chi : array_like, shape (2n, 2n)
        Symmetric weight of the observer-error part of V.
    fbar : float
        Disturbance bound ``||f||_2 <= fbar`` [m/s^2], >= 0.
    compensated : bool
        The auxiliary law also cancels the observer's disturbance estimate
        (:func:`compensation_gain`): ``[B_e, 0]`` becomes the coupling ``G`` in delta2,
        delta3 and lambda1 (``lambda1 = ||A_e'Q_e G||``, which is ``||A_e'Q_e B_e||`` without).

    Returns
    -------
    Theorem1Result
        All quantities; ``alpha1, alpha2, a, b, rho`` are nan and ``reason`` explains the
        failure when the conditions cannot hold.
    """
    fbar = float(fbar)
    if not (math.isfinite(fbar) and fbar >= 0):
        raise ValueError(f"fbar must be a finite non-negative disturbance bound, got {fbar!r}")
    a_chi, b_chi = observer_error_matrices(a, b, a_psi, b_psi, c_psi, d_psi)
    a_e, b_e = auxiliary_error_matrices(a, b, k_gain)
    b = np.asarray(b, dtype=float)
    n = a_e.shape[0]
    q_e = _symmetric("Q_e", q_e, n)
    q_chi = _symmetric("Q_chi", q_chi, 2 * n)
    b_e0 = np.hstack([b_e, np.zeros((n, n))])
    if compensated:
        b_e0 = b_e0 - observer_estimate_map(a, b, a_psi, b_psi, c_psi, d_psi) @ np.hstack([d_psi, c_psi])

    def lam_min(m):
        return float(np.linalg.eigvalsh(0.5 * (m + m.T))[0])

    def lam_max(m):
        return float(np.linalg.eigvalsh(0.5 * (m + m.T))[-1])

    d1 = lam_min(q_e - a_e.T @ q_e @ a_e)
    d2 = lam_min(q_chi - a_chi.T @ q_chi @ a_chi - b_e0.T @ q_e @ b_e0)
    d3 = float(np.linalg.norm(b_chi.T @ q_chi @ a_chi - b.T @ q_e @ b_e0, 2))
    d4 = lam_max(b.T @ q_e @ b + b_chi.T @ q_chi @ b_chi)
    l1 = float(np.linalg.norm(a_e.T @ q_e @ (b_e0 if compensated else b_e), 2))
    l2 = float(np.linalg.norm(a_e.T @ q_e @ b, 2))
    r_chi = spectral_radius(a_chi)
    r_e = spectral_radius(a_e)
    margin = d1 * d2 - l1**2
    common = dict(radius_chi=r_chi, radius_e=r_e, delta1=d1, delta2=d2, delta3=d3, delta4=d4,
                  lambda1=l1, lambda2=l2, fbar=fbar, feasibility_margin=margin)

    # Feasibility iff delta1 > 0, delta2 > 0, lambda1^2 < delta1 delta2 (module docstring).
    if not (d1 > 0 and d2 > 0 and margin > 0):
        nan = float("nan")
        return Theorem1Result(**common, feasible=False, alpha1=nan, alpha2=nan, a=nan, b=nan,
                              rho=nan, reason=_infeasibility_reason(d1, d2, l1, r_e, r_chi))

    # Closed-form infimum rho* and its alphas (module docstring); rho itself is then
    # evaluated with the paper's formula at those alphas, which reproduces rho*.
    p = d1 * d3 + l1 * l2
    s = d1 * d4 + l2**2
    rho_star = fbar * (p + math.sqrt(p**2 + margin * s)) / margin
    denom = rho_star * l1 + fbar * l2
    if denom > 0:
        # denom > 0 forces fbar > 0 and rho* > 0, so both alphas are positive.
        alpha1 = rho_star * d1 / denom
        alpha2 = fbar * d1 / denom
        a_val = 0.0  # on the edge a = 0 by construction: lambda1 alpha1 + lambda2 alpha2 = delta1
    else:
        # rho does not depend on the alphas here: report the interior point of the proof.
        alpha1 = math.sqrt(d1 / d2)
        rest = d1 - l1 * alpha1
        alpha2 = 0.5 * rest / l2 if l2 > 0 else 1.0
        a_val = d1 - l1 * alpha1 - l2 * alpha2
    b_val = d2 - l1 / alpha1
    rho = ultimate_bound(d3, d4, l2, b_val, alpha2, fbar)
    return Theorem1Result(**common, feasible=True, alpha1=alpha1, alpha2=alpha2, a=a_val,
                          b=b_val, rho=rho, reason=None)


# ------------------------------------------------------------------ designed weights

#: ratios Q_chi / Q_e tried by :func:`designed_lyapunov_weights` (log-spaced)
_RATIOS = 10.0 ** np.arange(-6.0, 12.01, 0.25)


def designed_lyapunov_weights(a, b, k_gain, a_psi, b_psi, c_psi, d_psi,
                              compensated: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """Q_e and Q_chi from discrete Lyapunov equations, scaled so that Theorem 1 holds best.

    ``X_e - A_e'X_e A_e = I6`` and ``X_chi - A_chi'X_chi A_chi = I12``
    (``scipy.linalg.solve_discrete_lyapunov``) make delta1 = 1 and the observer part of
    delta2 = 1, so only the cross terms can still break the conditions. Theorem 1 is
    invariant to scaling V, so one ratio ``r`` remains: ``Q_e = X_e``, ``Q_chi = r X_chi``.
    rho_i is linear in fbar (so the choice does not depend on it) and falls as r grows,
    to a limit (the observer's own bound: a heavy chi term swamps the cross terms). We take
    the smallest r of a log grid whose rho_i is within 1 % of the grid's best, so that the
    tracking error keeps as much weight in V as the certificate allows.

    Returns
    -------
    q_e : ndarray (6, 6), q_chi : ndarray (12, 12), ratio : float
        ``ratio`` is nan when no r makes Theorem 1 hold (then ``q_chi = X_chi``).
    """
    from scipy.linalg import solve_discrete_lyapunov

    a_chi, _ = observer_error_matrices(a, b, a_psi, b_psi, c_psi, d_psi)
    a_e, _ = auxiliary_error_matrices(a, b, k_gain)
    if spectral_radius(a_e) >= 1.0 or spectral_radius(a_chi) >= 1.0:
        raise ValueError("designed Lyapunov weights need Schur A_e and A_chi")
    x_e = solve_discrete_lyapunov(a_e.T, np.eye(6))
    x_chi = solve_discrete_lyapunov(a_chi.T, np.eye(12))
    x_e, x_chi = 0.5 * (x_e + x_e.T), 0.5 * (x_chi + x_chi.T)
    rho = np.array([theorem1(a, b, k_gain, a_psi, b_psi, c_psi, d_psi, x_e, r * x_chi, 1.0, compensated).rho
                    for r in _RATIOS])
    if np.all(np.isnan(rho)):
        return x_e, x_chi, float("nan")
    ratio = float(_RATIOS[int(np.argmax(rho <= 1.01 * np.nanmin(rho)))])
    return x_e, ratio * x_chi, ratio


@dataclass(frozen=True)
class SaturationLevelSet:
    """The largest level set ``{V <= level}`` on which the auxiliary input stays in the box.

    ``V = 1/2 e'Q_e e + 1/2 chi'Q_chi chi`` and ``uhat - u_n = K (tau - x_o) = K (e + x_e)``
    (plus ``F zeta``, linear in chi, when compensated) is linear in ``z = [e; chi]``, so the
    largest value of ``|uhat_a - u_n,a|`` on ``{V <= c}`` is ``sqrt(2 c g_a'Q_z^-1 g_a)``
    with ``g_a = [K_a, K_a, 0]`` (``[K_a, chi_gain_a]``); the level is
    the largest c with it below the headroom ``u_max - max_k |u_n,a(k)|`` of every axis.
    Inside the set the saturated law is the linear one Theorem 1 analyses.

    Attributes
    ----------
    level : float
        The largest such c (0 when some axis has no headroom).
    headroom : tuple of float
        ``u_max - max |u_n,a|`` per axis [m/s^2].
    initial : tuple of float
        ``V`` at each agent's start (``chi(0) = 0``).
    rho_level : float
        The largest ``V`` on the ball ``||chi|| <= rho_i`` (``e = 0``): ``1/2 lambda_max(Q_chi) rho^2``.
    rho_input : tuple of float
        The largest ``|uhat_a - u_n,a|`` on that ball, ``||chi_gain_a|| rho_i`` per axis
        [m/s^2]: whether the ball itself, rather than a level set around it, is unsaturated.
    """

    level: float
    headroom: tuple
    initial: tuple
    rho_level: float
    rho_input: tuple

    @property
    def initial_inside(self) -> tuple:
        return tuple(bool(v <= self.level) for v in self.initial)

    @property
    def rho_inside(self) -> bool:
        return bool(self.rho_level <= self.level)


def unsaturated_level_set(k_gain, q_e, q_chi, u_max: float, u_n_max, e0, rho: float,
                          chi_gain=None) -> SaturationLevelSet:
    """:class:`SaturationLevelSet` of the auxiliary law ``K`` for ``V`` with ``Q_e``, ``Q_chi``.

    Parameters
    ----------
    k_gain : (3, 6); q_e : (6, 6); q_chi : (12, 12)
    u_max : float
        Input bound per axis [m/s^2].
    u_n_max : (3,)
        Largest ``|u_n,a|`` over the run and the agents [m/s^2].
    e0 : (M, 6)
        Initial tracking errors ``tau_i(0) - x_i(0)``.
    rho : float
        Theorem 1's rho_i (nan when it fails: then ``rho_level`` is nan).
    chi_gain : (3, 12), optional
        ``uhat - u_n = K e + chi_gain chi``; default ``[K, 0]`` (add ``F [D_psi, C_psi]`` for
        the compensated law, :func:`compensation_gain`).
    """
    k = _matrix("K", k_gain, (3, 6))
    q_e = _symmetric("Q_e", q_e, 6)
    q_chi = _symmetric("Q_chi", q_chi, 12)
    qz_inv = np.linalg.inv(np.block([[q_e, np.zeros((6, 12))], [np.zeros((12, 6)), q_chi]]))
    g = np.hstack([k, np.hstack([k, np.zeros((3, 6))]) if chi_gain is None else _matrix("chi_gain", chi_gain, (3, 12))])
    spread = np.einsum("ai,ij,aj->a", g, qz_inv, g)
    headroom = float(u_max) - np.abs(np.asarray(u_n_max, dtype=float))
    level = float(np.min(np.maximum(headroom, 0.0) ** 2 / (2.0 * spread)))
    e0 = np.asarray(e0, dtype=float).reshape(-1, 6)
    initial = tuple(float(0.5 * e @ q_e @ e) for e in e0)
    rho_level = 0.5 * float(np.linalg.eigvalsh(q_chi)[-1]) * float(rho) ** 2
    rho_input = tuple(float(v) for v in np.linalg.norm(g[:, 6:], axis=1) * float(rho))
    return SaturationLevelSet(level, tuple(float(h) for h in headroom), initial, rho_level, rho_input)


def format_saturation(sat: SaturationLevelSet, agent_labels: Sequence) -> str:
    """The saturation part of the ``tsnr check`` report (SaturationLevelSet in words)."""
    heads = ", ".join(f"{h:.4g}" for h in sat.headroom)
    short = [a for a, h in zip("xyz", sat.headroom) if h <= 0]
    if short:  # 'unsaturated on V <= 0' read as a set that exists
        lines = [f"Auxiliary law: no level set of V on which it is unsaturated: the reference input alone reaches "
                 f"u_max on axis {', '.join(short)} (headroom u_max - max|u_n| per axis {heads} m/s^2)."]
    else:
        lines = [f"Auxiliary law unsaturated on V <= {sat.level:.5g} (headroom u_max - max|u_n| per axis {heads} m/s^2)."]
    for lab, v, inside in zip(agent_labels, sat.initial, sat.initial_inside):
        lines.append(f"  {lab}: V(0) = {v:.5g}  {'inside' if inside else 'OUTSIDE: the law starts saturated'}")
    if math.isnan(sat.rho_level):
        lines.append("  rho_i ball: undefined (Theorem 1 fails)")
    else:
        lines.append(f"  rho_i ball (||chi|| <= rho_i, e = 0): V <= {sat.rho_level:.5g}  "
                     f"{'inside' if sat.rho_inside else 'OUTSIDE'}; on the ball itself |uhat - u_n| <= "
                     + ", ".join(f"{v:.3g}" for v in sat.rho_input) + " m/s^2 per axis, "
                     + ("inside" if all(v <= h for v, h in zip(sat.rho_input, sat.headroom)) else "OUTSIDE")
                     + " the headroom")
    return "\n".join(lines)


# --------------------------------------------------------------------------- tightening


class TightenedInterval(NamedTuple):
    """Tightened safe distance interval ``[R_min + rho_ij, R_max - rho_ij]`` [m]."""

    lo: float
    hi: float
    nonempty: bool


def tightened_interval(r_min: float, r_max: float, rho_ij: float) -> TightenedInterval:
    """The tightened safe set of Remark 1 / SPEC 7 for one neighbour pair.

    Parameters
    ----------
    r_min, r_max : float
        Untightened distance bounds [m], ``0 <= r_min <= r_max``.
    rho_ij : float
        Tightening ``rho_i + rho_j`` [m], >= 0; nan (Theorem 1 failed) yields an empty set.

    Returns
    -------
    TightenedInterval
        ``(lo, hi, nonempty)`` with ``nonempty = lo <= hi``; ``(nan, nan, False)`` for nan rho_ij.
    """
    r_min, r_max, rho_ij = float(r_min), float(r_max), float(rho_ij)
    if not (math.isfinite(r_min) and math.isfinite(r_max) and 0 <= r_min <= r_max):
        raise ValueError(f"need finite 0 <= r_min <= r_max, got r_min={r_min}, r_max={r_max}")
    if math.isnan(rho_ij):
        return TightenedInterval(float("nan"), float("nan"), False)
    if not rho_ij >= 0:
        raise ValueError(f"rho_ij must be a non-negative length in metres, got {rho_ij}")
    lo, hi = r_min + rho_ij, r_max - rho_ij
    return TightenedInterval(lo, hi, bool(lo <= hi))


def pairwise_rho(rho_i: Mapping[Any, float], pairs: Iterable[tuple[Any, Any]]
                 ) -> dict[tuple[Any, Any], float]:
    """``rho_ij = rho_i + rho_j`` for each neighbour pair (paper Remark 1).

    Parameters
    ----------
    rho_i : mapping
        Agent id -> rho_i [m] (nan for an agent whose Theorem 1 conditions fail).
    pairs : iterable of (i, j)
        Neighbour pairs, agent ids as in ``rho_i``.

    Returns
    -------
    dict
        ``(i, j) -> rho_i + rho_j`` in the order of ``pairs`` (nan when either is nan).
    """
    out: dict[tuple[Any, Any], float] = {}
    for i, j in pairs:
        missing = [x for x in (i, j) if x not in rho_i]
        if missing:
            raise ValueError(f"no rho_i for agent(s) {missing} of pair {(i, j)}; "
                             f"known agents: {sorted(rho_i, key=str)}")
        out[(i, j)] = float(rho_i[i]) + float(rho_i[j])
    return out


@dataclass(frozen=True)
class PairTightening:
    """Tightening of one neighbour pair: ``rho_ij`` and the interval it leaves [m]."""

    i: Any
    j: Any
    rho_ij: float
    lo: float
    hi: float
    nonempty: bool


def tighten_pairs(rho_i: Mapping[Any, float], pairs: Iterable[tuple[Any, Any]], r_min: float,
                  r_max: float) -> tuple[PairTightening, ...]:
    """:func:`pairwise_rho` followed by :func:`tightened_interval` for every pair.

    Parameters
    ----------
    rho_i : mapping
        Agent id -> rho_i [m].
    pairs : iterable of (i, j)
        Neighbour pairs.
    r_min, r_max : float
        Untightened distance bounds [m].

    Returns
    -------
    tuple of PairTightening
        One per pair, in order.
    """
    return tuple(PairTightening(i, j, rij, *tightened_interval(r_min, r_max, rij))
                 for (i, j), rij in pairwise_rho(rho_i, pairs).items())


# ---------------------------------------------------------------------------- reporting

_ROWS = (
    ("radius_chi", "spectral radius of A_chi"),
    ("radius_e", "spectral radius of A_e"),
    ("delta1", "lambda_min(Q_e - A_e'Q_e A_e)"),
    ("delta2", "lambda_min(Q_chi - A_chi'Q_chi A_chi - [B_e,0]'Q_e[B_e,0])"),
    ("delta3", "||B_chi'Q_chi A_chi - B'Q_e[B_e,0]||"),
    ("delta4", "lambda_max(B'Q_e B + B_chi'Q_chi B_chi)"),
    ("lambda1", "||A_e'Q_e B_e||"),
    ("lambda2", "||A_e'Q_e B||"),
    ("fbar", "disturbance bound ||f||_2 [m/s^2]"),
    ("feasibility_margin", "delta1*delta2 - lambda1^2 (> 0 needed)"),
    ("feasible", "alpha1, alpha2 > 0 with a, b > 0 exist"),
    ("alpha1", "best alpha1 (rho's infimum, at a = 0)"),
    ("alpha2", "best alpha2"),
    ("a", "delta1 - lambda1 alpha1 - lambda2 alpha2 (0: the limit a -> 0+)"),
    ("b", "delta2 - lambda1/alpha1"),
    ("rho", "ultimate bound rho_i [m]"),
)


def _fmt(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    value = float(value)
    if math.isnan(value):
        return "-"
    return f"{value:.5g}"


def _check_labels(results: Sequence[Theorem1Result], agent_labels: Sequence) -> list[str]:
    labels = [str(x) for x in agent_labels]
    if len(labels) != len(results):
        raise ValueError(f"{len(results)} results but {len(labels)} agent labels")
    if not results:
        raise ValueError("no Theorem 1 results to report")
    return labels


def _verdict(results: Sequence[Theorem1Result], labels: list[str]) -> str:
    failed = [lab for lab, r in zip(labels, results) if not r.feasible]
    if not failed:
        return "Theorem 1 conditions HOLD for every agent."
    return (f"Theorem 1 conditions DO NOT HOLD for agent(s) {', '.join(failed)} "
            f"({len(failed)} of {len(results)}): no ultimate bound rho_i.")


def format_check_table(results: Sequence[Theorem1Result], agent_labels: Sequence,
                       pairs: Sequence[PairTightening] | None = None) -> str:
    """Plain-text report of ``tsnr check``: quantities by agent, the verdict, the tightening.

    Parameters
    ----------
    results : sequence of Theorem1Result
        One per agent.
    agent_labels : sequence
        Column heading of each agent (same length as ``results``).
    pairs : sequence of PairTightening, optional
        Neighbour-pair tightening (:func:`tighten_pairs`) to list after the verdict.

    Returns
    -------
    str
        Aligned table (one column per agent, a final column explaining the row), one line
        saying whether Theorem 1's conditions hold, the failure reasons, the pair table.
    """
    labels = _check_labels(results, agent_labels)
    names = [name for name, _ in _ROWS]
    cells = [[_fmt(getattr(r, name)) for r in results] for name in names]
    name_w = max(len(n) for n in names + ["quantity"])
    col_w = [max(len(labels[c]), *(len(row[c]) for row in cells)) for c in range(len(labels))]
    header = "  ".join(["quantity".ljust(name_w)] + [lab.rjust(w) for lab, w in zip(labels, col_w)]
                       + ["meaning"])
    lines = [header, "-" * len(header)]
    for (name, meaning), row in zip(_ROWS, cells):
        lines.append("  ".join([name.ljust(name_w)] + [v.rjust(w) for v, w in zip(row, col_w)]
                               + [meaning]))
    lines.append("")
    lines.append(_verdict(results, labels))
    reasons: dict[str, list[str]] = {}
    for lab, r in zip(labels, results):
        if r.reason is not None:
            reasons.setdefault(r.reason, []).append(lab)
    for reason, labs in reasons.items():
        lines.append(f"  agent(s) {', '.join(labs)}: {reason}")
    if pairs:
        lines.append("")
        rows = [("pair", "rho_ij [m]", "R_min+rho_ij [m]", "R_max-rho_ij [m]", "non-empty")]
        for p in pairs:
            rows.append((f"{p.i}-{p.j}", _fmt(p.rho_ij), _fmt(p.lo), _fmt(p.hi),
                         _fmt(p.nonempty)))
        widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
        for r in rows:
            lines.append("  ".join(v.rjust(w) for v, w in zip(r, widths)))
        undefined = [f"{p.i}-{p.j}" for p in pairs if math.isnan(p.rho_ij)]
        empty = [f"{p.i}-{p.j}" for p in pairs if not p.nonempty and not math.isnan(p.rho_ij)]
        if not undefined and not empty:
            lines.append("Tightened safe sets are non-empty for every pair.")
        if empty:
            lines.append(f"Tightened safe set is EMPTY (R_min + rho_ij > R_max - rho_ij) for "
                         f"pair(s) {', '.join(empty)}.")
        if undefined:
            lines.append(f"Tightened safe set is undefined (no rho_i: Theorem 1 fails) for "
                         f"pair(s) {', '.join(undefined)}.")
    return "\n".join(lines)


def check_to_dict(results: Sequence[Theorem1Result], agent_labels: Sequence,
                  pairs: Sequence[PairTightening] | None = None,
                  saturation: SaturationLevelSet | None = None) -> dict:
    """JSON-ready form of the ``tsnr check`` report (nan becomes None).

    Parameters
    ----------
    results : sequence of Theorem1Result
        One per agent.
    agent_labels : sequence
        Agent identifiers (same length as ``results``).
    pairs : sequence of PairTightening, optional
        Neighbour-pair tightening.
    saturation : SaturationLevelSet, optional
        The auxiliary law's unsaturated level set, under ``"saturation"``.

    Returns
    -------
    dict
        ``{"theorem1_holds", "summary", "agents": [...], "pairs": [...]}`` (and
        ``"saturation"``); every agent entry carries all :class:`Theorem1Result` fields plus
        ``agent``, ``chi_schur``, ``e_schur``.
    """
    labels = _check_labels(results, agent_labels)
    agents = []
    for lab, r in zip(agent_labels, results):
        entry = {"agent": lab}
        entry.update(json_ready(asdict(r)))
        entry["chi_schur"] = r.chi_schur
        entry["e_schur"] = r.e_schur
        agents.append(entry)
    out = {
        "theorem1_holds": all(r.feasible for r in results),
        "summary": _verdict(results, labels),
        "agents": agents,
        "pairs": [json_ready(asdict(p)) for p in (pairs or ())],
    }
    if saturation is not None:
        out["saturation"] = {**json_ready(asdict(saturation)),
                             "initial_inside": list(saturation.initial_inside), "rho_inside": saturation.rho_inside}
    return out


# --------------------------------------------------------------------------- of a config


def lyapunov_weights(cfg, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Q_e, Q_chi): as given, or designed for Theorem 1 (``controller.lyapunov_weights``)."""
    from tsnr_cli.model.design import auxiliary_gain
    from tsnr_cli.config.schema import as_matrix
    from tsnr_cli.model.observer import observer_matrices

    c = cfg.controller
    if c.design("lyapunov_weights") == "given":
        return as_matrix(c.Q_e, 6), as_matrix(c.Q_chi, 12)
    q_e, q_chi, _ = designed_lyapunov_weights(a, b, auxiliary_gain(c), *observer_matrices(cfg, a), compensated(cfg))
    return q_e, q_chi


def compensated(cfg) -> bool:
    """Whether the auxiliary law cancels the observer's disturbance estimate."""
    return cfg.controller.design("aux_compensation") == "estimate"


def theorem1_results(cfg) -> list:
    """Theorem 1 quantities (SPEC 11) of every agent; all agents share the paper's matrices."""
    from tsnr_cli.model.design import auxiliary_gain
    from tsnr_cli.model.disturbances import design_bound
    from tsnr_cli.model.dynamics import discretise

    from tsnr_cli.model.observer import observer_matrices

    a, b = discretise(cfg.simulation.orbit_rate_radps, cfg.simulation.dt_s)
    res = theorem1(a, b, auxiliary_gain(cfg.controller), *observer_matrices(cfg, a), *lyapunov_weights(cfg, a, b),
                   design_bound(cfg.disturbance, cfg.n_agents), compensated(cfg))
    return [res] * cfg.n_agents


def saturation_level_set(cfg, rho: float):
    """The auxiliary law's unsaturated level set of V along this run's reference (``tsnr check``)."""
    from tsnr_cli.model.design import auxiliary_gain
    from tsnr_cli.model.dynamics import build_reference, discretise, initial_state, reference_inputs, reference_states

    sim = cfg.simulation
    a, b = discretise(sim.orbit_rate_radps, sim.dt_s)
    n_steps = int(round(sim.duration_s / sim.dt_s))
    times = np.arange(n_steps + cfg.controller.horizon + 1) * sim.dt_s
    tau = reference_states(build_reference(cfg), np.asarray(cfg.formation.offsets_m, dtype=float), times)
    u_n = reference_inputs(a, b, tau)
    e0 = tau[0] - initial_state(cfg)
    k = auxiliary_gain(cfg.controller)
    chi_gain = np.hstack([k, np.zeros((3, 6))])
    if compensated(cfg):
        from tsnr_cli.model.observer import observer_matrices

        obs = observer_matrices(cfg, a)
        chi_gain = chi_gain + compensation_gain(a, b, *obs) @ np.hstack([obs[3], obs[2]])
    return unsaturated_level_set(k, *lyapunov_weights(cfg, a, b), cfg.controller.u_max_mps2,
                                 np.abs(u_n[:n_steps]).max(axis=(0, 1)), e0, rho, chi_gain)
