"""Drake contact with a plant's environment (``Plant.environment``, issue 21): a SceneGraph attached to the discrete
SAP plant, the robot's primitive collision shapes read by Drake's URDF parser, the ground plane and fixed boxes
registered on the world body, point contact, every pair's friction set, and the record of what was set. Used by
:class:`harness.engines.drake_engine.DrakeEngine` for a plant whose environment is not empty; a contact-free plant
never attaches a SceneGraph.

Traps handled here (each measured with drake 1.51.1, 1 ms unless said):
- The contact model defaults to hydroelastic with point-contact fallback (``kHydroelasticWithFallback``): a pair
  whose shapes carry hydroelastic properties (a URDF's ``<drake:compliant_hydroelastic>``, or a SceneGraph whose
  default compliance is not "undefined") is hydroelastic, and the pressing arm's force becomes about
  (0.007, 9.9956) N instead of (0, 10). :data:`CONTACT_MODEL` (point) is set explicitly. Hydroelastic contact is
  the option ``drake_contact_model = "hydroelastic"`` (:data:`CONTACT_MODELS`): the robot's shapes compliant at the
  options' modulus and resolution hint, the ground and boxes rigid, every value recorded; measured on the pressing
  arm (1e7 Pa, 0.01 m, 1 ms): ContactResults' surface force (0.006956, 9.995665) N, 6.96e-3 N off statics, the
  tip 0.89 mm deep.
- A URDF collision shape gets CoulombFriction(1, 1) from the parser, and Drake combines a pair's coefficients as
  2 mu_a mu_b / (mu_a + mu_b): left alone, a box at mu pairs with the tip at 2 mu / (1 + mu) (0.667 for 0.5). Every
  geometry, robot and environment, gets CoulombFriction(mu, mu), so the pair gets mu.
- Only shapes read by the parser slip at the right place: the robot's spheres registered in code with
  ``RegisterCollisionGeometry`` slipped at 1.27-1.35 mu on the pressing arm, the parsed ones (friction replaced) at
  1.039 mu (r = 0.5195 with 1 cm/s slip detection on a 0.5/s ramp), penetration 7.97e-5 m at 10 N. So the engine
  URDF (which keeps the collisions) is parsed, and only the world's ground and boxes are registered in code.
- Stiffness: every geometry gets Drake's default point stiffness :data:`POINT_STIFFNESS` (1e6 N/m, a pair in
  series 5e5 N/m) set explicitly: bit-identical to leaving it unset. Raising it or lowering SAP's near-rigid
  threshold pushed the arm's slip to 1.10-1.35 mu (SAP caps point stiffness at coarse dt: 1e8 N/m gave the
  default's penetration at 1 ms), so the "rigid" preset is this value too (:data:`PRESET_STIFFNESS`).
- A diagram with a HalfSpace logs a warning when built (rigid half spaces are unsupported for deformable contact),
  once per process: collected, not printed, and recorded as the fixed :data:`HALFSPACE_WARNING` (so that the record
  does not depend on what ran before); anything else Drake logs is recorded as logged.
- Self-collision: Drake filters parent-child pairs only; every robot-robot pair is excluded here.
- Restitution: SAP point contact has no coefficient; the ball's rebound is about 0.003 of the impact speed at 1 ms
  (0.001 at 0.25 ms): judged as a band.
Measured on the built-in ``ball_drop`` (1 kg, r = 0.05 m, from 0.5 m): bit-identical to semi-implicit Euler before
contact, onset one step after the free crossing, resting force 9.809884 N (1.2e-5 relative), peak penetration
1.82e-3 / 7.08e-4 m at 1 / 0.25 ms; ``arm2_press``: force error 1.3e-5 N against (0, 10) N.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddRigidHydroelasticProperties,
    Box,
    CollisionFilterDeclaration,
    GeometrySet,
    HalfSpace,
    ProximityProperties,
    Role,
    RoleAssign,
    SceneGraph,
    SceneGraphConfig,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import ContactModel, CoulombFriction, MultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from harness.engines.contact_log import ReportedContact, reduce_contacts
from harness.engines.drake_plant import collect_drake_log
from harness.engines.errors import UnsupportedFeatureError

#: The contact model set on the plant (Drake default kHydroelasticWithFallback; see the module docstring).
CONTACT_MODEL = ContactModel.kPoint
#: The option ``drake_contact_model`` -> the contact model set on the plant. "hydroelastic": every robot shape is
#: compliant hydroelastic (modulus and resolution hint the options ``drake_hydroelastic_modulus`` and
#: ``drake_hydroelastic_resolution_hint``), the ground and the boxes rigid hydroelastic; a pair Drake cannot make
#: hydroelastic falls back to point contact (kHydroelasticWithFallback, the probes' setting).
CONTACT_MODELS = {"point": CONTACT_MODEL, "hydroelastic": ContactModel.kHydroelasticWithFallback}
#: Pa and m: the hydroelastic defaults of the options (the probes' values: the pressing arm's force (0.007, 9.9956) N).
HYDROELASTIC_MODULUS = 1e7
HYDROELASTIC_RESOLUTION_HINT = 0.01
#: Drake's default point-contact stiffness of one geometry, N/m (SceneGraphConfig's DefaultProximityProperties);
#: a pair combines in series, k_a k_b / (k_a + k_b).
POINT_STIFFNESS = 1e6
#: contact preset -> the point stiffness every geometry gets, N/m: SAP's measured stiffest setting that still
#: slips at mu is Drake's default, so both presets are the same.
PRESET_STIFFNESS = {"rigid": POINT_STIFFNESS, "default": POINT_STIFFNESS}
#: The friction Drake's URDF parser gives a collision shape without ``<drake:mu>``, (static, dynamic).
PARSER_FRICTION = (1.0, 1.0)
#: Replace the parsed shapes' friction by the environment's (False only in the probe that measures the trap).
REPLACE_PARSER_FRICTION = True
#: The SceneGraph's configuration: Drake's default (its default proximity properties, compliance "undefined", are
#: recorded); a probe test makes every shape hydroelastic through it.
SCENE_GRAPH_CONFIG = SceneGraphConfig()
#: What Drake logs (once per process) when a diagram with a HalfSpace is built.
HALFSPACE_WARNING = (
    "Rigid (non-deformable) half spaces are not currently supported for deformable contact; registration is "
    "allowed, but no contact data will be reported."
)
#: Name prefix of the geometries registered on the world body.
GEOMETRY_PREFIX = "simxval_"
#: N: below this a hydroelastic force has no direction to take as the normal.
ENGINE_FLOOR = 1e-300
_MATERIAL = "material"


def check_supported(plant_name: str, integrator: str, approximation: str) -> None:
    """UnsupportedFeatureError unless contact can be simulated: the discrete plant (integrator "euler") with SAP."""
    if integrator != "euler":
        raise UnsupportedFeatureError(
            f"engine 'drake' simulates contact only on its discrete SAP plant (integrator 'euler'), not with "
            f"integrator {integrator!r} (plant {plant_name!r} has an environment)"
        )
    if approximation != "sap":
        raise UnsupportedFeatureError(
            f"engine 'drake' simulates contact only with SAP (drake_discrete_approximation 'sap'), not "
            f"{approximation!r} (plant {plant_name!r} has an environment)"
        )


def pair_friction(mu_a: float, mu_b: float) -> float:
    """Drake's combination of two geometries' friction coefficients: 2 mu_a mu_b / (mu_a + mu_b) (0 if both are 0)."""
    total = mu_a + mu_b
    return 0.0 if total == 0 else 2.0 * mu_a * mu_b / total


def _set_property(props: ProximityProperties, name: str, value) -> None:
    if props.HasProperty(_MATERIAL, name):
        props.UpdateProperty(_MATERIAL, name, value)
    else:
        props.AddProperty(_MATERIAL, name, value)


class ContactScene:
    """A DiagramBuilder holding a SceneGraph, for one discrete plant in contact with an environment.

    Use: ``scene = ContactScene()``; ``drake_plant.load_plant(..., scene_graph=scene.scene_graph)`` (the parser then
    registers the URDF's collision shapes); :meth:`configure` before ``Finalize``; :meth:`build` after it.
    """

    def __init__(
        self,
        model: str = "point",
        modulus: float = HYDROELASTIC_MODULUS,
        resolution_hint: float = HYDROELASTIC_RESOLUTION_HINT,
    ) -> None:
        if model not in CONTACT_MODELS:
            raise ValueError(f"drake contact model {model!r}; known: {', '.join(CONTACT_MODELS)}")
        #: "point" or "hydroelastic" (:data:`CONTACT_MODELS`); Pa and m of the hydroelastic shapes
        self.model, self.modulus, self.resolution_hint = model, float(modulus), float(resolution_hint)
        self.builder = DiagramBuilder()
        self.scene_graph: SceneGraph = self.builder.AddSystem(SceneGraph(SCENE_GRAPH_CONFIG))
        self.diagram = None
        #: what Drake logged while the environment was registered and the diagram built
        self.messages: list[str] = []

    def configure(self, plant: MultibodyPlant, environment, preset: str) -> dict[str, Any]:
        """Point contact, the environment's ground and boxes on the world body, every geometry's friction (mu, mu)
        and point stiffness, robot-robot pairs excluded. Returns the record of every value set."""
        if preset not in PRESET_STIFFNESS:
            raise ValueError(f"contact preset {preset!r}; known: {', '.join(PRESET_STIFFNESS)}")
        default_model = plant.get_contact_model().name
        plant.set_contact_model(CONTACT_MODEL if self.model == "point" else CONTACT_MODELS[self.model])
        mu, stiffness = environment.friction, PRESET_STIFFNESS[preset]
        inspector = self.scene_graph.model_inspector()
        robot_ids = list(inspector.GetAllGeometryIds(Role.kProximity))
        geometries = [self._robot_geometry(plant, gid, mu, stiffness) for gid in robot_ids]
        with collect_drake_log(self.messages):
            geometries += self._register_environment(plant, environment, mu, stiffness)
        self.scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeWithin(GeometrySet(robot_ids))
        )
        config = self.scene_graph.get_config().default_proximity_properties
        return {
            "environment": environment.describe(),
            "contact_preset": preset,
            "contact_model": plant.get_contact_model().name,
            "drake_default_contact_model": default_model,
            "discrete_contact_approximation": plant.get_discrete_contact_approximation().name,
            "friction_rule": "2 mu_a mu_b / (mu_a + mu_b): every geometry gets CoulombFriction(mu, mu)",
            "pair_friction": pair_friction(mu, mu),
            "pair_point_stiffness": stiffness / 2.0,
            "restitution": "none in Drake's SAP point contact: the rebound is a band",
            "self_collision": "every robot-robot pair excluded (CollisionFilterDeclaration.ExcludeWithin)",
            "geometries": geometries,
            "scene_graph_defaults": {
                "compliance_type": config.compliance_type,
                "point_stiffness": config.point_stiffness,
                "hunt_crossley_dissipation": config.hunt_crossley_dissipation,
                "relaxation_time": config.relaxation_time,
            },
            "parser_friction": list(PARSER_FRICTION),
            "sap_near_rigid_threshold": float(plant.get_sap_near_rigid_threshold()),
            "drake_warnings": [HALFSPACE_WARNING] if environment.ground else [],
            "drake_messages": self.messages,  # filled while the diagram is built (HALFSPACE_WARNING left out)
            **self._hydroelastic_record(config),
        }

    def _hydroelastic_record(self, config) -> dict[str, Any]:
        """The hydroelastic values set ({} for point contact)."""
        if self.model != "hydroelastic":
            return {}
        return {
            "hydroelastic": {
                "robot": "compliant (AddCompliantHydroelasticProperties)",
                "environment": "rigid (AddRigidHydroelasticProperties)",
                "hydroelastic_modulus": self.modulus,
                "resolution_hint": self.resolution_hint,
                "dissipation": "Drake's default (SceneGraph default proximity properties, not set per geometry): "
                f"relaxation_time {config.relaxation_time} s (SAP's linear dissipation), hunt_crossley_dissipation "
                f"{config.hunt_crossley_dissipation} (not used by SAP)",
            }
        }

    def _hydroelastic(self, props: ProximityProperties, role: str, shape) -> None:
        """Make one geometry compliant (the robot) or rigid (the environment) hydroelastic; nothing for point
        contact."""
        if self.model != "hydroelastic":
            return
        if role == "robot":
            AddCompliantHydroelasticProperties(self.resolution_hint, self.modulus, props)
        elif isinstance(shape, HalfSpace):
            AddRigidHydroelasticProperties(props)
        else:
            AddRigidHydroelasticProperties(self.resolution_hint, props)

    def _robot_geometry(self, plant: MultibodyPlant, gid, mu: float, stiffness: float) -> dict[str, Any]:
        """Replace a parsed geometry's friction (the parser's :data:`PARSER_FRICTION`) and set its stiffness."""
        inspector = self.scene_graph.model_inspector()
        props = ProximityProperties(inspector.GetProximityProperties(gid))
        if REPLACE_PARSER_FRICTION:
            _set_property(props, "coulomb_friction", CoulombFriction(mu, mu))
        _set_property(props, "point_contact_stiffness", stiffness)
        self._hydroelastic(props, "robot", inspector.GetShape(gid))
        self.scene_graph.AssignRole(plant.get_source_id(), gid, props, RoleAssign.kReplace)
        friction = props.GetProperty(_MATERIAL, "coulomb_friction")
        return {
            "name": inspector.GetName(gid),
            "role": "robot",
            "body": plant.GetBodyFromFrameId(inspector.GetFrameId(gid)).name(),
            "shape": inspector.GetShape(gid).__class__.__name__,
            "friction": [friction.static_friction(), friction.dynamic_friction()],
            "point_stiffness": stiffness,
        }

    def _register_environment(self, plant, environment, mu: float, stiffness: float) -> list[dict[str, Any]]:
        """The ground (HalfSpace, normal +z through the origin) and the axis-aligned boxes on the world body."""
        items = [("ground", RigidTransform(), HalfSpace(), {})] if environment.ground else []
        items += [
            (f"box_{box.name}", RigidTransform(np.asarray(box.position)), Box(*box.size), {"size": list(box.size)})
            for box in environment.boxes
        ]
        records = []
        for name, pose, shape, extra in items:
            props = ProximityProperties()
            _set_property(props, "coulomb_friction", CoulombFriction(mu, mu))
            _set_property(props, "point_contact_stiffness", stiffness)
            self._hydroelastic(props, "environment", shape)
            plant.RegisterCollisionGeometry(plant.world_body(), pose, shape, GEOMETRY_PREFIX + name, props)
            records.append(
                {
                    "name": GEOMETRY_PREFIX + name,
                    "role": "environment",
                    "body": plant.world_body().name(),
                    "shape": shape.__class__.__name__,
                    "position": pose.translation().tolist(),
                    **extra,
                    "friction": [mu, mu],
                    "point_stiffness": stiffness,
                }
            )
        return records

    def build(self, plant: MultibodyPlant):
        """The diagram of the finalised ``plant`` and the SceneGraph, and the plant's context inside a new root
        context: ``(root_context, plant_context)`` (the caller keeps the root context alive)."""
        builder = self.builder
        builder.AddSystem(plant)
        builder.Connect(
            plant.get_geometry_pose_output_port(), self.scene_graph.get_source_pose_port(plant.get_source_id())
        )
        builder.Connect(self.scene_graph.get_query_output_port(), plant.get_geometry_query_input_port())
        logged: list[str] = []
        with collect_drake_log(logged):  # a HalfSpace logs HALFSPACE_WARNING here, once per process
            self.diagram = builder.Build()
            root_context = self.diagram.CreateDefaultContext()
        self.messages += [message for message in logged if message != HALFSPACE_WARNING]
        return root_context, plant.GetMyMutableContextFromRoot(root_context)


def neutralised_lines(record: dict[str, Any]) -> list[str]:
    """One line per value :meth:`ContactScene.configure` set (for ``EngineBase.neutralised``)."""
    robot = [g for g in record["geometries"] if g["role"] == "robot"]
    environment = [g for g in record["geometries"] if g["role"] == "environment"]
    return [
        f"SceneGraph attached: {len(robot)} collision shape(s) of the engine URDF parsed, {len(environment)} "
        f"environment geometry(ies) registered on the world body ({record['contact_preset']} preset)",
        f"contact model {record['contact_model']} (Drake default {record['drake_default_contact_model']}), "
        f"{record['discrete_contact_approximation']}",
        f"friction CoulombFriction(mu, mu) = {robot[0]['friction'] if robot else environment[0]['friction']} on every "
        f"geometry: the pair's {record['friction_rule'].split(':')[0]} is mu (the URDF parser's default "
        f"{record['parser_friction']})",
        f"point stiffness {POINT_STIFFNESS:g} N/m on every geometry (Drake's default, set explicitly; the pair "
        f"{record['pair_point_stiffness']:g} N/m in series; the rigid preset is the same)",
        f"no self-collision: {record['self_collision']}",
        f"restitution 0: {record['restitution']}",
    ] + _hydroelastic_lines(record)


def _hydroelastic_lines(record: dict[str, Any]) -> list[str]:
    hydro = record.get("hydroelastic")
    if hydro is None:
        return []
    return [
        f"hydroelastic contact (option drake_contact_model): the robot's shapes {hydro['robot']}, modulus "
        f"{hydro['hydroelastic_modulus']:g} Pa, resolution hint {hydro['resolution_hint']:g} m; the environment "
        f"{hydro['environment']}; dissipation {hydro['dissipation']}"
    ]


def reported_contacts(plant: MultibodyPlant, context) -> list[ReportedContact]:
    """The contacts of the plant's ContactResults output port (``get_contact_results_output_port``) at ``context``:
    the robot against the world body's ground and boxes, point pairs and hydroelastic contact surfaces.

    Traps: ``contact_force()`` is the force on body B (``bodyB_index``) and ``point_pair().nhat_BA_W`` the normal
    from B to A: both are flipped when the robot is B; ``contact_point()`` is midway between the two witness points
    and ``depth`` the overlap. A hydroelastic contact (:func:`_hydroelastic_contacts`) reports the force on the body
    of its surface's geometry M at the surface's centroid."""
    results = plant.get_contact_results_output_port().Eval(context)
    world = plant.world_body().index()
    found = []
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        pair = info.point_pair()
        sign = 1.0 if info.bodyB_index() == world else -1.0  # on A = -(on B)
        force, normal = -sign * np.asarray(info.contact_force()), sign * np.asarray(pair.nhat_BA_W)
        found.append(ReportedContact(np.asarray(info.contact_point()), normal, force, float(pair.depth)))
    if results.num_hydroelastic_contacts():
        found += _hydroelastic_contacts(plant, context, results)
    return found


def _hydroelastic_contacts(plant: MultibodyPlant, context, results) -> list[ReportedContact]:
    """The hydroelastic contacts of ``results``: per contact surface the total force f on the robot (``F_Ac_W`` is
    the spatial force (m_C, f) on the body of geometry M at the surface's centroid C: flipped when the robot is N's
    body) at the point P = C + (f x m_C) / |f|^2 of its central axis, where f alone has the surface's moment (all of
    it when m_C is normal to f, as on a planar arm; a moment along f, the wrench's pitch, is left out). So
    J_P^T f is the generalized force of the pressure field, as the implied tau_c (measured: the centroid left out
    3.1e-3 N m of the arm's 2.7 N m). A surface has no single depth or normal: both are the geometric overlap's,
    from the SceneGraph's point-pair query of the same two geometries (the shapes' overlap, not the pressure
    field's)."""
    query = plant.get_geometry_query_input_port().Eval(context)
    inspector = query.inspector()
    overlaps = {frozenset((p.id_A, p.id_B)): p for p in query.ComputePointPairPenetration()}
    world = plant.world_body().index()
    found = []
    for i in range(results.num_hydroelastic_contacts()):
        info = results.hydroelastic_contact_info(i)
        surface = info.contact_surface()
        body_m = plant.GetBodyFromFrameId(inspector.GetFrameId(surface.id_M())).index()
        sign = -1.0 if body_m == world else 1.0  # the force on N's body is -(on M's)
        wrench = info.F_Ac_W()
        force, moment = sign * np.asarray(wrench.translational()), sign * np.asarray(wrench.rotational())
        size = float(force @ force)
        point = np.asarray(surface.centroid()) + (np.cross(force, moment) / size if size > 0 else 0.0)
        pair = overlaps.get(frozenset((surface.id_M(), surface.id_N())))
        if pair is None:  # the surface without an overlap of the shapes (a compliant shape's margin)
            normal, depth = force / max(float(np.linalg.norm(force)), ENGINE_FLOOR), 0.0
        else:
            robot_is_b = plant.GetBodyFromFrameId(inspector.GetFrameId(pair.id_B)).index() != world
            normal, depth = (1.0 if not robot_is_b else -1.0) * np.asarray(pair.nhat_BA_W), float(pair.depth)
        found.append(ReportedContact(point, normal, force, depth))
    return found


def contact_report(plant: MultibodyPlant, context) -> dict[str, float]:
    """The ``harness.engines.contact_log`` record of :func:`reported_contacts`."""
    return reduce_contacts(reported_contacts(plant, context))


def engine_contact_report(engine) -> dict[str, float] | None:
    """``DrakeEngine.contact_report``: the last step's robot-environment point contacts (:func:`contact_report`),
    or None for a contact-free plant.

    Trap: the ContactResults port is evaluated at the context, so read after a step it gives the *next* step's
    forces (from the new state; measured one tick early against the implied force): ``DrakeEngine._physics_step``
    takes the record before each step (``_step_contacts``), and the batch of a plant in contact steps through it.
    Drake reports no joint-limit force: SAP's limit constraints have no output port, and the reaction-forces port
    gives the whole joint wrench (actuation and gravity in it)."""
    if engine._scene is None:
        return None
    return getattr(engine, "_step_contacts", None) or contact_report(engine.mbp, engine.context)
