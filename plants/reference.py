"""The engine-free reference dynamics of a plant, computed by Pinocchio.

Every quantity is in the plant's joint order (``plant.joints``): q (n,) in rad (m for prismatic joints),
q' (n,) in rad/s, torques (n,) in N m. Joint damping from the URDF is part of these dynamics
(tau_damping = -damping * q'), exactly as the harness applies it on every engine.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plants.urdf_limits import unlimited_as_inf


class ReferenceDynamics:
    """M(q), C(q, q'), g(q) and friends for one plant, from Pinocchio (``pin``).

    One instance owns one ``pinocchio.Data`` scratch object: not thread-safe, cheap to make per process.
    """

    def __init__(self, reference_urdf: Path, joints: tuple[str, ...], damping: np.ndarray, gravity=(0.0, 0.0, -9.81)):
        import pinocchio as pin

        self._pin = pin
        self.model = pin.buildModelFromUrdf(str(reference_urdf))
        self.model.gravity.linear = np.asarray(gravity, dtype=float)
        self.data = self.model.createData()
        if self.model.nq != self.model.nv:
            raise ValueError(f"{reference_urdf}: reference model has nq != nv; continuous joints must be revolute here")
        index = []
        for name in joints:
            if not self.model.existJointName(name):
                raise ValueError(f"{reference_urdf}: joint {name!r} is not in the Pinocchio model")
            index.append(self.model.joints[self.model.getJointId(name)].idx_v)
        self.n = len(joints)
        if self.n != self.model.nv:
            raise ValueError(f"{reference_urdf}: plant has {self.n} joints, Pinocchio model has {self.model.nv} dofs")
        #: plant order -> Pinocchio order
        self._index = np.array(index)
        self._identity = bool(np.all(self._index == np.arange(self.n)))
        self.damping = np.asarray(damping, dtype=float)
        self._has_damping = bool(np.any(self.damping))
        self._frame_ids: dict[str, int] = {}

    @property
    def position_limits(self) -> np.ndarray:
        """(n, 2) joint position limits (lower, upper) Pinocchio read from the reference URDF, plant order, rad
        (or m); the normalisation's +-1e6 placeholders (``plants.urdf_limits.UNLIMITED_POSITION``) as -inf / +inf,
        so this equals ``Plant.position_limits``."""
        bounds = np.column_stack([self.model.lowerPositionLimit, self.model.upperPositionLimit])
        return unlimited_as_inf(bounds[self._index])

    # -- ordering helpers
    def _to_pin(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if self._identity:
            return x
        out = np.empty(self.n)
        out[self._index] = x
        return out

    def _from_pin(self, x: np.ndarray) -> np.ndarray:
        return x if self._identity else x[self._index]

    def _mat_from_pin(self, m: np.ndarray) -> np.ndarray:
        return m if self._identity else m[np.ix_(self._index, self._index)]

    # -- joint-space dynamics
    def mass_matrix(self, q) -> np.ndarray:
        """M(q), (n, n) in kg m^2, symmetric (Pinocchio's ``crba`` fills the upper triangle)."""
        m = self._pin.crba(self.model, self.data, self._to_pin(q))
        m = np.triu(m) + np.triu(m, 1).T
        return self._mat_from_pin(m)

    def bias(self, q, qd) -> np.ndarray:
        """C(q, q') q' + g(q), (n,) in N m, without joint damping (``rnea`` with zero acceleration)."""
        return self._from_pin(
            self._pin.rnea(self.model, self.data, self._to_pin(q), self._to_pin(qd), np.zeros(self.n)).copy()
        )

    def gravity(self, q) -> np.ndarray:
        """g(q), (n,) in N m: the torque that holds the plant still at q."""
        return self._from_pin(self._pin.computeGeneralizedGravity(self.model, self.data, self._to_pin(q)).copy())

    def coriolis(self, q, qd) -> np.ndarray:
        """C(q, q'), (n, n) in N m s/rad, the Christoffel-consistent matrix (M' - 2C skew-symmetric)."""
        c = self._pin.computeCoriolisMatrix(self.model, self.data, self._to_pin(q), self._to_pin(qd)).copy()
        return self._mat_from_pin(c)

    def damping_torque(self, qd) -> np.ndarray:
        """-damping * q', (n,) in N m."""
        return -self.damping * np.asarray(qd, dtype=float)

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """q'' = M^-1 (tau - damping q' - C q' - g), (n,) in rad/s^2 (``aba``)."""
        tau = np.asarray(tau, dtype=float)
        if self._has_damping:
            tau = tau + self.damping_torque(qd)
        return self._from_pin(
            self._pin.aba(self.model, self.data, self._to_pin(q), self._to_pin(qd), self._to_pin(tau)).copy()
        )

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """tau = M q'' + C q' + g + damping q', (n,) in N m (``rnea``)."""
        tau = self._from_pin(
            self._pin.rnea(self.model, self.data, self._to_pin(q), self._to_pin(qd), self._to_pin(qdd)).copy()
        )
        return tau - self.damping_torque(qd) if self._has_damping else tau

    def inverse_dynamics_batch(self, q, qd, qdd) -> np.ndarray:
        """:meth:`inverse_dynamics` of B states at once: q, qd, qdd (B, n) -> tau (B, n) in N m.

        Row i equals ``inverse_dynamics(q[i], qd[i], qdd[i])`` bit for bit: Pinocchio's ``rneaInParallel`` (one
        thread: the same RNEA per column, without a Python call per case) where Pinocchio has it, else a loop."""
        q, qd, qdd = (np.asarray(x, dtype=float) for x in (q, qd, qdd))
        pin = self._pin
        if hasattr(pin, "rneaInParallel"):
            if getattr(self, "_pool", None) is None:
                self._pool = pin.ModelPool(self.model, 1)  # its own model copy and data, for one thread
            columns = [x if self._identity else x[:, np.argsort(self._index)] for x in (q, qd, qdd)]
            tau_pin = np.empty((self.n, len(q)), order="F")
            pin.rneaInParallel(1, self._pool, *(np.asfortranarray(x.T) for x in columns), tau_pin)
            tau = tau_pin.T if self._identity else tau_pin.T[:, self._index]
            tau = np.ascontiguousarray(tau)
        else:  # pragma: no cover - a Pinocchio built without its parallel algorithms
            tau = np.array(
                [
                    self._from_pin(
                        self._pin.rnea(self.model, self.data, self._to_pin(a), self._to_pin(b), self._to_pin(c)).copy()
                    )
                    for a, b, c in zip(q, qd, qdd)
                ]
            )
        return tau - self.damping_torque(qd) if self._has_damping else tau

    def step_euler(self, q, qd, tau, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """One semi-implicit Euler step, the rule all three engines use: q'+ = q' + dt q'', q+ = q + dt q'+."""
        qdd = self.forward_dynamics(q, qd, tau)
        qd_next = np.asarray(qd) + dt * qdd
        return np.asarray(q) + dt * qd_next, qd_next

    def energy(self, q, qd) -> tuple[float, float]:
        """(kinetic, potential) energy in J; potential is zero at the height of the world origin."""
        pin = self._pin
        qp, vp = self._to_pin(q), self._to_pin(qd)
        kinetic = pin.computeKineticEnergy(self.model, self.data, qp, vp)
        potential = pin.computePotentialEnergy(self.model, self.data, qp)
        return float(kinetic), float(potential)

    # -- kinematics
    def frame_id(self, frame: str) -> int:
        """The Pinocchio frame of a URDF link (a BODY frame; a joint of the same name does not shadow it)."""
        if frame not in self._frame_ids:
            body = self._pin.FrameType.BODY
            if self.model.existFrame(frame, body):
                self._frame_ids[frame] = self.model.getFrameId(frame, body)
            elif self.model.existFrame(frame):
                self._frame_ids[frame] = self.model.getFrameId(frame)
            else:
                known = sorted({f.name for f in self.model.frames})
                raise KeyError(f"unknown frame {frame!r}; known frames: {', '.join(known)}")
        return self._frame_ids[frame]

    def frame_placement(self, frame: str, q) -> np.ndarray:
        """World pose of a frame (a URDF link name), (4, 4), translations in m."""
        pin = self._pin
        fid = self.frame_id(frame)
        pin.framesForwardKinematics(self.model, self.data, self._to_pin(q))
        return self.data.oMf[fid].homogeneous.copy()

    def point_position(self, frame: str, q, point=(0.0, 0.0, 0.0)) -> np.ndarray:
        """World position (3,) in m of ``point`` (3,), given in the frame's coordinates."""
        pose = self.frame_placement(frame, q)
        return pose[:3, :3] @ np.asarray(point, dtype=float) + pose[:3, 3]

    def point_jacobian(self, frame: str, q, point=(0.0, 0.0, 0.0)) -> np.ndarray:
        """d(point_position)/dq, (3, n) in m/rad, world axes."""
        pin = self._pin
        fid = self.frame_id(frame)
        qp = self._to_pin(q)
        pin.computeJointJacobians(self.model, self.data, qp)
        pin.updateFramePlacements(self.model, self.data)
        # eigenpy hands a 6 x 1 matrix back as a (6,) vector: keep the (6, nv) shape for 1-dof plants
        jac = np.asarray(
            pin.getFrameJacobian(self.model, self.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        ).reshape(6, self.n)
        rot = self.data.oMf[fid].rotation
        offset = rot @ np.asarray(point, dtype=float)
        lin = jac[:3] - _skew(offset) @ jac[3:]
        return lin if self._identity else lin[:, self._index]

    def point_acceleration_drift(self, frame: str, q, qd, point=(0.0, 0.0, 0.0)) -> np.ndarray:
        """J'(q, q') q' of a point, (3,) in m/s^2: its world acceleration when q'' = 0 (psi of eq. 31)."""
        pin = self._pin
        fid = self.frame_id(frame)
        qp, vp = self._to_pin(q), self._to_pin(qd)
        pin.forwardKinematics(self.model, self.data, qp, vp, np.zeros(self.n))
        pin.updateFramePlacements(self.model, self.data)
        frame_obj = self.model.frames[fid]
        placement = frame_obj.placement * pin.SE3(np.eye(3), np.asarray(point, dtype=float))
        joint = frame_obj.parentJoint
        # classical acceleration of the point, in world-aligned axes
        v = placement.actInv(self.data.v[joint])
        a = placement.actInv(self.data.a[joint])
        classical = a.linear + np.cross(v.angular, v.linear)
        rot = (self.data.oMi[joint] * placement).rotation
        return rot @ classical


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
