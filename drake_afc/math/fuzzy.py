"""Fuzzy systems and Huang–Chien matrix estimators (docs/method.md (Control law, Update laws)).

Everything here is pure numpy and runs inside the controller at about 1 kHz, so the
hot-path functions (:meth:`GaussianRuleBase.firing_strengths`, :func:`estimate_matrix`,
:func:`estimate_matrix_times_vector`, :func:`weight_rate`) use a handful of vectorised
numpy calls, with no Python loop over rules or matrix elements.

Notation (docs/method.md (Conventions, Control law)):

* ``R``  number of rules of a rule base (the paper uses 9);
* ``p``  number of premise inputs of a rule base (docs/method.md (Control law)), or the row count of an
  estimated matrix (docs/method.md (Control law)), depending on context;
* ``q``  column count of an estimated matrix;
* ``phi`` the normalised firing strengths φ ∈ R^R (the fuzzy basis functions of (paper 15)),
  dimensionless, φ_l > 0 and Σφ_l = 1;
* ``theta`` the consequents Θ_A ∈ R^{p×q×R} of one matrix estimator,
  Θ_A[i, j, :] = w_ij (docs/method.md (Control law) "vectorised storage"). Θ has the units of the estimated
  matrix A, because Â = Σ_l Θ[:, :, l] φ_l with dimensionless φ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "GaussianRuleBase",
    "time_basis_rule_base",
    "trajectory_tube_rule_base",
    "estimate_matrix",
    "estimate_matrix_times_vector",
    "weight_rate",
    "huang_chien_matrices",
    "initial_weights",
    "INIT_MODES",
    "EstimatorSpec",
    "ESTIMATOR_SPECS",
    "total_consequents",
]

_add_reduce = np.add.reduce
_min_reduce = np.minimum.reduce
_exp = np.exp
_isfinite = math.isfinite


# ---------------------------------------------------------------------------------------
# Rule base (docs/method.md (Control law), (paper 14), (paper 15))
# ---------------------------------------------------------------------------------------
class GaussianRuleBase:
    """R rules with Gaussian membership functions, product inference, singleton fuzzifier
    and centroid defuzzifier (docs/method.md (Control law), (paper 14)–(paper 15)).

    Rule j: IF u_1 is A_1j and ... and u_p is A_pj THEN y = θ_j, with
    μ_ij(u_i) = exp(-((u_i - c_ij)/σ_ij)^2). The normalised firing strengths
    φ_j = Π_i μ_ij / Σ_l Π_i μ_il are computed in the log domain (docs/method.md (Control law)):
    a_j = -Σ_i ((u_i - c_ij)/σ_ij)^2 and φ = softmax(a), with the maximum of a
    subtracted before exp, so inputs far from every centre never underflow to 0/0.

    Parameters
    ----------
    centres : array (R, p)
        c_ij stored as ``centres[j, i]``: row j is the centre of rule j, in the units of
        the premise input u (e.g. rad, rad/s, s).
    widths : array (p,) or (R, p)
        σ_ij > 0 in the units of u: one width per input dimension shared by all rules,
        or one per rule and dimension.

    Raises
    ------
    ValueError
        for wrong shapes, R < 1 or p < 1, non-finite centres, and non-positive or
        non-finite widths.
    """

    __slots__ = ("_centres", "_widths", "_inv_widths", "_num_rules", "_num_inputs")

    def __init__(self, centres, widths):
        c = np.array(centres, dtype=float)  # copy: the rule base owns its data
        if c.ndim != 2:
            raise ValueError(f"centres must have shape (R, p) (2-D), got shape {c.shape}")
        R, p = c.shape
        if R < 1:
            raise ValueError(f"a rule base needs at least one rule (R >= 1), got R = {R}")
        if p < 1:
            raise ValueError(f"a rule base needs at least one input (p >= 1), got p = {p}")
        if not np.all(np.isfinite(c)):
            raise ValueError("centres must be finite (found NaN or inf)")
        w = np.array(widths, dtype=float)
        if w.shape not in ((p,), (R, p)):
            raise ValueError(
                f"widths must have shape (p,) = ({p},) or (R, p) = ({R}, {p}), got shape {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError("widths must be finite (found NaN or inf)")
        if not np.all(w > 0.0):
            raise ValueError(f"widths must be strictly positive, got min width {w.min()!r}")
        inv_w = 1.0 / w
        if not np.all(np.isfinite(inv_w)):
            raise ValueError("widths are so small that 1/width overflows")
        for arr in (c, w, inv_w):
            arr.flags.writeable = False
        self._centres = c
        self._widths = w
        self._inv_widths = inv_w
        self._num_rules = R
        self._num_inputs = p

    @property
    def num_rules(self) -> int:
        """R, the number of rules."""
        return self._num_rules

    @property
    def num_inputs(self) -> int:
        """p, the number of premise inputs."""
        return self._num_inputs

    @property
    def centres(self) -> np.ndarray:
        """Read-only (R, p) centres, units of u."""
        return self._centres

    @property
    def widths(self) -> np.ndarray:
        """Read-only widths as given, (p,) or (R, p), units of u."""
        return self._widths

    def firing_strengths(self, u) -> np.ndarray:
        """Normalised firing strengths φ(u) of (paper 15), shape (R,), dimensionless.

        ``u`` has shape (p,) in the units of the centres (a scalar is accepted when p = 1).
        Returns a new array with φ_j ∈ (0, 1] — individual φ_j may round to 0 only
        when a rule is more than ~700 log-units weaker than the best — and Σφ_j = 1.

        Raises ValueError if u has the wrong shape or contains NaN/inf (also if u is
        so large, ~1e154·σ, that the squared distance overflows).
        """
        u = np.asarray(u, dtype=float)
        if u.shape != (self._num_inputs,) and not (u.ndim == 0 and self._num_inputs == 1):
            raise ValueError(
                f"premise input u must have shape ({self._num_inputs},), got shape {u.shape}")
        d = (u - self._centres) * self._inv_widths  # (R, p)
        a = _add_reduce(d * d, 1)  # (R,) = -log-strength, >= 0
        m = _min_reduce(a)
        # One scalar test covers NaN/inf anywhere in u: a NaN in u makes every a_j NaN,
        # an inf makes every a_j inf (distances are sums of squares, so no inf - inf).
        if not _isfinite(m):
            if not np.all(np.isfinite(u)):
                raise ValueError(f"premise input u contains NaN or inf: {u!r}")
            raise ValueError(
                f"premise input u is too far from the centres (squared distance overflows): {u!r}")
        e = _exp(m - a)  # max of the log-strength subtracted: best rule has e = 1
        e /= _add_reduce(e)
        return e

    __call__ = firing_strengths

    def __repr__(self) -> str:
        return f"GaussianRuleBase(num_rules={self._num_rules}, num_inputs={self._num_inputs})"


# ---------------------------------------------------------------------------------------
# Premise builders (docs/method.md (Control law))
# ---------------------------------------------------------------------------------------
def time_basis_rule_base(horizon_s: float, num_rules: int = 9) -> GaussianRuleBase:
    """Option (C) of docs/method.md (Control law): a single premise input u = t (s).

    Centres t_j = (j-1)·T/(R-1), j = 1..R (so t_1 = 0, t_R = T), shared width T/(R-1), s.
    Requires T > 0 finite and R >= 2.
    """
    T = float(horizon_s)
    if not (math.isfinite(T) and T > 0.0):
        raise ValueError(f"horizon_s must be a positive finite time in s, got {horizon_s!r}")
    if int(num_rules) != num_rules or num_rules < 2:
        raise ValueError(f"the time basis needs an integer num_rules >= 2, got {num_rules!r}")
    R = int(num_rules)
    centres = np.linspace(0.0, T, R).reshape(R, 1)
    return GaussianRuleBase(centres, np.array([T / (R - 1)]))


def trajectory_tube_rule_base(samples, min_widths) -> GaussianRuleBase:
    """Option (A) of docs/method.md (Control law): rules centred on R samples of the planned motion.

    ``samples`` (R, p): row j is c_·j, e.g. q_plan(t_j) (rad) or [q_plan; qdot_plan](t_j).
    ``min_widths`` (p,) (or a scalar for all inputs): σ_min,i > 0 in the units of input i
    (docs/method.md (Control law) suggests 0.05 rad for positions, 0.1 rad/s for velocities).

    Shared width per input dimension: σ_i = max((max_j c_ij - min_j c_ij)/(R-1), σ_min,i).
    Requires R >= 2.
    """
    c = np.array(samples, dtype=float)
    if c.ndim != 2:
        raise ValueError(f"samples must have shape (R, p) (2-D), got shape {c.shape}")
    R, p = c.shape
    if R < 2:
        raise ValueError(f"the trajectory tube needs at least 2 samples (R >= 2), got R = {R}")
    if p < 1:
        raise ValueError(f"samples must have at least one input column, got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("samples must be finite (found NaN or inf)")
    mw = np.array(min_widths, dtype=float)
    if mw.ndim == 0:
        mw = np.full(p, float(mw))
    if mw.shape != (p,):
        raise ValueError(f"min_widths must be a scalar or have shape ({p},), got shape {mw.shape}")
    if not (np.all(np.isfinite(mw)) and np.all(mw > 0.0)):
        raise ValueError(f"min_widths must be positive and finite, got {mw!r}")
    spread = (c.max(axis=0) - c.min(axis=0)) / (R - 1)
    return GaussianRuleBase(c, np.maximum(spread, mw))


# ---------------------------------------------------------------------------------------
# Matrix estimators (docs/method.md (Control law)) and update laws (docs/method.md (Update laws), (paper 20))
# ---------------------------------------------------------------------------------------
def estimate_matrix(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Â = W_Aᵀ Φ_A of docs/method.md (Control law), i.e. Â_ij = Σ_l Θ_ijl φ_l = einsum('ijl,l->ij').

    ``theta`` (p, q, R) in the units of A; ``phi`` (R,) dimensionless. Returns (p, q),
    units of A.
    """
    return theta @ phi


def estimate_matrix_times_vector(theta: np.ndarray, phi: np.ndarray, b) -> np.ndarray:
    """Â b of docs/method.md (Control law), i.e. Σ_jl Θ_ijl φ_l b_j = einsum('ijl,l,j->i'), shape (p,).

    ``theta`` (p, q, R) units of A; ``phi`` (R,); ``b`` (q,) in the units of the
    regressor (ν̇_r, ẋ_r, v_r of docs/method.md (Control law)) or the scalar 1 for G estimators (q = 1).
    Result units: [A]·[b] (a force/torque for the estimators of (paper 16)–(paper 17)).
    """
    # Two small BLAS matvecs beat einsum's generic path at these sizes.
    if np.ndim(b):
        return (theta @ phi) @ b
    a = theta @ phi
    if a.shape[1] != 1:
        raise ValueError(f"a scalar b needs a single-column estimate (q = 1), got q = {a.shape[1]}")
    return a[:, 0] * b


def weight_rate(gain, s_rows, b, phi, theta=None, sigma: float = 0.0) -> np.ndarray:
    """Consequent rate dΘ/dt of the update laws (paper 20), element form of docs/method.md (Update laws), shape (p, q, R).

        dθ_ijl/dt = -γ_ijl (s_i b_j φ_l + σ θ_ijl)

    The σ θ term is the optional σ-modification of docs/method.md (Deviations) ("-σŴ inside the bracket");
    it is omitted when ``sigma == 0``.

    Parameters
    ----------
    gain : float or array broadcastable to (p, q, R)
        γ_ijl > 0, the diagonal of Q_A^{-1}: a scalar, per row (p, 1, 1) (docs/method.md (Deviations)
        row scaling, e.g. ``(gbar * rho).reshape(-1, 1, 1)``) or full (p, q, R).
        1-D/2-D gains are rejected because a (p,) array would silently broadcast
        along the rule axis. Positivity is not checked (hot path).
    s_rows : (p,)
        the entries of the sliding vector s (docs/method.md (References and sliding vector)) that drive this estimator's rows
        (all 7 for A_t, B_tx, B_tv; s_x for G_x; s_v for G_v).
    b : (q,) or scalar
        the estimator's regressor: ν̇_r (A_t), ẋ_r (B_tx), v_r (B_tv), 1 (G_x, G_v).
    phi : (R,)
        firing strengths of the estimator's rule base.
    theta : (p, q, R), optional
        current consequents Θ̂ (needed only if ``sigma != 0``).
    sigma : float >= 0
        σ-modification leakage, units of 1/γ · [s][b] / [A] (so that σθ ~ s b φ).

    Returns a new (p, q, R) array, units [A]/s.
    """
    s = np.asarray(s_rows, dtype=float)
    phi = np.asarray(phi, dtype=float)
    g = np.asarray(gain, dtype=float)
    if g.ndim not in (0, 3):
        raise ValueError(
            "gain must be a scalar or broadcastable 3-D array ((p,1,1) per row, or (p,q,R)); "
            f"got shape {g.shape} — reshape per-row gains with .reshape(-1, 1, 1)")
    if s.ndim != 1 or phi.ndim != 1:
        raise ValueError(f"s_rows and phi must be 1-D, got shapes {s.shape} and {phi.shape}")
    if sigma:
        if sigma < 0.0:
            raise ValueError(f"sigma must be >= 0, got {sigma!r}")
        if theta is None:
            raise ValueError("sigma-modification (sigma != 0) needs the current theta")
    bp = np.multiply.outer(b, phi) if np.ndim(b) else b * phi.reshape(1, -1)  # (q, R)
    if g.ndim == 0 or (g.shape[1] == 1 and g.shape[2] == 1):
        # Scalar or per-row gain: fold it into s (p multiplies instead of p·q·R).
        gs = g * s if g.ndim == 0 else g[:, 0, 0] * s
        np.negative(gs, out=gs)
        rate = gs[:, None, None] * bp
        if sigma:
            _check_theta_shape(theta, rate.shape)
            rate -= (sigma * g) * theta
    else:
        rate = (-s)[:, None, None] * bp
        if sigma:
            _check_theta_shape(theta, rate.shape)
            rate -= sigma * theta
        rate *= g
    return rate


def _check_theta_shape(theta, shape):
    if np.shape(theta) != shape:
        raise ValueError(f"theta must have shape {shape}, got {np.shape(theta)}")


def huang_chien_matrices(theta: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The explicit Huang–Chien "representation 2" matrices of docs/method.md (Control law) (reference/test use).

    Rows are indexed by the triple (i, j, l), flattened as r = (i·q + j)·R + l (the C
    order of Θ's (p, q, R) layout):

        W_A ∈ R^{pqR×p}:  W_A[(i,j,l), i] = θ_ijl,      zero elsewhere,
        Φ_A ∈ R^{pqR×q}:  Φ_A[(i,j,l), j] = φ_ij,l,     zero elsewhere,

    so that W_Aᵀ Φ_A = Â (= :func:`estimate_matrix`). ``phi`` is (R,) (shared premise,
    docs/method.md (Control law)) or (p, q, R) (one premise per element). Returned as dense arrays.
    Applied to a Θ-shaped rate or weight error, W_A maps it into the same layout.
    """
    theta = np.asarray(theta, dtype=float)
    if theta.ndim != 3:
        raise ValueError(f"theta must have shape (p, q, R), got shape {theta.shape}")
    p, q, R = theta.shape
    phi_full = np.broadcast_to(np.asarray(phi, dtype=float), theta.shape)
    n = p * q * R
    rows = np.arange(n)
    W = np.zeros((n, p))
    Phi = np.zeros((n, q))
    W[rows, rows // (q * R)] = theta.ravel()
    Phi[rows, (rows // R) % q] = phi_full.ravel()
    return W, Phi


INIT_MODES = ("zero", "scaled_uniform", "literal_uniform")


def initial_weights(shape, mode: str, row_scale=None, rng=None) -> np.ndarray:
    """Initial consequents Θ(0) of shape (p, q, R) (docs/method.md (Control law, Deviations)).

    mode:
      * ``"zero"``            Θ(0) = 0 (the default of docs/method.md (Control law));
      * ``"scaled_uniform"``  θ_ijl ~ U[0, 1] · row_scale[i] (per-row magnitude c_A,i,
        units of A; ``row_scale`` is required, shape (p,) or scalar, >= 0);
      * ``"literal_uniform"`` θ_ijl ~ U[0, 1], the paper's literal choice (diverges on
        the LWR, docs/method.md (Control law)); ``row_scale`` is ignored.

    ``rng`` is a ``numpy.random.Generator`` (or an int seed) and is required by the two
    random modes so that runs are reproducible.
    """
    if mode not in INIT_MODES:
        raise ValueError(f"unknown initial-weight mode {mode!r}; valid modes: {', '.join(INIT_MODES)}")
    shape = tuple(int(k) for k in np.atleast_1d(shape))
    if len(shape) != 3 or min(shape) < 1:
        raise ValueError(f"shape must be (p, q, R) with positive entries, got {shape}")
    if mode == "zero":
        return np.zeros(shape)
    if rng is None:
        raise ValueError(f"mode {mode!r} needs rng (e.g. numpy.random.default_rng(seed))")
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    theta = rng.uniform(0.0, 1.0, size=shape)
    if mode == "literal_uniform":
        return theta
    if row_scale is None:
        raise ValueError("mode 'scaled_uniform' needs row_scale (shape (p,) or scalar)")
    scale = np.array(row_scale, dtype=float)
    if scale.ndim == 0:
        scale = np.full(shape[0], float(scale))
    if scale.shape != (shape[0],):
        raise ValueError(f"row_scale must be a scalar or have shape ({shape[0]},), got {scale.shape}")
    if not (np.all(np.isfinite(scale)) and np.all(scale >= 0.0)):
        raise ValueError(f"row_scale must be finite and >= 0, got {scale!r}")
    theta *= scale.reshape(-1, 1, 1)
    return theta


# ---------------------------------------------------------------------------------------
# The paper's five estimators (docs/method.md (Control law, Update laws))
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EstimatorSpec:
    """One matrix estimator: its name, estimated-matrix shape (p, q) and the rows of the
    7-vector sliding variable s (docs/method.md (References and sliding vector), 0-based) that drive its update law (paper 20)."""

    name: str
    rows: tuple[int, ...]
    shape: tuple[int, int]

    def __post_init__(self):
        if len(self.shape) != 2 or min(self.shape) < 1:
            raise ValueError(f"{self.name}: shape must be (p, q) with p, q >= 1, got {self.shape}")
        if len(self.rows) != self.shape[0]:
            raise ValueError(
                f"{self.name}: {len(self.rows)} driving rows for a matrix with {self.shape[0]} rows")

    def theta_shape(self, num_rules: int) -> tuple[int, int, int]:
        """Shape (p, q, R) of Θ for this estimator."""
        return (self.shape[0], self.shape[1], int(num_rules))

    def num_consequents(self, num_rules: int) -> int:
        """p·q·R."""
        return self.shape[0] * self.shape[1] * int(num_rules)


ESTIMATOR_SPECS: tuple[EstimatorSpec, ...] = (
    EstimatorSpec("A_t", tuple(range(7)), (7, 7)),
    EstimatorSpec("B_tx", tuple(range(7)), (7, 6)),
    EstimatorSpec("B_tv", tuple(range(7)), (7, 1)),
    EstimatorSpec("G_x", tuple(range(6)), (6, 1)),
    EstimatorSpec("G_v", (6,), (1, 1)),
)


def total_consequents(num_rules: int = 9, specs=ESTIMATOR_SPECS) -> int:
    """Σ p·q·R over the estimators (945 for the paper's five with R = 9, docs/method.md (Control law))."""
    return sum(spec.num_consequents(num_rules) for spec in specs)
