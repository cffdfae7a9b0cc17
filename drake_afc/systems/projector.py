"""TaskNullSpaceProjector: the task (6-D) + null-space (1-D) decomposition of the arm as a LeafSystem."""

from __future__ import annotations

import logging

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import FrameIndex, JacobianWrtVariable
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from drake_afc.math.decomposition import (
    Decomposition,
    ModelTerms,
    decompose,
    permute_drake_jacobian,
    singularity_damping_torque,
)
from drake_afc.math.finite import all_finite
from drake_afc.math.task_state import TASK_POSE_SIZE, pack_task_pose
from drake_afc.systems.serial_chain import serial_chain_of

_log = logging.getLogger(__name__)


class JacobianAndMass:
    """J and M of ``plant`` at any q, for the point of the frame ``frame_name`` at its origin, in W: what the
    projector's out-of-cache evaluations and the null-space rates' finite differences share. Compiled
    (drake_afc.math.compiled_chain) where the plant is a serial chain of revolute joints (:attr:`chain`), else
    from a scratch context of its own (only its positions are set)."""

    def __init__(self, plant, frame_name: str):
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._frame = plant.GetFrameByName(frame_name)
        self._world = plant.world_frame()
        self._zero3 = np.zeros(3)
        self.chain = serial_chain_of(plant, frame_name, self._context)
        if self.chain is not None:
            from drake_afc.math import compiled_law  # (its kernels compile under their file locks)

            self._chain_kernel = compiled_law.chain_jacobian_and_mass
            self._dynamics_kernel = compiled_law.chain_bias_and_gravity

    def __call__(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(J 6x7 in Drake's row order [w; v], M 7x7) at q, both in Fortran order (as pydrake returns them)."""
        if self.chain is not None:
            return self.with_pose(q)[:2]
        plant, context = self._plant, self._context
        plant.SetPositions(context, q)
        return (plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, self._frame, self._zero3,
                                                  self._world, self._world),
                plant.CalcMassMatrix(context))

    def with_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(J, M, X_WE as a 3x4 [R | p], m) at q."""
        chain = self.chain
        if chain is not None:
            n = chain.size
            J, M, X_WE = np.empty((6, n), order="F"), np.empty((n, n), order="F"), np.empty((3, 4), order="F")
            self._chain_kernel(np.ascontiguousarray(q, dtype=float), chain.frames, chain.axes, chain.tool,
                               chain.inertias, chain.reflected, J, M, X_WE)
            return J, M, X_WE
        J, M = self(q)
        return J, M, self._plant.CalcRelativeTransform(self._context, self._world, self._frame).GetAsMatrix34()

    def bias_and_gravity(self, q: np.ndarray, qdot: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(C(q, qdot) qdot, g(q)) (N m) from the compiled chain; None where the plant is not a chain."""
        chain = self.chain
        if chain is None:
            return None
        bias, gravity = np.empty(chain.size), np.empty(chain.size)
        self._dynamics_kernel(np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(qdot, dtype=float),
                              chain.frames, chain.axes, chain.tool, chain.inertias, chain.gravity, bias, gravity)
        return bias, gravity


class _ModelTermsAt:
    """The projector's model terms at one state (a Decomposition's ``model_terms``), each computed when first read:
    ``Jdot_qdot`` by itself, ``bias`` and ``gravity`` together (the speed barrier reads only those two). On the
    projector's own context while it still holds that state (its kinematics computed already), else on a context of
    their own. A copy of a context's cache value shares the projector (a System is not copied)."""

    __slots__ = ("_projector", "_q", "_qdot", "_evaluation", "_Jdot_qdot", "_dynamics")

    def __init__(self, projector, q: np.ndarray, qdot: np.ndarray, evaluation: int):
        self._projector, self._q, self._qdot, self._evaluation = projector, q, qdot, evaluation
        self._Jdot_qdot = self._dynamics = None

    @property
    def Jdot_qdot(self) -> np.ndarray:  # noqa: N802 -- the method's symbol
        if self._Jdot_qdot is None:
            self._Jdot_qdot = self._projector.jdot_qdot_at(self._q, self._qdot, self._evaluation)
        return self._Jdot_qdot

    @property
    def bias(self) -> np.ndarray:
        if self._dynamics is None:
            self._dynamics = self._projector.dynamics_terms_at(self._q, self._qdot, self._evaluation)
        return self._dynamics[0]

    @property
    def gravity(self) -> np.ndarray:
        if self._dynamics is None:
            self._dynamics = self._projector.dynamics_terms_at(self._q, self._qdot, self._evaluation)
        return self._dynamics[1]

    def __deepcopy__(self, memo):
        return _ModelTermsAt(self._projector, self._q.copy(), self._qdot.copy(), -1)


class TaskNullSpaceProjector(LeafSystem):
    """Maps the joint state to task/null-space quantities and task/null forces back to joint torques.

    .. pydrake_system::

        name: TaskNullSpaceProjector
        input_ports:
        - estimated_state
        - task_force
        output_ports:
        - task_pose
        - task_velocity
        - null_velocity
        - kinematics
        - manipulability
        - singularity_damping
        - generalized_force

    Built on the controllers' *nominal* plant (never the simulated one) and a named frame E.

    * ``estimated_state`` (14): [q (rad); qdot (rad/s)].
    * ``task_force`` (7): [F_x (force N, moment N m, world frame, at E); F_n].
    * ``task_pose`` (7): [p_WE (m); quaternion wxyz of R_WE].  ``task_velocity`` (6): J qdot = [v; w].
    * ``null_velocity`` (1): v = Zbar qdot.  ``kinematics``: a Decomposition (abstract) with J, Jbar,
      Lambda_x, Z, Zbar, Lambda_v, M, g, C qdot, Jdot qdot and the manipulability, for the controllers.
    * ``manipulability`` (1): |z| = sqrt(det J J^T).  ``singularity_damping`` (1): lambda^2 > 0 while the
      inverse is damped (below ``singular_threshold``; see drake_afc.math.decomposition).
    * ``generalized_force`` (7): tau = J^T F_x + Zbar^T F_n (N m), plus, only while the inverse is damped,
      -``residual_damping`` M (I - Jbar J - Z^T Zbar) qdot: the joint motion no controller term reaches
      near a singularity is braked (drake_afc.math.decomposition.singularity_damping_torque).

    One cache entry computes the plant-context update and the decomposition once per state; every output
    reads it. ``backend="compiled"`` (default) computes the decomposition's matrices with one numba kernel
    (drake_afc.math.compiled_law.decomposition_values; benchmarks/bench_projector.py times both), ``"numpy"`` with
    drake_afc.math.decomposition.decompose, the reference; both use the same formulas (tests/test_compiled_law.py).
    """

    def __init__(self, nominal_plant, frame_name: str = "tool_tip", null_scaling: str = "mass",
                 singular_threshold: float = 1e-3, max_damping: float = 1e-4, residual_damping: float = 20.0,
                 backend: str = "compiled"):
        super().__init__()
        if backend not in ("compiled", "numpy"):
            raise ValueError(f"backend must be 'compiled' or 'numpy', got {backend!r}")
        if null_scaling not in ("mass", "unit"):
            raise ValueError(f"null_scaling must be 'mass' or 'unit', got {null_scaling!r}")
        # "compiled": decompose's matrices from one numba kernel (drake_afc.math.compiled_law.decomposition_values);
        # "numpy": drake_afc.math.decomposition.decompose, the reference.
        self._kernels = None
        if backend == "compiled":
            from drake_afc.math import compiled_law

            compiled_law.ensure_compiled()
            self._kernels = compiled_law
        self._backend = backend
        if nominal_plant.num_positions() != 7 or nominal_plant.num_velocities() != 7:
            raise ValueError("the projector expects a 7-DOF nominal plant")
        self._plant = nominal_plant
        # One scratch context reused for every evaluation: creating one per call costs ~60-110 us.
        self._plant_context = nominal_plant.CreateDefaultContext()
        self._terms_context = nominal_plant.CreateDefaultContext()  # model_terms_at's
        self._evaluations = 0  # compute_at's calls (which state the projector's context holds)
        if not nominal_plant.HasFrameNamed(frame_name):
            frames = sorted({nominal_plant.get_frame(FrameIndex(i)).name() for i in range(nominal_plant.num_frames())})
            raise ValueError(f"the nominal plant has no frame named {frame_name!r} (its frames: {', '.join(frames)})")
        self._frame = nominal_plant.GetFrameByName(frame_name)
        self._jacobian_and_mass = JacobianAndMass(nominal_plant, frame_name)
        self._frame_name = frame_name
        self._world = nominal_plant.world_frame()
        self._origin = np.zeros(3)  # the point of E at its frame's origin
        self._options = dict(null_scaling=null_scaling, singular_threshold=singular_threshold,
                             max_damping=max_damping)
        self._unit_scaling, self._threshold, self._max_damping = null_scaling == "unit", singular_threshold, max_damping
        self._was_damped = False
        if not (np.isfinite(residual_damping) and residual_damping >= 0.0):
            raise ValueError(f"residual_damping must be >= 0 1/s, got {residual_damping}")
        self._residual_damping = float(residual_damping)

        self._state_port = self.DeclareVectorInputPort("estimated_state", 14)
        self._task_force_port = self.DeclareVectorInputPort("task_force", 7)
        state_ticket = {self._state_port.ticket()}
        self._cache = self.DeclareCacheEntry(
            "decomposition",
            ValueProducer(allocate=AbstractValue.Make(None).Clone, calc=self._calc_decomposition),
            prerequisites_of_calc=state_ticket)
        cache_ticket = {self._cache.ticket()}
        self.DeclareVectorOutputPort("task_pose", BasicVector(TASK_POSE_SIZE), self._calc_task_pose,
                                     prerequisites_of_calc=cache_ticket)
        self.DeclareVectorOutputPort("task_velocity", BasicVector(6), self._calc_task_velocity,
                                     prerequisites_of_calc=cache_ticket)
        self.DeclareVectorOutputPort("null_velocity", BasicVector(1), self._calc_null_velocity,
                                     prerequisites_of_calc=cache_ticket)
        self.DeclareAbstractOutputPort("kinematics", lambda: AbstractValue.Make(None), self._calc_kinematics,
                                       prerequisites_of_calc=cache_ticket)
        self.DeclareVectorOutputPort("manipulability", BasicVector(1), self._calc_manipulability,
                                     prerequisites_of_calc=cache_ticket)
        self.DeclareVectorOutputPort("singularity_damping", BasicVector(1), self._calc_damping,
                                     prerequisites_of_calc=cache_ticket)
        self.DeclareVectorOutputPort("generalized_force", BasicVector(7), self._calc_generalized_force,
                                     prerequisites_of_calc=cache_ticket | {self._task_force_port.ticket()})

    @property
    def backend(self) -> str:
        """"compiled" or "numpy": how the decomposition's matrices are computed (the same formulas)."""
        return self._backend

    @property
    def nominal_plant(self):
        return self._plant

    @property
    def frame_name(self) -> str:
        """The name of the task frame E in the nominal plant."""
        return self._frame_name

    @property
    def singular_threshold(self) -> float:
        return self._options["singular_threshold"]

    @property
    def max_damping(self) -> float:
        return self._options["max_damping"]

    @property
    def null_scaling(self) -> str:
        """"mass" (Lambda_v = 1) or "unit" (|Z| = 1): the scaling of Z this projector uses."""
        return self._options["null_scaling"]

    def jacobian_and_mass(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(J, M) of the nominal plant at an arbitrary q: J 6x7 with rows [v; w] (tool point E in W), M 7x7.

        For finite differences outside the cache entry (drake_afc.math.task_space_dynamics)."""
        J_drake, M = self._jacobian_and_mass(q)
        return permute_drake_jacobian(J_drake), M

    def bias_terms(self, q: np.ndarray, velocities: np.ndarray) -> np.ndarray:
        """C(q, w) w of the nominal plant for each row w of ``velocities`` (k x 7), at one q: k x 7."""
        velocities = np.atleast_2d(velocities)
        out = np.empty(velocities.shape)
        if self._jacobian_and_mass.chain is not None:
            for k, w in enumerate(velocities):
                out[k] = self._jacobian_and_mass.bias_and_gravity(q, w)[0]
            return out
        plant, ctx = self._plant, self._plant_context
        plant.SetPositions(ctx, q)
        self._evaluations += 1  # the context no longer holds the last compute_at's state
        for k, w in enumerate(velocities):
            plant.SetVelocities(ctx, w)
            out[k] = plant.CalcBiasTerm(ctx)
        return out

    def compute(self, q: np.ndarray, qdot: np.ndarray) -> Decomposition:
        """The decomposition at (q, qdot), outside a diagram (tests, pre-passes)."""
        return self.compute_at(np.concatenate([q, qdot]))

    def compute_at(self, x: np.ndarray) -> Decomposition:
        """The decomposition at the state x = [q; qdot] (14; rad, rad/s); ValueError if it is not finite.

        Its model terms (Jdot qdot, C qdot, g: what only model-based controllers read) are computed when first
        read (:meth:`model_terms_at`)."""
        if not all_finite(np.asarray(x)):
            raise ValueError(f"TaskNullSpaceProjector: non-finite estimated_state {x}")
        q, qdot = np.array(x[:7], dtype=float), np.array(x[7:], dtype=float)
        if self._jacobian_and_mass.chain is not None:  # compiled; the model terms from a context when first read
            J_drake, M, pose = self._jacobian_and_mass.with_pose(q)
            terms = _ModelTermsAt(self, q, qdot, -1)
        else:
            plant, ctx = self._plant, self._plant_context
            plant.SetPositionsAndVelocities(ctx, x)
            self._evaluations += 1  # the state the projector's context holds (model_terms_at)
            pose = plant.CalcRelativeTransform(ctx, self._world, self._frame).GetAsMatrix34()
            J_drake = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, self._frame, self._origin,
                                                        self._world, self._world)
            M = plant.CalcMassMatrix(ctx)
            terms = _ModelTermsAt(self, q, qdot, self._evaluations)
        position = pose[:, 3]
        position.flags.writeable = False  # the kernels' argument type (read-only, as RigidTransform.translation())
        if self._kernels is not None:
            d = self._compiled_decomposition(q, qdot, position, pose[:, :3], J_drake, M, terms)
            if d is not None:
                return d
        return decompose(q, qdot, position, pose[:, :3], permute_drake_jacobian(J_drake), M, terms, **self._options)

    def model_terms_at(self, q: np.ndarray, qdot: np.ndarray, evaluation: int = -1) -> ModelTerms:
        """Jdot qdot, C(q, qdot) qdot and g(q) of the nominal plant at (q, qdot). ``evaluation``: the count of
        :meth:`compute_at` calls when (q, qdot) was set on the projector's context; while it is the latest, that
        context (its kinematics computed) answers, else a context of the terms' own."""
        bias, gravity = self.dynamics_terms_at(q, qdot, evaluation)
        return ModelTerms(Jdot_qdot=self.jdot_qdot_at(q, qdot, evaluation), bias=bias, gravity=gravity)

    def jdot_qdot_at(self, q: np.ndarray, qdot: np.ndarray, evaluation: int = -1) -> np.ndarray:
        """Jdot qdot (6, task rows [v; w]) of :meth:`model_terms_at`."""
        plant, ctx = self._plant, self._context_at(q, qdot, evaluation)
        A = plant.CalcBiasSpatialAcceleration(ctx, JacobianWrtVariable.kV, self._frame, self._origin,
                                              self._world, self._world)
        return np.concatenate([A.translational(), A.rotational()])

    def dynamics_terms_at(self, q: np.ndarray, qdot: np.ndarray,
                          evaluation: int = -1) -> tuple[np.ndarray, np.ndarray]:
        """(C(q, qdot) qdot, g(q)) (N m) of :meth:`model_terms_at` (the compiled chain's where the plant is one)."""
        compiled = self._jacobian_and_mass.bias_and_gravity(q, qdot)
        if compiled is not None:
            return compiled
        plant, ctx = self._plant, self._context_at(q, qdot, evaluation)
        return plant.CalcBiasTerm(ctx), -plant.CalcGravityGeneralizedForces(ctx)  # Drake returns -g(q)

    def _context_at(self, q: np.ndarray, qdot: np.ndarray, evaluation: int):
        """A context of the nominal plant holding (q, qdot): the projector's while ``evaluation`` is its latest
        state, else the terms' own (set here)."""
        if evaluation == self._evaluations:
            return self._plant_context
        self._plant.SetPositions(self._terms_context, q)
        self._plant.SetVelocities(self._terms_context, qdot)
        return self._terms_context

    def _compiled_decomposition(self, q, qdot, position, rotation, J_drake, M, terms) -> Decomposition | None:
        """decompose() through the kernel; None at |z| < 1e-12 or a matrix that is not positive definite (then
        decompose gives the SVD null vector, or raises)."""
        k = self._kernels
        J, M_inv, Lambda_x, J_bar = np.empty((6, 7)), np.empty((7, 7)), np.empty((6, 6)), np.empty((7, 6))
        z, Z, Z_bar = np.empty(7), np.empty(7), np.empty(7)
        w, damping, lambda_v, status = k.decomposition_values(J_drake, M, self._unit_scaling, self._threshold,
                                                              self._max_damping, J, M_inv, Lambda_x, J_bar, z, Z,
                                                              Z_bar)
        if status != k.DECOMPOSITION_OK:
            return None
        return Decomposition.assemble(
            q=q, qdot=qdot, position=position, rotation=rotation, J=J, M=M, M_inv=M_inv, Lambda_x=Lambda_x,
            J_bar=J_bar, z=z, Z=Z, Z_bar=Z_bar, Lambda_v=lambda_v, task_velocity=J @ qdot,
            null_velocity=float(Z_bar @ qdot), manipulability=w, damping=damping, model_terms=terms)

    def _calc_decomposition(self, context, value):
        result = self.compute_at(self._state_port.Eval(context))
        if result.is_damped != self._was_damped:
            self._was_damped = result.is_damped
            _log.debug("projector: %s damped inverse at t=%.3f s (manipulability %.3g)",
                      "entering" if result.is_damped else "leaving", context.get_time(), result.manipulability)
        value.set_value(result)

    def _decomposition(self, context) -> Decomposition:
        return self._cache.Eval(context)

    def _calc_task_pose(self, context, output):
        d = self._decomposition(context)
        output.SetFromVector(pack_task_pose(d.position, d.rotation))

    def _calc_task_velocity(self, context, output):
        output.SetFromVector(self._decomposition(context).task_velocity)

    def _calc_null_velocity(self, context, output):
        output.SetAtIndex(0, self._decomposition(context).null_velocity)

    def _calc_kinematics(self, context, output):
        output.set_value(self._decomposition(context))

    def _calc_manipulability(self, context, output):
        output.SetAtIndex(0, self._decomposition(context).manipulability)

    def _calc_damping(self, context, output):
        output.SetAtIndex(0, self._decomposition(context).damping)

    def generalized_force(self, d: Decomposition, task_force: np.ndarray, t: float) -> np.ndarray:
        """tau (N m) of the ``generalized_force`` output for the Decomposition ``d`` and ``task_force`` at time t
        (s); ValueError for a non-finite task force."""
        if not all_finite(np.asarray(task_force)):
            raise ValueError(f"TaskNullSpaceProjector: non-finite task_force {task_force} at t={t}")
        tau = d.torque(task_force)
        if d.is_damped:
            tau = tau + singularity_damping_torque(d, self._residual_damping)
        return tau

    def _calc_generalized_force(self, context, output):
        output.SetFromVector(self.generalized_force(self._decomposition(context), self._task_force_port.Eval(context),
                                                    context.get_time()))
