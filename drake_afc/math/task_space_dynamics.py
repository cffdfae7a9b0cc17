"""Ground truth of the joint-space model (docs/method.md (Robot model and decomposition)) and of the combined task + null-space
dynamics (docs/method.md (Robot model and decomposition), the paper's eq. 13):

    A_t [xddot; vdot] + B_tx xdot + B_tv v + [G_x; G_v] = [F_x; F_n] + [F_ext; 0].

Small functions on numpy arrays, plus thin helpers that evaluate them with the nominal plant of a
``TaskNullSpaceProjector`` (``combined_model`` for oracle controllers, ``generic_combined_model`` and the
derivative helpers for tests).

Conventions as in drake_afc.math.decomposition: J is 6x7 with rows [v; w]; Z, Zbar are flat 7-vectors;
T := J_E^-1 = [Jbar  Z^T] (7x7), so J_E^-T = T^T = [Jbar^T; Z]. ``bias`` means C(q, qdot) qdot
(Drake's CalcBiasTerm), ``g`` the gravity torque g(q) (minus Drake's CalcGravityGeneralizedForces).

Not part of the model of docs/method.md (Robot model and decomposition): joint viscous damping D qdot, if a model declares any (``joint_damping``
returns D's diagonal; Drake applies -D qdot in forward dynamics, CalcBiasTerm does not include it).

Validity: the closed forms use J Jbar = I, which holds only where the inverse is not damped
(manipulability above the projector's ``singular_threshold``). Below it ``combined_model`` still returns
finite values, built from the damped Lambda_x, but they are an approximation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from drake_afc.math.decomposition import (
    Decomposition,
    cofactor_null_vector,
    mass_normalised_null_basis,
    singular_null_vector,
    unit_null_basis,
)

DEFAULT_FD_STEP = 1e-6  # h of the central differences along qdot (docs/method.md (Robot model and decomposition, Claims))


# --------------------------------------------------------------------------------------------------------
# docs/method.md (Robot model and decomposition): the joint-space model
# --------------------------------------------------------------------------------------------------------

def christoffel_from_bias(bias: Callable[[np.ndarray], np.ndarray], qdot: np.ndarray) -> np.ndarray:
    """The Christoffel C(q, qdot) (7x7) by polarisation of the bias vector c(q, w) = C(q, w) w.

    ``bias(W)`` returns c(q, W[k]) for each row of the (2n x n) batch W at the fixed q.  Since c is a
    quadratic form in w with symmetric Christoffel coefficients, C(q, qdot) e_j = [c(qdot + e_j) -
    c(qdot - e_j)] / 4 exactly (14 evaluations for n = 7).  Then C qdot = c and Mdot = C + C^T."""
    qdot = np.asarray(qdot, dtype=float)
    n = qdot.shape[0]
    E = np.eye(n)
    c = np.asarray(bias(np.vstack([qdot + E, qdot - E])))
    return 0.25 * (c[:n] - c[n:]).T


def directional_derivative(f: Callable[[np.ndarray], np.ndarray], q: np.ndarray, qdot: np.ndarray,
                           h: float = DEFAULT_FD_STEP) -> np.ndarray:
    """d/dt f(q(t)) = (df/dq) qdot by the central difference [f(q + h qdot) - f(q - h qdot)] / 2h."""
    q = np.asarray(q, dtype=float)
    qdot = np.asarray(qdot, dtype=float)
    return (np.asarray(f(q + h * qdot)) - np.asarray(f(q - h * qdot))) / (2.0 * h)


def null_basis(J: np.ndarray, M: np.ndarray, scaling: str = "mass") -> np.ndarray:
    """Z (flat 7) of drake_afc.math.decomposition.decompose for (J, M): the cofactor vector scaled to
    Lambda_v = 1 ("mass") or |Z| = 1 ("unit"), the same sign convention (for finite differences of Z)."""
    z = cofactor_null_vector(J)
    if np.linalg.norm(z) < 1e-12:
        z = singular_null_vector(J)
    if scaling == "mass":
        return mass_normalised_null_basis(z, M)[0]
    if scaling == "unit":
        return unit_null_basis(z)[0]
    raise ValueError(f"scaling must be 'mass' or 'unit', got {scaling!r}")


# --------------------------------------------------------------------------------------------------------
# docs/method.md (Robot model and decomposition): the combined task + null-space model
# --------------------------------------------------------------------------------------------------------

def total_inertia(Lambda_x: np.ndarray, Lambda_v: float) -> np.ndarray:
    """A_t = blkdiag(Lambda_x, Lambda_v) (7x7)."""
    A = np.zeros((7, 7))
    A[:6, :6] = Lambda_x
    A[6, 6] = Lambda_v
    return A


def coupling_closed_form(Lambda_x: np.ndarray, J: np.ndarray, J_bar: np.ndarray, Jdot: np.ndarray,
                         M: np.ndarray, M_inv: np.ndarray, C: np.ndarray, Z: np.ndarray, Zdot: np.ndarray):
    """(mu_x 6x6, mu_xv 6, mu_vx 6 (a row), mu_v float) of docs/method.md (Robot model and decomposition), closed forms (no Jbar-dot):

        mu_x  = Lambda_x (J M^-1 C - Jdot) Jbar,     mu_xv = Lambda_x (J M^-1 C - Jdot) Z^T,
        mu_vx = -mu_xv^T,                            mu_v  = Z (M Zdot^T + C Z^T)  (= Lambda_v-dot / 2).
    """
    K = Lambda_x @ (J @ M_inv @ C - Jdot)  # 6x7
    mu_xv = K @ Z
    mu_v = float(Z @ (M @ Zdot + C @ Z))
    return K @ J_bar, mu_xv, -mu_xv, mu_v


def coupling_generic(T: np.ndarray, T_dot: np.ndarray, M: np.ndarray, C: np.ndarray) -> np.ndarray:
    """B_t = J_E^-T (C J_E^-1 + M d/dt J_E^-1) = T^T (C T + M Tdot) (7x7), with T = J_E^-1."""
    return T.T @ (C @ T + M @ T_dot)


def inertia_generic(T: np.ndarray, M: np.ndarray) -> np.ndarray:
    """A_t = J_E^-T M J_E^-1 = T^T M T (7x7)."""
    return T.T @ M @ T


def task_gravity(J_bar: np.ndarray, Z: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, float]:
    """(G_x, G_v) = (Jbar^T g, Z g)."""
    return J_bar.T @ g, float(Z @ g)


@dataclass(frozen=True)
class CombinedModel:
    """The terms of (paper 13) at one state, with the nominal model. Rows [task (6); null (1)].

    A_t (7x7) = blkdiag(Lambda_x, Lambda_v); B_tx (7x6) = [mu_x; mu_vx]; B_tv (7x1) = [mu_xv; mu_v];
    G_x (6) = Jbar^T g; G_v (1,) = Z g.
    """

    A_t: np.ndarray
    B_tx: np.ndarray
    B_tv: np.ndarray
    G_x: np.ndarray
    G_v: np.ndarray

    @property
    def B_t(self) -> np.ndarray:
        """[B_tx  B_tv] (7x7)."""
        return np.hstack([self.B_tx, self.B_tv])

    @property
    def G(self) -> np.ndarray:
        """[G_x; G_v] (7)."""
        return np.concatenate([self.G_x, self.G_v])


def assemble_combined_model(A_t: np.ndarray, B_t: np.ndarray, G: np.ndarray) -> CombinedModel:
    """A CombinedModel from the 7x7 A_t, B_t and the 7-vector G."""
    return CombinedModel(A_t=np.asarray(A_t), B_tx=np.asarray(B_t)[:, :6], B_tv=np.asarray(B_t)[:, 6:7],
                         G_x=np.asarray(G)[:6], G_v=np.asarray(G)[6:7])


# --------------------------------------------------------------------------------------------------------
# Helpers evaluating the above with the nominal plant of a TaskNullSpaceProjector
# --------------------------------------------------------------------------------------------------------

def christoffel_matrix(projector, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    """C(q, qdot) (7x7) of the projector's nominal plant (14 CalcBiasTerm evaluations)."""
    return christoffel_from_bias(lambda W: projector.bias_terms(q, W), qdot)


def jacobian_and_null_basis_derivatives(projector, q: np.ndarray, qdot: np.ndarray,
                                        h: float = DEFAULT_FD_STEP) -> tuple[np.ndarray, np.ndarray]:
    """(Jdot 6x7, Zdot 7) along qdot by central differences (2 evaluations of J and M)."""
    q = np.asarray(q, dtype=float)
    qdot = np.asarray(qdot, dtype=float)
    Jp, Mp = projector.jacobian_and_mass(q + h * qdot)
    Jm, Mm = projector.jacobian_and_mass(q - h * qdot)
    scaling = projector.null_scaling
    Zdot = (null_basis(Jp, Mp, scaling) - null_basis(Jm, Mm, scaling)) / (2.0 * h)
    return (Jp - Jm) / (2.0 * h), Zdot


def combined_model(projector, q: np.ndarray, qdot: np.ndarray, decomposition: Decomposition | None = None,
                   *, h: float = DEFAULT_FD_STEP) -> CombinedModel:
    """A_t, B_tx, B_tv, G_x, G_v of (paper 13) at (q, qdot) with the projector's nominal plant (closed forms).

    ``decomposition``: the projector's Decomposition at the same (q, qdot) (e.g. its ``kinematics``
    output) to avoid recomputing it. Cost: 14 bias evaluations + 2 x (J, M) + small 7x7 algebra.
    """
    q = np.asarray(q, dtype=float)
    qdot = np.asarray(qdot, dtype=float)
    if decomposition is None:
        d = projector.compute(q, qdot)
    else:
        d = decomposition
        if not (np.array_equal(d.q, q) and np.array_equal(d.qdot, qdot)):
            raise ValueError("combined_model: the decomposition was computed at another state")
    C = christoffel_matrix(projector, q, qdot)
    Jdot, Zdot = jacobian_and_null_basis_derivatives(projector, q, qdot, h)
    mu_x, mu_xv, mu_vx, mu_v = coupling_closed_form(d.Lambda_x, d.J, d.J_bar, Jdot, d.M, d.M_inv, C, d.Z, Zdot)
    G_x, G_v = task_gravity(d.J_bar, d.Z, d.gravity)
    return CombinedModel(
        A_t=total_inertia(d.Lambda_x, d.Lambda_v),
        B_tx=np.vstack([mu_x, mu_vx]),
        B_tv=np.concatenate([mu_xv, [mu_v]])[:, None],
        G_x=G_x,
        G_v=np.array([G_v]))


def extended_inverse(d: Decomposition) -> np.ndarray:
    """T = J_E^-1 = [Jbar  Z^T] (7x7) of a Decomposition."""
    return np.column_stack([d.J_bar, d.Z])


def generic_combined_model(projector, q: np.ndarray, qdot: np.ndarray,
                           h: float = DEFAULT_FD_STEP) -> CombinedModel:
    """The generic forms A_t = T^T M T, B_t = T^T (C T + M Tdot), G = T^T g with Tdot = d/dt J_E^-1 by a
    central difference of the projector's full decomposition (for tests; slower than ``combined_model``)."""
    q = np.asarray(q, dtype=float)
    qdot = np.asarray(qdot, dtype=float)
    d = projector.compute(q, qdot)
    T = extended_inverse(d)
    T_dot = directional_derivative(lambda x: extended_inverse(projector.compute(x, qdot)), q, qdot, h)
    C = christoffel_matrix(projector, q, qdot)
    return assemble_combined_model(inertia_generic(T, d.M), coupling_generic(T, T_dot, d.M, C), T.T @ d.gravity)


def joint_damping(plant, context=None) -> np.ndarray:
    """The diagonal of the joint viscous damping D (N m s/rad) of a plant, per velocity: the joints' default
    damping, or the values held in ``context`` (a plant context) when given."""
    D = np.zeros(plant.num_velocities())
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        nv = joint.num_velocities()
        if nv > 0:
            values = joint.GetDampingVector(context) if context is not None else joint.default_damping_vector()
            D[joint.velocity_start():joint.velocity_start() + nv] = values
    return D
