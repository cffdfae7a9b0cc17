"""Task/null-space decomposition of a 7-DOF arm with one degree of redundancy (docs/method.md (Robot model and decomposition)).

Plain numpy functions on arrays (no Drake types). Conventions:
  * J is the 6x7 geometric Jacobian of the tool point E in the world frame, rows [v; w]
    (``permute_drake_jacobian`` converts Drake's [w; v] rows);
  * M is the 7x7 joint inertia of the (nominal) model;
  * Z is the 1x7 null-space basis (J Z^T = 0), Zbar = Lambda_v^-1 Z M its dynamically consistent dual,
    v = Zbar qdot the null-space velocity, and tau = J^T F_x + Zbar^T F_n the torque map.

Near singularities the task inertia is damped (``task_inertia``):
    Lambda_x = (J M^-1 J^T + lambda^2 I)^-1,   lambda^2 = lambda_max^2 (1 - (w / w_0)^2)  for w < w_0, else 0,
with w = |z| = sqrt(det(J J^T)) the manipulability, so the inverse is exact away from singularities and
finite at them (Nakamura-Hanafusa / Chiaverini damped least squares with a manipulability schedule).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.linalg import lapack

# Drake's spatial rows are [w; v]; task rows here are [v; w].
_TASK_ROWS_FROM_DRAKE = np.array([3, 4, 5, 0, 1, 2])
_COFACTOR_SIGNS = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0])
# For each deleted column i, the indices of the 6 remaining columns.
_MINOR_COLUMNS = np.array([[j for j in range(7) if j != i] for i in range(7)])


def permute_drake_jacobian(J_drake: np.ndarray) -> np.ndarray:
    """Rows [w; v] (Drake's SpatialVelocity order) -> [v; w] (task order). Also for 6-vectors."""
    return np.asarray(J_drake)[_TASK_ROWS_FROM_DRAKE]


def cofactor_null_vector(J: np.ndarray) -> np.ndarray:
    """The generalised cross product z of the six rows of J (6x7): z_i = (-1)^i det(J without column i)
    (0-based i). J z = 0 exactly, |z|^2 = det(J J^T), and z is a polynomial in J (smooth, never flips)."""
    minors = np.asarray(J)[:, _MINOR_COLUMNS].transpose(1, 0, 2)  # (7, 6, 6)
    return _COFACTOR_SIGNS * np.linalg.det(minors)


def singular_null_vector(J: np.ndarray) -> np.ndarray:
    """A unit vector of the null space of J from its SVD, for configurations where z vanishes (J rank < 6).

    Sign fixed so the largest-magnitude entry is positive (deterministic; continuity is not guaranteed
    there, which is why the cofactor vector is used everywhere else)."""
    _, _, Vt = np.linalg.svd(J)
    z = Vt[-1]
    return z if z[np.argmax(np.abs(z))] > 0 else -z


def damping_for_manipulability(manipulability: float, threshold: float, max_damping: float) -> float:
    """lambda^2 of the damped inverse: 0 above ``threshold``, rising to ``max_damping`` at w = 0."""
    if manipulability >= threshold or threshold <= 0.0:
        return 0.0
    ratio = manipulability / threshold
    return max_damping * (1.0 - ratio * ratio)


_LOWER = {n: np.tril_indices(n, -1) for n in (6, 7)}


def spd_inverse(A: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive-definite matrix by Cholesky (LAPACK potrf/potri).

    Direct LAPACK: for 6x6/7x7 matrices the wrappers of scipy.linalg.cho_factor/cho_solve cost several times
    more than the factorisation itself. Raises numpy.linalg.LinAlgError if A is not positive definite."""
    factor, info = lapack.dpotrf(A, lower=False, clean=True)
    if info != 0:
        raise np.linalg.LinAlgError(f"matrix is not positive definite (potrf info {info})")
    inverse, info = lapack.dpotri(factor, lower=False, overwrite_c=True)
    if info != 0:
        raise np.linalg.LinAlgError(f"inversion failed (potri info {info})")
    lower = _LOWER.get(A.shape[0]) or np.tril_indices(A.shape[0], -1)
    inverse[lower] = inverse.T[lower]  # potri fills the upper triangle only
    return inverse


def task_inertia(J: np.ndarray, M_inv_JT: np.ndarray, damping: float = 0.0) -> np.ndarray:
    """Lambda_x = (J M^-1 J^T + damping I)^-1, given M^-1 J^T."""
    A = J @ M_inv_JT
    if damping > 0.0:
        A[np.diag_indices(6)] += damping
    return spd_inverse(A)


def mass_normalised_null_basis(z: np.ndarray, M: np.ndarray) -> tuple[np.ndarray, float]:
    """Z = z^T / sqrt(z^T M z) (so Lambda_v = Z M Z^T = 1, docs/method.md (Robot model and decomposition)) and the scale kappa."""
    kappa = float(np.sqrt(z @ M @ z))
    return z / kappa, kappa


def unit_null_basis(z: np.ndarray) -> tuple[np.ndarray, float]:
    """Z = z^T / |z| and the scale kappa = |z|."""
    kappa = float(np.linalg.norm(z))
    return z / kappa, kappa


def null_dual(Z: np.ndarray, M: np.ndarray) -> tuple[np.ndarray, float]:
    """(Zbar, Lambda_v): Lambda_v = Z M Z^T and Zbar = Lambda_v^-1 Z M (1x7, as a flat array)."""
    ZM = Z @ M
    Lambda_v = float(ZM @ Z)
    return ZM / Lambda_v, Lambda_v


def torque_from_task_force(J: np.ndarray, Zbar: np.ndarray, task_force: np.ndarray) -> np.ndarray:
    """tau = J^T F_x + Zbar^T F_n for task_force = [F_x (6); F_n (1)]."""
    return J.T @ task_force[:6] + Zbar * task_force[6]


class ModelTerms(NamedTuple):
    """The dynamics terms at one state that only model-based controllers read (the adaptive law does not)."""

    Jdot_qdot: np.ndarray  # 6, Jdot qdot (m/s^2; rad/s^2), task rows [v; w]
    bias: np.ndarray  # 7, C(q, qdot) qdot (N m)
    gravity: np.ndarray  # 7, g(q): the torque that holds the arm against gravity (N m)


@dataclass(frozen=True)
class Decomposition:
    """Everything the controllers need about one configuration, computed once per state.

    Frames: world W, tool point E. Task rows [v; w]. ``model_terms``: the :class:`ModelTerms` at this state, or an
    object with the same attributes that computes each when first read (the model-free law reads none of them: its
    tick does not pay for three more model queries; the speed barrier reads ``bias`` and ``gravity`` only).
    """

    q: np.ndarray
    qdot: np.ndarray
    position: np.ndarray  # p_WE (m)
    rotation: np.ndarray  # R_WE
    J: np.ndarray  # 6x7
    M: np.ndarray  # 7x7 nominal inertia
    M_inv: np.ndarray  # 7x7
    Lambda_x: np.ndarray  # 6x6
    J_bar: np.ndarray  # 7x6, M^-1 J^T Lambda_x
    z: np.ndarray  # 7, cofactor vector (unscaled)
    Z: np.ndarray  # 7, null basis (row as a flat array)
    Z_bar: np.ndarray  # 7
    Lambda_v: float
    task_velocity: np.ndarray  # 6, J qdot
    null_velocity: float  # Zbar qdot
    manipulability: float  # |z| = sqrt(det J J^T)
    damping: float  # lambda^2 used in Lambda_x (0 away from singularities)
    model_terms: ModelTerms  # or a lazy object with its attributes

    @classmethod
    def assemble(cls, **fields) -> "Decomposition":
        """``Decomposition(**fields)`` without the frozen dataclass's one object.__setattr__ per field (a third of
        the cost, on every tick); the same names are required (ValueError otherwise)."""
        if fields.keys() != _DECOMPOSITION_FIELDS:
            raise ValueError(f"Decomposition.assemble: fields {sorted(set(fields) ^ _DECOMPOSITION_FIELDS)} differ")
        decomposition = object.__new__(cls)
        decomposition.__dict__.update(fields)
        return decomposition

    @property
    def Jdot_qdot(self) -> np.ndarray:  # noqa: N802 -- the method's symbol
        """Jdot qdot (6; m/s^2, rad/s^2), task rows [v; w]."""
        return self.model_terms.Jdot_qdot

    @property
    def bias(self) -> np.ndarray:
        """C(q, qdot) qdot (7, N m)."""
        return self.model_terms.bias

    @property
    def gravity(self) -> np.ndarray:
        """g(q) (7, N m): the torque that holds the arm against gravity."""
        return self.model_terms.gravity

    @property
    def is_damped(self) -> bool:
        return self.damping > 0.0

    def torque(self, task_force: np.ndarray) -> np.ndarray:
        return torque_from_task_force(self.J, self.Z_bar, task_force)


_DECOMPOSITION_FIELDS = frozenset(field.name for field in dataclasses.fields(Decomposition))


def residual_velocity(d: Decomposition) -> np.ndarray:
    """(I - Jbar J - Z^T Zbar) qdot (rad/s): the joint velocity that neither the task nor the null-space
    coordinates see. Exactly 0 (round-off) away from singularities, where [Jbar Z^T] inverts [J; Zbar];
    with a damped inverse it holds the motion along the lost task directions (and, at a multiple
    singularity such as the stretched-up arm q = 0, the extra internal motions of the aligned joints)."""
    return d.qdot - d.J_bar @ (d.J @ d.qdot) - d.Z * float(d.Z_bar @ d.qdot)


def singularity_damping_torque(d: Decomposition, gain: float) -> np.ndarray:
    """-gain M (residual velocity) (N m) while the inverse is damped, else 0 (``gain`` in 1/s).

    Why: a damped inverse leaves the residual motion uncontrolled (no controller term reaches it), so near a
    singularity joints can spin up in it; mass-weighted damping of exactly that motion brakes them and
    vanishes once the decomposition is exact again (so a run away from singularities is unchanged)."""
    if not d.is_damped or gain <= 0.0:
        return np.zeros(len(d.qdot))
    return -gain * (d.M @ residual_velocity(d))


class NullSpace(NamedTuple):
    """The task/null split of J (6x7, rows [v; w]) and M at one configuration (:func:`null_space`)."""

    z: np.ndarray  # the null vector (cofactor; the SVD one where J is singular)
    manipulability: float  # |cofactor null vector| = sqrt(det J J^T)
    damping: float  # lambda^2 of the damped task inverse (0: exact)
    Z: np.ndarray  # null basis (7), scaled per null_scaling
    Z_bar: np.ndarray  # its inertia-weighted dual (7)
    Lambda_v: float  # null-space inertia
    M_inv: np.ndarray | None  # 7x7; None without the task inverse
    Lambda_x: np.ndarray | None  # task inertia 6x6 (damped); None without the task inverse
    J_bar: np.ndarray | None  # dynamically consistent inverse 7x6; None without the task inverse


def null_space(J: np.ndarray, M: np.ndarray, null_scaling: str = "mass", singular_threshold: float = 1e-3,
               max_damping: float = 1e-4, with_task_inverse: bool = True) -> NullSpace:
    """Z, Zbar (and M^-1, Lambda_x, Jbar with ``with_task_inverse``) of J and M: the formulas of docs/method.md
    (Robot model and decomposition) that the projector (:func:`decompose`) and the null-space rates share."""
    z = cofactor_null_vector(J)
    manipulability = float(np.linalg.norm(z))
    damping = damping_for_manipulability(manipulability, singular_threshold, max_damping)
    M_inv = Lambda_x = J_bar = None
    if with_task_inverse:
        M_inv = spd_inverse(M)
        M_inv_JT = M_inv @ J.T
        Lambda_x = task_inertia(J, M_inv_JT, damping)
        J_bar = M_inv_JT @ Lambda_x
    if manipulability < 1e-12:
        z = singular_null_vector(J)
    if null_scaling == "mass":
        Z, _ = mass_normalised_null_basis(z, M)
    elif null_scaling == "unit":
        Z, _ = unit_null_basis(z)
    else:
        raise ValueError(f"null_scaling must be 'mass' or 'unit', got {null_scaling!r}")
    Z_bar, Lambda_v = null_dual(Z, M)
    return NullSpace(z, manipulability, damping, Z, Z_bar, Lambda_v, M_inv, Lambda_x, J_bar)


def decompose(q, qdot, position, rotation, J, M, model_terms, *, null_scaling: str = "mass",
              singular_threshold: float = 1e-3, max_damping: float = 1e-4) -> Decomposition:
    """Builds the Decomposition from the model quantities at one state (docs/method.md (Robot model and
    decomposition)); ``model_terms`` as Decomposition's."""
    z, manipulability, damping, Z, Z_bar, Lambda_v, M_inv, Lambda_x, J_bar = null_space(
        J, M, null_scaling, singular_threshold, max_damping)
    return Decomposition(
        q=q, qdot=qdot, position=position, rotation=rotation, J=J, M=M, M_inv=M_inv, Lambda_x=Lambda_x,
        J_bar=J_bar, z=z, Z=Z, Z_bar=Z_bar, Lambda_v=Lambda_v, task_velocity=J @ qdot,
        null_velocity=float(Z_bar @ qdot), manipulability=manipulability, damping=damping, model_terms=model_terms)
