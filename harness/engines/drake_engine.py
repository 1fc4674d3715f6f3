"""Drake backend (``pydrake``, ``MultibodyPlant``). With ``harness.engines.drake_plant`` (its URDF loader,
``load_plant``, which neutralises the traps below that live in the model) and ``harness.engines.drake_contact``
(contact with a plant's environment), the only modules that import ``pydrake``.

Two modes, chosen by ``EngineSettings.integrator``:

``"euler"`` (the default): the *discrete* plant, ``MultibodyPlant(time_step=dt)`` with the SAP solver. One
    physics step is ``context.SetDiscreteState(plant.EvalUniquePeriodicDiscreteUpdate(context))``, which is
    semi-implicit (symplectic) Euler, the rule every engine uses. Constraints (``PinPoint`` through
    ``AddBallConstraint``, ``CoupleJoints`` through ``AddCouplerConstraint``) exist only in this mode.
``"rk3"``, ``"implicit_euler"``: the *continuous* plant, ``MultibodyPlant(time_step=0)``, integrated by Drake's
    own ``Simulator`` with its error-controlled ``runge_kutta3`` or ``implicit_euler`` integrator: each
    physics step of dt is one ``Simulator.AdvanceTo`` (the torque, and the damping torque the harness adds,
    held over it), the integrator's largest step is dt and its target accuracy the option ``drake_accuracy``
    (``drake_error_control = false``: fixed steps of dt).

Traps handled here (each measured, see docs/engines.md):
- URDF joint damping is applied by Drake (a context parameter): set to 0, the harness applies damping.
- The discrete plant enforces joint position limits (the continuous one does not): set to +-inf, or, for a plant
  with ``limits == "keep"``, to ``plant.position_limits`` on the discrete SAP plant (the continuous plant and
  TAMSI are refused for such a plant: see :data:`SAP_LIMIT` and :data:`DISCRETE_APPROXIMATIONS`).
- A root link not named ``world`` gets a floating joint at ``Finalize``: welded to the world.
- ``<mimic>`` becomes a coupler constraint: removed (a plant's couplings are ``plants.CoupleJoints``).
- No SceneGraph is attached to a contact-free plant: no geometry, no contact (with one, ``.stl`` meshes raise on
  load). A plant with an environment gets one, with point contact (or hydroelastic: option
  ``drake_contact_model``) on the discrete SAP plant only (:mod:`harness.engines.drake_contact`; TAMSI and the
  continuous modes are refused).
- ``FixValue`` on an input port replaces its value and frees the previous one (a kept reference dangles and
  segfaults): the torque port is fixed once, and updated through ``GetMutableData()`` (which also invalidates
  Drake's caches; writing into a kept array would not).
- The discrete plant's output ports are sampled by default, which makes its step an unrestricted update:
  ``EvalUniquePeriodicDiscreteUpdate`` then refuses and ``CalcForcedDiscreteVariableUpdate`` silently leaves
  the state unchanged. ``SetUseSampledOutputPorts(False)`` makes the step a periodic discrete update.
- ``AddBallConstraint`` with the world body as body B segfaults in the discrete update (1.51.1): the anchor
  rides on a body welded to the world instead.
- SAP fixes the ball and coupler constraints' regularisation (near-rigid beta 0.1, relaxation time dt):
  ``set_sap_near_rigid_threshold`` acts on contact only, so the time step is the one knob that acts.
- A continuous plant with constraints cannot compute: constraints need the discrete plant.
"""

from __future__ import annotations

import time
from importlib.metadata import version as _distribution_version
from typing import Any, ClassVar

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig

from harness.engines import drake_contact
from harness.engines.base import (
    CAP_AUDIT,
    CAP_CONTACT,
    CAP_COUPLE_JOINTS,
    CAP_INTEGRATORS,
    CAP_JOINT_LIMITS,
    CAP_PIN_POINT,
    BatchStepper,
    EngineBase,
    EngineError,
    EngineOption,
    EngineSettings,
    UnsupportedFeatureError,
    number,
)
from harness.engines.drake_batch import DrakeBatchStepper, step_error
from harness.engines.drake_plant import (  # noqa: F401  (DEFAULT_*, DRAKE_DEFAULTS: re-exported for the tests)
    DEFAULT_DAMPING,
    DEFAULT_FLOATING_ROOT,
    DEFAULT_LIMITS,
    DEFAULT_MIMIC,
    DEFAULT_SAMPLED_PORTS,
    DISCRETE_APPROXIMATIONS,
    DRAKE_DEFAULTS,
    SAP_LIMIT,
    Forest,
    load_forest,
    load_plant,
)

#: simxval integrator name -> Drake integration scheme of the continuous plant (SimulatorConfig)
CONTINUOUS_SCHEMES = {"rk3": "runge_kutta3", "implicit_euler": "implicit_euler"}
#: The error-controlled integrators' smallest step, as a fraction of dt. Drake's default (none) lets a diverging
#: run crawl: pendulum3 under 1e9 N m took 228 s for its first 1 ms step with rk3 (implicit Euler: over 300 s);
#: at 1e-6 dt Drake raises after 5169 rk3 steps (0.8 s). Normal runs stay far above it: rk3 at accuracy 1e-10
#: averages dt / 25 on pendulum3.
MIN_STEP_FRACTION = 1e-6

#: SAP's near-rigid parameter of ball, coupler and weld constraints, hard-coded in Drake (kBeta in
#: multibody/contact_solvers/sap/sap_{ball,coupler}_constraint.cc); their relaxation time is the time step
SAP_CONSTRAINT_BETA = 0.1
#: the body that carries the pins' world anchors when the root link is Drake's world body
_ANCHOR_BODY = "simxval_world_anchor"
_TORQUE_PORT = "torques through the applied generalized force input port (no actuators, so no effort clamp)"


def _boolean(value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError("must be true or false")
    return bool(value)


def _contact_model(value: Any) -> str:
    if value not in drake_contact.CONTACT_MODELS:
        raise ValueError(f"must be one of {', '.join(map(repr, drake_contact.CONTACT_MODELS))}")
    return str(value)


def _approximation(value: Any) -> str:
    if value not in DISCRETE_APPROXIMATIONS:
        raise ValueError(f"must be one of {', '.join(map(repr, DISCRETE_APPROXIMATIONS))}")
    return str(value)


def _forest(engines) -> "Forest":
    """The batch's cases as the models of one plant, set up as each engine's own (``DrakeBatchStepper``)."""
    first = engines[0]
    return load_forest(
        first.plant.prepared.engine_path,
        len(engines),
        first.plant.joints,
        time_step=first.settings.dt,
        gravity=first.settings.gravity,
        root=first.plant.prepared.root,
        approximation=first.option_values["drake_discrete_approximation"],
    )


class DrakeEngine(EngineBase):
    """A plant in Drake: the discrete SAP ``MultibodyPlant`` (``"euler"``) or the continuous one integrated by
    Drake's ``Simulator`` (``"rk3"``, ``"implicit_euler"``)."""

    name: ClassVar[str] = "drake"
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {CAP_AUDIT, CAP_INTEGRATORS, CAP_PIN_POINT, CAP_COUPLE_JOINTS, CAP_JOINT_LIMITS, CAP_CONTACT}
    )
    integrators: ClassVar[tuple[str, ...]] = ("euler", *CONTINUOUS_SCHEMES)
    # No constraint option: SAP models the ball and coupler constraints as near-rigid with a regularisation fixed
    # inside Drake (beta = 0.1, relaxation time = the time step; sap_ball_constraint.cc, sap_coupler_constraint.cc).
    # MultibodyPlant.set_sap_near_rigid_threshold acts on contact only: measured bit-identical constrained runs
    # for 1, 0.1, 0.01 and 0 (tests/constraints/test_constraint_drake.py). The time step is the knob that acts.
    options = {
        "drake_accuracy": EngineOption(
            1e-4,
            number(0.0, 1.0, low_open=True),
            "target accuracy of the error-controlled integrator (Drake default 1e-4); rk3 and implicit_euler only",
        ),
        "drake_error_control": EngineOption(
            True,
            _boolean,
            "error control of the continuous integrators (false: fixed steps of dt); rk3 and implicit_euler only",
        ),
        "drake_discrete_approximation": EngineOption(
            "sap",
            _approximation,
            "the discrete plant's contact approximation, 'sap' or 'tamsi' (refused with kept joint limits and "
            "with constraints); euler only",
        ),
        "drake_contact_model": EngineOption(
            "point",
            _contact_model,
            "contact with the environment: 'point' (SAP point contact) or 'hydroelastic' (compliant robot shapes, "
            "rigid environment, with point fallback); plants with an environment only",
        ),
        "drake_hydroelastic_modulus": EngineOption(
            drake_contact.HYDROELASTIC_MODULUS,
            number(0.0, low_open=True, high_open=True),
            "Pa: the hydroelastic modulus of the robot's compliant shapes; drake_contact_model 'hydroelastic' only",
        ),
        "drake_hydroelastic_resolution_hint": EngineOption(
            drake_contact.HYDROELASTIC_RESOLUTION_HINT,
            number(0.0, low_open=True, high_open=True),
            "m: the resolution hint of the hydroelastic meshes (edge length); drake_contact_model 'hydroelastic' only",
        ),
    }

    def __init__(self, plant, settings: EngineSettings | None = None):
        super().__init__(plant, settings)
        s = self.settings
        self.discrete = s.integrator == "euler"
        self._kept_limits = self._position_limits_to_keep()
        self._scene = self._contact_scene()
        self.mbp, neutralised, self.parser_messages = load_plant(
            plant.prepared.engine_path,
            time_step=s.dt if self.discrete else 0.0,
            gravity=s.gravity,
            root=plant.prepared.root,
            position_limits=self._kept_limits,
            approximation=self.option_values["drake_discrete_approximation"],
            scene_graph=None if self._scene is None else self._scene.scene_graph,
        )
        self.neutralised += neutralised
        #: what drake_contact set for the plant's environment (None: contact-free)
        self._contact_record = (
            None if self._scene is None else self._scene.configure(self.mbp, plant.environment, s.contact_preset)
        )
        if self._contact_record is not None:
            self.neutralised += drake_contact.neutralised_lines(self._contact_record)
        if self._kept_limits:
            self.neutralised.append(
                "joint limits enforced by SAP as near-rigid limit constraints: stiffness "
                f"{SAP_LIMIT['stiffness']:g}, dissipation time scale dt = {s.dt} s, beta {SAP_LIMIT['near_rigid_beta']}"
                f", window {SAP_LIMIT['window_factor']:g} |v| dt, all fixed by Drake (contact preset "
                f"{s.contact_preset!r} changes nothing)"
            )
        mbp = self.mbp
        self._constraint_record: list[dict[str, Any]] = []
        self._translate_constraints()  # constraints must exist before Finalize
        mbp.Finalize()
        if mbp.num_positions() != self.n or mbp.num_velocities() != self.n:
            raise EngineError(
                f"Drake model of {plant.name!r} has nq = {mbp.num_positions()}, "
                f"nv = {mbp.num_velocities()}; expected {self.n}"
            )
        q_index, v_index = [], []
        for joint_name in plant.joints:
            if not mbp.HasJointNamed(joint_name) or mbp.GetJointByName(joint_name).num_velocities() != 1:
                raise EngineError(f"Drake model of {plant.name!r} has no one-dof joint {joint_name!r}")
            joint = mbp.GetJointByName(joint_name)
            q_index.append(joint.position_start())
            v_index.append(joint.velocity_start())
        self._q_index, self._v_index = np.array(q_index), np.array(v_index)
        in_order = np.arange(self.n)
        self._identity = bool(np.all(self._q_index == in_order) and np.all(self._v_index == in_order))
        #: whether a batch may step this case as one model of a plant holding every case's (DrakeBatchStepper)
        self._shares_a_plant = bool(
            self.discrete
            and self._identity
            and self._scene is None
            and not self._kept_limits
            and not plant.constraints
            and self.option_values["drake_discrete_approximation"] == "sap"
        )
        self._root_context = None  # the diagram's context of a plant in contact (its plant context is self.context)
        if self._scene is None:
            self.context = mbp.CreateDefaultContext()
        else:
            self._root_context, self.context = self._scene.build(mbp)
        for joint in (mbp.get_joint(i) for i in mbp.GetJointIndices()):
            if joint.num_velocities() and np.any(joint.GetDampingVector(self.context)):
                raise EngineError(
                    f"Drake joint {joint.name()!r} has damping {joint.GetDampingVector(self.context)}; expected 0"
                )
        # fixed once: FixValue again would free this value (see the module docstring)
        self._applied = mbp.get_applied_generalized_force_input_port().FixValue(self.context, np.zeros(self.n))
        self._applied_data = self._applied.GetMutableData  # each call invalidates what depends on the torque
        self._scratch: Any = None  # audit contexts, made on first use
        self._twin: tuple[MultibodyPlant, Any, Any] | None = None
        self._steps = 0
        self.simulator: Simulator | None = None
        if self.discrete:
            self._update, self._set_discrete_state = mbp.EvalUniquePeriodicDiscreteUpdate, self.context.SetDiscreteState
            self.neutralised.append(_TORQUE_PORT)
        else:
            self._configure_simulator()

    def _contact_scene(self) -> "drake_contact.ContactScene | None":
        """A ContactScene (a SceneGraph in a DiagramBuilder) for a plant with an environment, None for a contact-free
        one; UnsupportedFeatureError where this mode has no contact."""
        environment = getattr(self.plant, "environment", None)
        if environment is None or environment.empty:
            return None
        drake_contact.check_supported(
            self.plant.name, self.settings.integrator, self.option_values["drake_discrete_approximation"]
        )
        options = self.option_values
        return drake_contact.ContactScene(
            options["drake_contact_model"],
            options["drake_hydroelastic_modulus"],
            options["drake_hydroelastic_resolution_hint"],
        )

    def _position_limits_to_keep(self) -> dict[str, tuple[float, float]]:
        """{joint: (lower, upper)} of a plant with ``limits == "keep"`` (joints with a finite bound only; {} for
        any other plant); UnsupportedFeatureError where this mode would not enforce them."""
        plant = self.plant
        if getattr(plant, "limits", "remove") != "keep":
            return {}
        if not self.discrete:
            raise UnsupportedFeatureError(
                f"engine 'drake' enforces joint position limits only on its discrete SAP plant (integrator 'euler'), "
                f"not with integrator {self.settings.integrator!r} (plant {plant.name!r} keeps its limits)"
            )
        if self.option_values["drake_discrete_approximation"] == "tamsi":
            raise UnsupportedFeatureError(
                f"engine 'drake': TAMSI does not hold joint position limits (a pendulum went 0.70 rad past its limit "
                f"at 1 ms and never settled); plant {plant.name!r} keeps its limits: use drake_discrete_approximation "
                "'sap'"
            )
        limits = np.asarray(plant.position_limits, dtype=float).reshape(self.n, 2)
        return {
            name: (float(lower), float(upper))
            for name, (lower, upper) in zip(plant.joints, limits)
            if np.isfinite(lower) or np.isfinite(upper)
        }

    # -- the continuous plant's simulator
    def _configure_simulator(self) -> None:
        dt = self.settings.dt
        accuracy, error_control = self.option_values["drake_accuracy"], self.option_values["drake_error_control"]
        self._simulator_config = SimulatorConfig(
            integration_scheme=CONTINUOUS_SCHEMES[self.settings.integrator],
            max_step_size=dt,
            accuracy=accuracy,
            use_error_control=error_control,
            publish_every_time_step=False,
        )
        self.simulator = Simulator(self.mbp, self.context)
        self._new_integrator()
        control = f"error-controlled, accuracy {accuracy:g} (Drake default 1e-4)" if error_control else "fixed steps"
        self.neutralised += [
            f"continuous plant integrated by Drake's Simulator, {CONTINUOUS_SCHEMES[self.settings.integrator]}, "
            f"{control}, largest step dt = {dt} s (Drake default 0.1 s); one AdvanceTo per physics step",
            _TORQUE_PORT,
            "set_state restarts the simulator at t = 0 with a new integrator, so a re-run repeats bit for bit",
            f"smallest integrator step {MIN_STEP_FRACTION:g} dt, below which it raises (Drake default: none, so a "
            "diverging run crawls for minutes)",
        ]

    def _new_integrator(self) -> None:
        """A fresh integrator from the config (ApplySimulatorConfig replaces it, so its own settings follow) and
        the simulator initialised."""
        ApplySimulatorConfig(self._simulator_config, self.simulator)
        integrator = self.simulator.get_mutable_integrator()
        integrator.set_requested_minimum_step_size(MIN_STEP_FRACTION * self.settings.dt)
        integrator.set_throw_on_minimum_step_size_violation(True)
        self.simulator.Initialize()

    # -- constraints (discrete SAP plant only)
    def _discrete_plant_required(self, constraint) -> None:
        if not self.discrete:
            raise UnsupportedFeatureError(
                f"engine 'drake' enforces constraints only on its discrete SAP plant (integrator 'euler'), not with "
                f"integrator {self.settings.integrator!r} ({constraint!r})"
            )
        if self.option_values["drake_discrete_approximation"] != "sap":
            raise UnsupportedFeatureError(
                f"engine 'drake' enforces constraints only with SAP (drake_discrete_approximation 'sap'), not "
                f"{self.option_values['drake_discrete_approximation']!r} ({constraint!r})"
            )

    def _add_pin_point(self, constraint) -> None:
        self._discrete_plant_required(constraint)
        host, pose = self.plant.prepared.frame_in_engine[constraint.link]
        if host == self.plant.prepared.root:
            raise UnsupportedFeatureError(
                f"engine 'drake' cannot pin a point of the welded root link {host!r} ({constraint!r})"
            )
        point = pose[:3, :3] @ np.asarray(constraint.point_in_link, dtype=float) + pose[:3, 3]  # in the body frame
        anchor = np.asarray(constraint.anchor_in_world, dtype=float)
        # Drake 1.51.1 segfaults in the discrete update when body_B is the world body itself: the point is pinned
        # to a body welded to the world at the identity instead (the root; for a root named 'world', which is
        # Drake's world body, a massless anchor body), in whose frame the world anchor has the same coordinates
        body = self.mbp.GetBodyByName(host)
        fixed = self._world_fixed_body(body.model_instance())
        constraint_id = self.mbp.AddBallConstraint(body, point, fixed, anchor)
        self._constraint_record.append(
            {
                **constraint.describe(),
                "drake": f"AddBallConstraint(body, p_AP, {fixed.name()!r} (welded to the world "
                "at the identity), p_BQ = anchor)",
                "body": host,
                "p_AP": point.tolist(),
                "p_BQ": anchor.tolist(),
                "id": int(constraint_id.get_value()),
            }
        )

    def _world_fixed_body(self, model_instance):
        """A body welded to the world at the identity, other than the world body (see _add_pin_point)."""
        root = self.plant.prepared.root
        if root != "world":
            return self.mbp.GetBodyByName(root)
        if not self.mbp.HasBodyNamed(_ANCHOR_BODY):
            anchor = self.mbp.AddRigidBody(_ANCHOR_BODY, model_instance, SpatialInertia.Zero())
            self.mbp.WeldFrames(self.mbp.world_frame(), anchor.body_frame())
            self.neutralised.append(f"a massless body {_ANCHOR_BODY!r} welded to the world carries the pins' anchors")
        return self.mbp.GetBodyByName(_ANCHOR_BODY)

    def _add_couple_joints(self, constraint) -> None:
        self._discrete_plant_required(constraint)
        # Drake: q0 = gear_ratio q1 + offset with joint0 = joint_b, joint1 = joint_a
        joint_b, joint_a = self.mbp.GetJointByName(constraint.joint_b), self.mbp.GetJointByName(constraint.joint_a)
        ratio, offset = float(constraint.ratio), float(constraint.offset)
        constraint_id = self.mbp.AddCouplerConstraint(joint_b, joint_a, ratio, offset)
        self._constraint_record.append(
            {
                **constraint.describe(),
                "drake": "AddCouplerConstraint(joint0 = joint_b, joint1 = joint_a, gear_ratio = "
                "ratio, offset) (q0 = gear_ratio q1 + offset)",
                "id": int(constraint_id.get_value()),
            }
        )

    def _translate_constraints(self) -> None:
        super()._translate_constraints()
        if self._constraint_record:
            self.neutralised += [
                f"constraints solved by SAP as near-rigid: beta {SAP_CONSTRAINT_BETA} and relaxation time dt = "
                f"{self.settings.dt} s, both fixed by Drake (not settable)",
                *(f"constraint {c['type']}: {c['drake']}" for c in self._constraint_record),
            ]

    # -- state and stepping (the hooks of EngineBase)
    def _write_state(self, q, qd) -> None:
        if self._identity:
            x = np.concatenate((q, qd))
        else:
            x = np.empty(2 * self.n)
            x[self._q_index], x[self.n + self._v_index] = q, qd
        if self.discrete:
            self.mbp.SetPositionsAndVelocities(self.context, x)
            return
        self.context.SetTime(0.0)
        self.mbp.SetPositionsAndVelocities(self.context, x)
        self._steps = 0
        self._new_integrator()  # Initialize alone keeps the old one's step size (a re-run then differs by ~5e-8 rad)

    def _read_state(self) -> tuple[np.ndarray, np.ndarray]:
        x = self.mbp.GetPositionsAndVelocities(self.context)  # a fresh array
        n = self.n
        if self._identity:
            return x[:n], x[n:]
        return x[self._q_index], x[n + self._v_index]

    def _apply_torque(self, tau: np.ndarray) -> None:
        self._applied_data().get_mutable_value().SetFromVector(tau if self._identity else self._full(tau))

    def _full(self, tau: np.ndarray) -> np.ndarray:
        out = np.empty(self.n)
        out[self._v_index] = tau
        return out

    def _physics_step(self) -> None:
        try:
            if self.discrete:
                if self._scene is not None:  # the contact results of this step: the port is live, not sampled
                    self._step_contacts = drake_contact.contact_report(self.mbp, self.context)
                self._set_discrete_state(self._update(self.context))
            else:
                self._steps += 1
                self.simulator.AdvanceTo(self._steps * self.settings.dt)
        except RuntimeError as exc:  # e.g. the integrator's step size fell below its minimum
            raise step_error(exc, self.context) from None

    contact_report = drake_contact.engine_contact_report  # the last step's contacts, or None

    @classmethod
    def batch_stepper(cls, engines, threads: int = 1) -> BatchStepper:
        # in contact, the hooks: _physics_step takes the contact record before each step
        if engines and engines[0]._scene is not None:
            return BatchStepper(engines, threads)
        return DrakeBatchStepper(engines, threads, forest=_forest)

    def _hold_torque(self, tau: np.ndarray, n_steps: int) -> None:
        # the input port keeps its value: set once for the whole undamped interval
        self._apply_torque(tau)
        physics_step = self._physics_step
        for _ in range(n_steps):
            physics_step()

    # -- audit: the engine's own model (scratch contexts: the simulation's context is never touched)
    def _audit_context(self, q, qd):
        if self._scratch is None:
            self._scratch = self.mbp.CreateDefaultContext()
        self._set(self.mbp, self._scratch, q, qd)
        return self._scratch

    def _set(self, mbp, context, q, qd) -> None:
        x = np.empty(2 * self.n)
        x[self._q_index] = self._vector(q, self.n, "q")
        x[self.n + self._v_index] = self._vector(qd, self.n, "qd")
        mbp.SetPositionsAndVelocities(context, x)

    def _pick(self, x) -> np.ndarray:
        return np.asarray(x, dtype=float)[self._v_index].copy()

    def mass_matrix(self, q) -> np.ndarray:
        m = self.mbp.CalcMassMatrix(self._audit_context(q, np.zeros(self.n)))
        return np.asarray(m)[np.ix_(self._v_index, self._v_index)].copy()

    def bias(self, q, qd) -> np.ndarray:
        context = self._audit_context(q, qd)
        # CalcBiasTerm is C(q, v) v; gravity is a generalized force on the right-hand side: g(q) = -tau_g(q)
        return self._pick(self.mbp.CalcBiasTerm(context) - self.mbp.CalcGravityGeneralizedForces(context))

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """q'' from Drake's time derivatives of the continuous plant (the discrete plant has none: a continuous
        twin, loaded and neutralised alike without constraints, answers for it)."""
        mbp, context, applied = self._continuous_twin()
        self._set(mbp, context, q, qd)
        applied.GetMutableData().get_mutable_value().SetFromVector(self._full(self._vector(tau, self.n, "tau")))
        derivatives = mbp.EvalTimeDerivatives(context)
        return self._pick(derivatives.get_generalized_velocity().CopyToVector())

    def _continuous_twin(self):
        if self._twin is None:
            if not self.discrete and not self._constraint_record:
                mbp = self.mbp
            else:
                prepared = self.plant.prepared
                mbp, _, _ = load_plant(
                    prepared.engine_path, time_step=0.0, gravity=self.settings.gravity, root=prepared.root
                )
                mbp.Finalize()
            context = mbp.CreateDefaultContext()
            applied = mbp.get_applied_generalized_force_input_port().FixValue(context, np.zeros(self.n))
            self._twin = (mbp, context, applied)
        return self._twin

    def raw_loop(self, steps: int) -> float:
        tau = np.zeros(self.n)
        data, context, mbp = self._applied_data, self.context, self.mbp
        if self.discrete:
            update, set_state = self._update, self._set_discrete_state
            start = time.perf_counter()
            for _ in range(steps):
                data().get_mutable_value().SetFromVector(tau)
                set_state(update(context))
                mbp.GetPositionsAndVelocities(context)
            return time.perf_counter() - start
        advance, dt, k = self.simulator.AdvanceTo, self.settings.dt, self._steps
        start = time.perf_counter()
        for i in range(1, steps + 1):
            data().get_mutable_value().SetFromVector(tau)
            advance((k + i) * dt)
            mbp.GetPositionsAndVelocities(context)
        self._steps = k + steps
        return time.perf_counter() - start

    # -- records
    @classmethod
    def version(cls) -> str:
        return _distribution_version("drake")

    def settings_record(self) -> dict[str, Any]:
        record = super().settings_record()
        native: dict[str, Any] = {
            "mode": "discrete" if self.discrete else "continuous",
            "time_step": float(self.mbp.time_step()),
            "gravity": np.asarray(self.mbp.gravity_field().gravity_vector()).tolist(),
        }
        if self.discrete:
            native.update(
                discrete_contact_approximation=self.mbp.get_discrete_contact_approximation().name,
                use_sampled_output_ports=bool(self.mbp.has_sampled_output_ports()),
            )
        else:
            c = self._simulator_config
            native["simulator"] = {
                "integration_scheme": c.integration_scheme,
                "max_step_size": c.max_step_size,
                "accuracy": c.accuracy,
                "use_error_control": c.use_error_control,
            }
        if self.parser_messages:
            native["parser_messages"] = list(self.parser_messages)
        record["native"] = native
        if self._contact_record is not None:
            record["contact"] = dict(self._contact_record)
        if self._kept_limits:
            record["joint_limits"] = {
                "preset": self.settings.contact_preset,
                "position_limits": {name: list(bounds) for name, bounds in self._kept_limits.items()},
                "solver": "SAP",
                **SAP_LIMIT,
                "note": "every value fixed by Drake (SapDriver::AddLimitConstraints); the presets do not differ",
            }
        if self._constraint_record:
            record["constraints"] = {
                "constraints": list(self._constraint_record),
                "solver": {
                    "solver": "SAP",
                    "discrete_contact_approximation": self.mbp.get_discrete_contact_approximation().name,
                    "near_rigid_beta": SAP_CONSTRAINT_BETA,
                    "relaxation_time": float(self.mbp.time_step()),
                    "plant_sap_near_rigid_threshold": float(self.mbp.get_sap_near_rigid_threshold()),
                    "note": "beta and the relaxation time are fixed by Drake; the plant's near-rigid threshold acts on "
                    "contact only",
                },
            }
        return record

    def close(self) -> None:
        self.simulator = self.context = self._scratch = self._twin = None
        self._root_context = self._scene = None
        self._applied = self._applied_data = None
