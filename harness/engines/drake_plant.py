"""Drake's ``MultibodyPlant`` loaded from a URDF with Drake's hidden defaults neutralised (:func:`load_plant`), for
the Drake engine (``harness.engines.drake_engine``) and the tests that measure each default; with the joint-limit
facts of Drake's discrete solvers (:data:`SAP_LIMIT`, :data:`DISCRETE_APPROXIMATIONS`). With ``drake_engine`` and
``drake_contact``, the only modules that import ``pydrake``.
"""

from __future__ import annotations

import logging
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Collection, Mapping

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import DiscreteContactApproximation, MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from harness.engines.base import EngineError

#: Drake's defaults that ``load_plant`` neutralises, by name (``restore`` puts them back, for the tests that
#: measure what each one does)
DEFAULT_DAMPING = "damping"  # URDF <dynamics damping> applied by Drake
DEFAULT_LIMITS = "limits"  # URDF position limits, enforced by the discrete plant
DEFAULT_FLOATING_ROOT = "floating_root"  # a root link not named 'world' floats
DEFAULT_MIMIC = "mimic"  # <mimic> parsed into a coupler constraint
DEFAULT_SAMPLED_PORTS = "sampled_ports"  # a discrete plant samples its output ports (an unrestricted update)
DRAKE_DEFAULTS = (DEFAULT_DAMPING, DEFAULT_LIMITS, DEFAULT_FLOATING_ROOT, DEFAULT_MIMIC, DEFAULT_SAMPLED_PORTS)
#: SAP's joint-limit constraint, fixed inside Drake 1.51 (SapDriver::AddLimitConstraints, sap_driver.cc): stiffness
#: (N m/rad or N/m), dissipation time scale (in time steps), near-rigid beta, and the window (in steps of |v| dt
#: around q) inside which a limit is added to the step's problem. None of them is settable, so the contact presets
#: "rigid" and "default" are the same here: SAP's near-rigid regime. Measured on the one-link pendulum driven by
#: 5 N m from rest into a 0.5 rad limit (impact 3.38 rad/s): it eases on one step BEFORE the free crossing (the
#: window sees the limit coming), peak penetration 4.0e-9 rad at 1 ms and 2.5e-10 at 0.25 ms (as dt^2), no
#: rebound, resting offset 4.0e-9 rad at 1 ms.
SAP_LIMIT = {"stiffness": 1e12, "dissipation_time_scale_steps": 1.0, "near_rigid_beta": 0.1, "window_factor": 2.0}
#: option ``drake_discrete_approximation`` -> Drake's DiscreteContactApproximation of the discrete plant. TAMSI
#: models a joint limit as an explicit penalty spring: it let that pendulum 0.70 rad past its limit at 1 ms
#: (0.059 at 0.1 ms) and never settled, so it is refused for a plant that keeps its limits; it has no constraints.
DISCRETE_APPROXIMATIONS = {"sap": DiscreteContactApproximation.kSap, "tamsi": DiscreteContactApproximation.kTamsi}


@contextmanager
def collect_drake_log(messages: list[str]):
    """Collect what Drake logs (through Python's ``drake`` logger) instead of printing it."""
    logger = logging.getLogger("drake")

    class _Collect(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            messages.append(record.getMessage())

    handler, propagate = _Collect(), logger.propagate
    logger.addHandler(handler)
    logger.propagate = False
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.propagate = propagate


def load_plant(
    path,
    *,
    time_step: float,
    gravity,
    root: str,
    restore: Collection[str] = (),
    position_limits: Mapping[str, tuple[float, float]] | None = None,
    approximation: str = "sap",
    scene_graph=None,
    copies: int = 1,
) -> tuple[MultibodyPlant, list[str], list[str]]:
    """An unfinalised ``MultibodyPlant`` of the URDF at ``path`` with Drake's hidden defaults neutralised.

    Args:
        time_step: 0 for the continuous plant, else the discrete plant's period in s (SAP solver, live output
            ports).
        gravity: (3,) m/s^2 in the world frame.
        root: the root link, welded to the world (a link named ``world`` is Drake's world body already).
        restore: names from :data:`DRAKE_DEFAULTS` to leave as Drake sets them (for tests only).
        position_limits: {joint: (lower, upper)} in rad (or m) set after every joint's limits are made +-inf
            (None: none); only the discrete plant enforces them.
        approximation: a key of :data:`DISCRETE_APPROXIMATIONS`, the discrete plant's contact approximation.
        scene_graph: None (contact-free: no SceneGraph, no geometry registered), or the SceneGraph the plant
            registers with before parsing, so that the parser registers the URDF's collision shapes
            (``harness.engines.drake_contact``).
        copies: model instances of the URDF in the plant (:func:`load_forest`), each set up alike.

    Returns ``(plant, neutralised, messages)``: what was changed from Drake's defaults, one line each, and what
    Drake logged while parsing.
    """
    unknown = set(restore) - set(DRAKE_DEFAULTS)
    if unknown:
        raise ValueError(f"restore: unknown Drake default(s) {sorted(unknown)}; known: {', '.join(DRAKE_DEFAULTS)}")
    plant = MultibodyPlant(time_step=float(time_step))
    messages: list[str] = []
    if scene_graph is None:
        neutralised = ["no SceneGraph: no geometry registered, no contact (with one, .stl meshes raise on load)"]
    else:
        plant.RegisterAsSourceForSceneGraph(scene_graph)
        neutralised = []
    parser = Parser(plant)
    if copies > 1:
        parser.SetAutoRenaming(True)  # the copies' models, bodies and joints: name, name_1, name_2...
    try:
        with collect_drake_log(messages):
            models = [model for _ in range(copies) for model in parser.AddModels(str(path))]
    except RuntimeError as exc:
        raise EngineError(f"Drake could not load {path}: {exc}") from None
    if time_step > 0:
        neutralised += _discrete_settings(plant, time_step, approximation, restore, contact=scene_graph is not None)
    plant.mutable_gravity_field().set_gravity_vector(np.asarray(gravity, dtype=float))
    neutralised.append(f"gravity {list(map(float, gravity))} m/s^2 (Drake default [0, 0, -9.81])")
    if DEFAULT_MIMIC not in restore:
        parsed = list(plant.GetConstraintIds())
        for constraint_id in parsed:
            plant.RemoveConstraint(constraint_id)
        neutralised.append(
            f"constraints the parser made from <mimic> removed ({len(parsed)}; couplings are plants.CoupleJoints)"
        )
    joints = [plant.get_joint(index) for model in models for index in plant.GetJointIndices(model)]
    neutralised += _joint_settings(plant, joints, restore, position_limits or {})
    if root == "world":
        neutralised.append("root link 'world' is Drake's world body (its <inertial> is ignored: welded, no effect)")
    elif DEFAULT_FLOATING_ROOT not in restore:
        for model in models:
            plant.WeldFrames(plant.world_frame(), plant.GetBodyByName(root, model).body_frame())
        neutralised.append(f"root link {root!r} welded to the world (Drake default: a floating joint at Finalize)")
    return plant, neutralised, messages


def _discrete_settings(
    plant: MultibodyPlant, time_step: float, approximation: str, restore: Collection[str], contact: bool = False
) -> list[str]:
    """Set the discrete plant's contact approximation and live output ports; what was set, one line each."""
    plant.set_discrete_contact_approximation(DISCRETE_APPROXIMATIONS[approximation])
    neutralised = [
        f"discrete plant, time step {time_step} s (MultibodyPlantConfig default 0.001 s), one step = "
        "SetDiscreteState(EvalUniquePeriodicDiscreteUpdate): semi-implicit Euler",
        "discrete contact approximation kSap (Drake default kLagged: the same SAP solver, which differs only for "
        + (
            "contact: SAP's linear point-contact model, not kLagged's Hunt-Crossley)"
            if contact
            else "contact, of which there is none)"
        )
        if approximation == "sap"
        else f"discrete contact approximation {DISCRETE_APPROXIMATIONS[approximation].name} (option "
        "drake_discrete_approximation; Drake default kLagged)",
    ]
    if DEFAULT_SAMPLED_PORTS not in restore:
        plant.SetUseSampledOutputPorts(False)
        neutralised.append(
            "output ports live, not sampled (SetUseSampledOutputPorts(False); sampled ports make "
            "the step an unrestricted update: EvalUniquePeriodicDiscreteUpdate refuses it and "
            "CalcForcedDiscreteVariableUpdate silently does nothing)"
        )
    return neutralised


def _joint_settings(
    plant: MultibodyPlant, joints: list, restore: Collection[str], position_limits: Mapping[str, tuple[float, float]]
) -> list[str]:
    """Zero the joints' damping, make their position limits +-inf and then set ``position_limits`` (rad or m);
    what was set, one line each."""
    neutralised = []
    if DEFAULT_DAMPING not in restore:
        for joint in joints:
            if joint.num_velocities():
                joint.set_default_damping_vector(np.zeros(joint.num_velocities()))
        neutralised.append("joint damping 0 (Drake applies URDF <dynamics damping>; the harness applies the plant's)")
    if DEFAULT_LIMITS not in restore:
        for joint in joints:
            if joint.num_positions():
                unbounded = np.full(joint.num_positions(), np.inf)
                joint.set_position_limits(-unbounded, unbounded)
        neutralised.append("joint position limits +-inf (the discrete plant enforces URDF limits)")
    if position_limits:
        for name, (lower, upper) in position_limits.items():
            plant.GetJointByName(name).set_position_limits(np.array([float(lower)]), np.array([float(upper)]))
        neutralised.append(f"joint position limits kept on {list(position_limits)} (the plant's, in rad or m)")
    return neutralised


@dataclass(frozen=True)
class Forest:
    """Copies of one plant as the model instances of one finalised discrete ``MultibodyPlant``: one discrete update
    steps them all (``harness.engines.drake_batch``)."""

    plant: MultibodyPlant
    context: Any
    #: the FixedInputPortValue of the applied generalized force port, (copies x n,) N m
    applied: Any
    #: (copies, n): copy i's joint positions and velocities in the plant's q and v, in the given joint order
    q_index: np.ndarray
    v_index: np.ndarray


def load_forest(path, copies: int, joints, *, time_step: float, gravity, root: str, approximation: str) -> Forest:
    """``copies`` copies of the URDF at ``path`` in one discrete plant, each set up by :func:`load_plant`'s own calls
    (contact-free, no kept limits), finalised, with a default context whose applied generalized force is fixed.
    ``joints``: the joint names of one copy, in the plant's order."""
    plant, _, _ = load_plant(
        path, time_step=time_step, gravity=gravity, root=root, approximation=approximation, copies=copies
    )
    plant.Finalize()
    models = [ModelInstanceIndex(i) for i in range(2, plant.num_model_instances())]  # 0: world, 1: default
    q_index = np.array([[plant.GetJointByName(name, model).position_start() for name in joints] for model in models])
    v_index = np.array([[plant.GetJointByName(name, model).velocity_start() for name in joints] for model in models])
    context = plant.CreateDefaultContext()
    applied = plant.get_applied_generalized_force_input_port().FixValue(context, np.zeros(plant.num_velocities()))
    return Forest(plant, context, applied, q_index, v_index)
