"""Holonomic constraints phi(q) = 0, written once, engine-neutral, and their Pinocchio model.

Specs (frozen dataclasses) belong to a plant; each engine translates them into its own mechanism.
:class:`ConstraintModel` gives the quantities of the paper's Section V from the reference model:
phi(q), J(q) = dphi/dq (full row rank checked), psi(q, q') (eq. 31), Phi = J^T J, the projectors P_Phi
and P_beta (eq. 52) and the constrained dynamics of eq. 32-38.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol, Sequence

import numpy as np


class Plant(Protocol):
    """What the constraints read of a :class:`plants.Plant` (a structural type: ``plants.spec`` builds on this
    module, so this module does not import it back)."""

    name: str
    joints: tuple[str, ...]
    q0: Any  # (n,) rad or m
    constraints: tuple[Any, ...]

    @property
    def n(self) -> int: ...

    @property
    def prepared(self) -> Any: ...  # plants.urdf.PreparedURDF

    def reference(self) -> Any: ...  # plants.reference.ReferenceDynamics

    def constraint_model(self) -> "ConstraintModel": ...


class ConstraintError(ValueError):
    """A constraint that does not fit its plant, or a configuration that cannot satisfy it."""


class Constraint(Protocol):
    """What every constraint spec offers: a check against its plant and a JSON-friendly description."""

    def check(self, plant: "Plant") -> None: ...

    def describe(self) -> dict[str, Any]: ...


def _vec3(values, what: str) -> tuple[float, float, float]:
    arr = np.asarray(values, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ConstraintError(f"{what} = {values!r}; expected 3 finite numbers (m)")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class PinPoint:
    """Hold ``point_in_link`` (m, in the frame of URDF link ``link``) at ``anchor_in_world`` (m).

    phi(q) = B (p(q) - anchor), where the rows of B span the directions the point can move in: all three
    for a spatial plant, the two in-plane directions for a planar one (found from the Jacobian's range;
    the out-of-plane row would be identically zero and make J rank-deficient).
    """

    link: str
    point_in_link: tuple[float, float, float] = (0.0, 0.0, 0.0)
    anchor_in_world: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "point_in_link", _vec3(self.point_in_link, "PinPoint point_in_link"))
        object.__setattr__(self, "anchor_in_world", _vec3(self.anchor_in_world, "PinPoint anchor_in_world"))

    def check(self, plant: "Plant") -> None:
        if self.link not in plant.prepared.frame_in_engine:
            known = ", ".join(sorted(plant.prepared.frame_in_engine))
            raise ConstraintError(f"PinPoint: plant {plant.name!r} has no link {self.link!r}; links: {known}")

    def describe(self) -> dict[str, Any]:
        return {
            "type": "PinPoint",
            "link": self.link,
            "point_in_link": list(self.point_in_link),
            "anchor_in_world": list(self.anchor_in_world),
        }


@dataclass(frozen=True)
class CoupleJoints:
    """Couple two joints: q_b = ratio * q_a + offset (rad), i.e. phi(q) = q_b - ratio q_a - offset."""

    joint_a: str
    joint_b: str
    ratio: float = 1.0
    offset: float = 0.0

    def check(self, plant: "Plant") -> None:
        for joint in (self.joint_a, self.joint_b):
            if joint not in plant.joints:
                raise ConstraintError(
                    f"CoupleJoints: plant {plant.name!r} has no joint {joint!r}; joints: {', '.join(plant.joints)}"
                )
        if self.joint_a == self.joint_b:
            raise ConstraintError("CoupleJoints: joint_a and joint_b must differ")
        if not (np.isfinite(self.ratio) and np.isfinite(self.offset)) or self.ratio == 0:
            raise ConstraintError(
                f"CoupleJoints: ratio = {self.ratio}, offset = {self.offset}; ratio must be finite and non-zero"
            )

    def describe(self) -> dict[str, Any]:
        return {
            "type": "CoupleJoints",
            "joint_a": self.joint_a,
            "joint_b": self.joint_b,
            "ratio": self.ratio,
            "offset": self.offset,
        }


@dataclass
class ConstraintModel:
    """The constraint model of a plant, from its Pinocchio reference. All in plant joint order.

    Shapes: phi (m,), J (m, n), psi (m,), Phi (n, n). Units: m for PinPoint rows, rad for CoupleJoints rows.
    """

    plant: "Plant"
    rows: int = field(init=False)
    _bases: list = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.ref = self.plant.reference()
        self.n = self.plant.n
        self._bases = []
        self._index = {j: i for i, j in enumerate(self.plant.joints)}
        for constraint in self.plant.constraints:
            if isinstance(constraint, PinPoint):
                self._bases.append(self._motion_basis(constraint))
            elif isinstance(constraint, CoupleJoints):
                self._bases.append(None)
            else:
                raise ConstraintError(f"unknown constraint type {type(constraint).__name__}")
        self.rows = sum(1 if b is None else b.shape[0] for b in self._bases)
        self._prepare_pass()
        q0 = np.array(self.plant.q0)
        rank = np.linalg.matrix_rank(self.jacobian(q0), tol=1e-9)
        if rank < self.rows:
            raise ConstraintError(
                f"plant {self.plant.name!r}: the constraint Jacobian has rank {rank} < {self.rows} rows at q0; "
                "the constraints are redundant or singular there"
            )
        if self.rows >= self.n:
            raise ConstraintError(
                f"plant {self.plant.name!r}: {self.rows} constraint rows leave no degree of freedom ({self.n} joints)"
            )

    def _prepare_pass(self) -> None:
        """What :meth:`evaluate` needs per tick, looked up once: Pinocchio's frame ids, the plant -> Pinocchio
        joint order, each constraint's row slice and the CoupleJoints rows (constant)."""
        import pinocchio as pin

        model = self.ref.model
        #: what every pass calls, looked up once
        world_aligned, one_dof = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED, self.n == 1
        self._pinocchio = (
            model,
            self.ref.data,
            pin.computeJointJacobians,
            pin.getFrameJacobian,
            world_aligned,
            one_dof,
        )
        order = np.array([model.joints[model.getJointId(j)].idx_v for j in self.plant.joints])
        self._pin_order = None if np.array_equal(order, np.arange(self.n)) else order
        self._pins, self._couplings = [], []
        self._constant_jacobian = np.zeros((self.rows, self.n))
        row = 0
        for constraint, basis in zip(self.plant.constraints, self._bases):
            if basis is None:
                a, b = self._index[constraint.joint_a], self._index[constraint.joint_b]
                self._constant_jacobian[row, b] = 1.0
                self._constant_jacobian[row, a] = -constraint.ratio
                self._couplings.append((row, a, b, constraint.ratio, constraint.offset))
                row += 1
            else:
                rows = slice(row, row + basis.shape[0])
                anchor = np.asarray(constraint.anchor_in_world)
                point = np.asarray(constraint.point_in_link, dtype=float)
                origin = not np.any(point)
                self._pins.append((rows, self.ref.frame_id(constraint.link), point, anchor, basis, origin))
                row = rows.stop
        self._last_q: bytes | None = None
        self._last: tuple[np.ndarray, np.ndarray] = (np.empty(0), np.empty((0, self.n)))
        self._last_rows_q: tuple[tuple[int, ...], bytes] | None = None
        self._last_rows: tuple[np.ndarray, np.ndarray] = (np.empty((0, 0)), np.empty((0, 0, self.n)))

    def _motion_basis(self, pin: PinPoint) -> np.ndarray:
        """Orthonormal rows spanning the directions the point can move in (from J at sampled q)."""
        rng = np.random.default_rng(12345)
        stack = [
            self.ref.point_jacobian(pin.link, rng.uniform(-np.pi, np.pi, self.n), pin.point_in_link) for _ in range(8)
        ]
        u, s, _ = np.linalg.svd(np.hstack(stack))
        keep = s > 1e-9 * s[0]
        return u[:, keep].T

    # -- the model
    def evaluate(self, q) -> tuple[np.ndarray, np.ndarray]:
        """phi(q) (m,) and J(q) (m, n) from one Pinocchio pass (:meth:`_write_pass`), read-only and kept for the last
        q (compared bit for bit), so the loop's constraint log and the controller's Jacobian at the same measured q
        cost one pass a tick."""
        q = np.asarray(q, dtype=float)
        key = q.tobytes()
        if key == self._last_q:
            return self._last
        phi = np.empty(self.rows)
        jac = self._constant_jacobian.copy() if self._couplings else np.empty((self.rows, self.n))
        self._write_pass(q, phi, jac)
        phi.flags.writeable = False
        jac.flags.writeable = False
        self._last_q, self._last = key, (phi, jac)
        return phi, jac

    def _write_pass(self, q: np.ndarray, phi: np.ndarray, jac: np.ndarray) -> None:
        """Write phi(q) into ``phi`` (m,) and J(q) into ``jac`` (m, n), whose CoupleJoints rows already hold their
        constant Jacobian. ``computeJointJacobians`` once serves every PinPoint's Jacobian (``getFrameJacobian``) and
        its position (the frame placement ``getFrameJacobian`` updates, ``oMi[parent] * placement`` as
        ``updateFramePlacements`` makes it).

        Bit-identical to the separate ``framesForwardKinematics`` / ``computeJointJacobians`` passes this replaces
        (measured on 20,000 random configurations of fourbar); ``computeFrameJacobian`` is not: it differs by
        3e-17 m/rad, which grew to 3.8e-9 rad over a fourbar run on Drake. The loop calls this every tick for every
        case of a constrained plant: Pinocchio's calls are looked up once (``_prepare_pass``)."""
        for row, a, b, ratio, offset in self._couplings:
            phi[row] = q[b] - ratio * q[a] - offset
        if not self._pins:
            return
        model, data, joint_jacobians, frame_jacobian, world_aligned, one_dof = self._pinocchio
        order = self._pin_order
        q_pin = q
        if order is not None:
            q_pin = np.empty(self.n)
            q_pin[order] = q
        joint_jacobians(model, data, q_pin)
        frame_placements = data.oMf
        for rows, frame, point, anchor, basis, origin in self._pins:
            frame_jac = frame_jacobian(model, data, frame, world_aligned)
            if one_dof:  # eigenpy hands a 6 x 1 matrix back as a (6,) vector: keep the (6, nv) shape
                frame_jac = np.asarray(frame_jac).reshape(6, 1)
            placement = frame_placements[frame]  # getFrameJacobian's own oMi * placement
            if origin:
                # the point is the frame's origin: its offset R @ 0 is +-0, so adding it (to the position) or
                # subtracting its cross product with the angular rows (from the linear rows) leaves every
                # non-zero entry's bits as they are; at most an exact zero's sign could differ, and none did
                # (phi and J bit-identical on 20,000 random fourbar configurations)
                phi[rows] = basis @ (placement.translation - anchor)
                linear = frame_jac[:3]
            else:  # the product of point_position's (4, 4) pose: rotation @ point differs in the last bits
                pose = placement.homogeneous.copy()
                phi[rows] = basis @ (pose[:3, :3] @ point + pose[:3, 3] - anchor)
                offset = placement.rotation @ point  # the point from the frame's origin, world axes (m)
                linear = frame_jac[:3] - _skew(offset) @ frame_jac[3:]
            jac[rows] = basis @ (linear if order is None else linear[:, order])

    def evaluate_rows(self, q) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`evaluate` at each row of q (B, n): phi (B, m) and J (B, m, n), read-only and kept for the last q,
        so a lock-step batch's log and its batched controller share one pass per case a tick. (Pinocchio has no
        batched Jacobian: the pass is per row, written straight into the stacks.)"""
        q = np.asarray(q, dtype=float)
        key = (q.shape, q.tobytes())
        if key == self._last_rows_q:
            return self._last_rows
        phi = np.empty((len(q), self.rows))
        jac = np.empty((len(q), self.rows, self.n))
        if self._couplings:
            jac[:] = self._constant_jacobian
        for position in range(len(q)):
            self._write_pass(q[position], phi[position], jac[position])
        phi.flags.writeable = False
        jac.flags.writeable = False
        self._last_rows_q, self._last_rows = key, (phi, jac)
        return phi, jac

    def violations_rows(self, q, qd) -> tuple[list[float], list[float]]:
        """||phi(q)|| and ||J(q) q'|| at each row of q and qd (B, n), from :meth:`evaluate_rows` (whose pass the
        controller's Jacobian at the same q then reuses); each as :meth:`violation` and :meth:`velocity_violation`
        compute it."""
        phis, jacs = self.evaluate_rows(q)
        violation, velocity = [], []
        for residual, jac, qd_row in zip(phis, jacs, qd):
            moving = jac @ qd_row
            # sqrt(x . x): numpy.linalg.norm's own formula, without its checks
            violation.append(math.sqrt(residual.dot(residual)))
            velocity.append(math.sqrt(moving.dot(moving)))
        return violation, velocity

    def jacobian_rows(self, q, rows: slice | np.ndarray) -> np.ndarray:
        """J at the rows ``rows`` of q (B, n), (len(rows), m, n): from the last :meth:`evaluate_rows` when q is its q
        (the loop's log of the same tick), else :meth:`evaluate_rows` of q for a slice and, for an index array, one
        pass per selected row only."""
        q = np.asarray(q, dtype=float)
        if (q.shape, q.tobytes()) == self._last_rows_q or isinstance(rows, slice):
            return self.evaluate_rows(q)[1][rows]
        return np.array([self.evaluate(q[i])[1] for i in rows]).reshape(len(rows), self.rows, self.n)

    def phi(self, q) -> np.ndarray:
        """Constraint values phi(q), (m,)."""
        return self.evaluate(q)[0].copy()

    def jacobian(self, q) -> np.ndarray:
        """J(q) = dphi/dq, (m, n)."""
        return self.evaluate(q)[1].copy()

    def psi(self, q, qd) -> np.ndarray:
        """psi(q, q') = J'(q, q') q' (eq. 31: psi + J q'' = 0 along constrained motion), (m,)."""
        out = []
        for constraint, basis in zip(self.plant.constraints, self._bases):
            if basis is None:
                out.append([0.0])
            else:
                out.append(basis @ self.ref.point_acceleration_drift(constraint.link, q, qd, constraint.point_in_link))
        return np.concatenate(out)

    def Phi(self, q) -> np.ndarray:
        """Phi = J^T J, (n, n), positive semi-definite (the paper's Section V.C)."""
        jac = self.jacobian(q)
        return jac.T @ jac

    def projector_phi(self, q) -> np.ndarray:
        """P_Phi = J^T (J J^T)^-1 J: orthogonal projector onto Im(J^T), the constraint-force space (n, n)."""
        jac = self.jacobian(q)
        return jac.T @ np.linalg.solve(jac @ jac.T, jac)

    def projector_beta(self, q) -> np.ndarray:
        """P_beta = I - P_Phi: projector onto Ker(J), the directions the plant can move in (eq. 52)."""
        return np.eye(self.n) - self.projector_phi(q)

    def violation(self, q) -> float:
        """||phi(q)|| (m or rad); sqrt(phi . phi) is ``numpy.linalg.norm``'s own formula, without its checks."""
        phi = self.evaluate(q)[0]
        return math.sqrt(phi.dot(phi))

    def velocity_violation(self, q, qd) -> float:
        """||J(q) q'|| (m/s or rad/s)."""
        velocity = self.evaluate(q)[1] @ np.asarray(qd, dtype=float)
        return math.sqrt(velocity.dot(velocity))

    # -- constrained dynamics (eq. 28-38)
    def forward_dynamics(self, q, qd, tau) -> tuple[np.ndarray, np.ndarray]:
        """Constrained q'' (n,) and multipliers lambda (m,) for torque tau (N m), joint damping included.

        Solves M q'' + h = tau + J^T lambda, J q'' = -psi (eq. 28, 31), the same as eq. 32 with
        M_tilde of eq. 33 and psi_tilde of eq. 34.
        """
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        mass = self.ref.mass_matrix(q)
        h = self.ref.bias(q, qd) - self.ref.damping_torque(qd)
        jac = self.jacobian(q)
        m = jac.shape[0]
        kkt = np.block([[mass, -jac.T], [jac, np.zeros((m, m))]])
        rhs = np.concatenate([np.asarray(tau, dtype=float) - h, -self.psi(q, qd)])
        sol = np.linalg.solve(kkt, rhs)
        return sol[: self.n], sol[self.n :]

    def m_tilde(self, q) -> np.ndarray:
        """M_tilde of eq. 33, (n, n): the constrained plant's input matrix beta (eq. 38)."""
        minv = np.linalg.inv(self.ref.mass_matrix(q))
        jac = self.jacobian(q)
        return minv - minv @ jac.T @ np.linalg.solve(jac @ minv @ jac.T, jac @ minv)

    def step_euler(self, q, qd, tau, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """One semi-implicit Euler step of the exact constrained dynamics (no drift correction)."""
        qdd, _ = self.forward_dynamics(q, qd, tau)
        qd_next = np.asarray(qd) + dt * qdd
        return np.asarray(q) + dt * qd_next, qd_next

    def project(self, q, *, tol: float = 1e-12, max_iter: int = 100) -> np.ndarray:
        """The configuration nearest to q (to first order) with phi = 0, by Gauss-Newton minimum-norm
        corrections q <- q - J^+ phi(q). Raises ConstraintError if no such configuration is reachable."""
        q = np.array(q, dtype=float)
        if q.shape != (self.n,) or not np.all(np.isfinite(q)):
            raise ConstraintError(f"project: q = {np.asarray(q).tolist()} must be {self.n} finite numbers")
        start = q.copy()
        for _ in range(max_iter):
            residual = self.phi(q)
            if np.linalg.norm(residual) < tol:
                return q
            q = q - np.linalg.pinv(self.jacobian(q)) @ residual
        raise ConstraintError(
            f"plant {self.plant.name!r}: no configuration near q = {np.round(start, 6).tolist()} satisfies its "
            f"constraints (|phi| = {np.linalg.norm(self.phi(q)):.3g} after {max_iter} Gauss-Newton iterations); the "
            "constraint may be unreachable, or q too far from a feasible configuration"
        )


def _skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix of v (3,): _skew(v) @ w = v x w (``plants.reference``'s own, for bit identity)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def project(plant: "Plant", q: Sequence[float]) -> np.ndarray:
    """``plant.constraint_model().project(q)`` (identity for an unconstrained plant)."""
    if not plant.constraints:
        return np.asarray(q, dtype=float)
    return plant.constraint_model().project(q)
