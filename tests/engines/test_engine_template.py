"""EngineBase as a template: what it checks at class creation, what its step does on every engine, how it
drives constraint translation from the declared capabilities, and its strict settings and options.

The small engines here simulate a point mass per joint in numpy (q'' = tau): fakes for the template's own
logic, never in place of a simulator (standards.md).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import harness
import plants
from harness.engines import (
    CAP_AUDIT,
    CAP_COUPLE_JOINTS,
    CAP_INTEGRATORS,
    CAP_PIN_POINT,
    ENGINES,
    EngineBase,
    EngineError,
    EngineOption,
    EngineSettings,
    EngineSettingsError,
    PhysicsError,
    UnknownEngineError,
    UnsupportedFeatureError,
    check_engine_settings,
    engine_names,
    get_engine_class,
    number,
    register_engine,
    unregister_engine,
)
from plants.registry import Registry


class PointMasses(EngineBase):
    """q'' = tau per joint, semi-implicit Euler; records every torque the base applies."""

    name = "template_point_masses"

    def __init__(self, plant, settings=None):
        super().__init__(plant, settings)
        self.applied: list[np.ndarray] = []
        self.physics_steps = 0

    def _write_state(self, q, qd):
        self._q, self._qd = q.copy(), qd.copy()

    def _read_state(self):
        return self._q.copy(), self._qd.copy()

    def _apply_torque(self, tau):
        self._tau = np.array(tau)
        self.applied.append(self._tau)

    def _physics_step(self):
        self._qd = self._qd + self.settings.dt * self._tau
        self._q = self._q + self.settings.dt * self._qd
        self.physics_steps += 1

    @classmethod
    def version(cls):
        return "test"

    def close(self):
        pass


# -- class creation -------------------------------------------------------------------------------------


def _hooks(**extra):
    """The required hooks of PointMasses plus ``extra`` class attributes, for a new class body."""
    hooks = ("_write_state", "_read_state", "_apply_torque", "_physics_step", "version", "close")
    body = {k: PointMasses.__dict__[k] for k in hooks}
    return {**body, **extra}


@pytest.mark.parametrize(
    "capability, hook", [(CAP_PIN_POINT, "_add_pin_point"), (CAP_COUPLE_JOINTS, "_add_couple_joints")]
)
def test_a_constraint_capability_without_its_hook_fails_at_class_creation(capability, hook):
    with pytest.raises(TypeError, match=f"declares capability '{capability}' but does not implement {hook}"):
        type("Claims", (EngineBase,), _hooks(name="claims", capabilities=frozenset({capability})))


def test_the_audit_capability_requires_the_three_audit_methods():
    with pytest.raises(TypeError, match="'audit' but does not implement mass_matrix, bias, forward_dynamics"):
        type("Audits", (EngineBase,), _hooks(name="audits", capabilities=frozenset({CAP_AUDIT})))
    audited = type(
        "Audits",
        (EngineBase,),
        _hooks(
            name="audits",
            capabilities=frozenset({CAP_AUDIT}),
            mass_matrix=lambda s, q: None,
            bias=lambda s, q, qd: None,
            forward_dynamics=lambda s, q, qd, tau: None,
        ),
    )
    assert CAP_AUDIT in audited.capabilities


@pytest.mark.parametrize("method", ["step", "set_state", "get_state"])
def test_the_template_methods_cannot_be_overridden(method):
    with pytest.raises(TypeError, match=f"overrides {method}\\(\\), which EngineBase owns"):
        type("Own", (EngineBase,), _hooks(name="own", **{method: lambda self, *a: None}))


def test_a_missing_required_hook_fails_when_built():
    body = _hooks(name="no_physics")
    del body["_physics_step"]
    cls = type("NoPhysics", (EngineBase,), body)
    with pytest.raises(TypeError, match="abstract method.*_physics_step"):
        cls(plants.get("pendulum1"))


def test_class_attributes_are_checked():
    with pytest.raises(TypeError, match="must be a frozenset"):
        type("Bad", (EngineBase,), _hooks(name="bad", capabilities={CAP_AUDIT}))
    with pytest.raises(TypeError, match="must be a frozenset of"):
        type("Bad", (EngineBase,), _hooks(name="bad", capabilities=frozenset({"pin_points"})))
    with pytest.raises(TypeError, match="exactly when it offers more than one integrator"):
        type("Bad", (EngineBase,), _hooks(name="bad", integrators=("euler", "rk4")))
    with pytest.raises(TypeError, match="exactly when it offers more than one integrator"):
        type("Bad", (EngineBase,), _hooks(name="bad", capabilities=frozenset({CAP_INTEGRATORS})))
    with pytest.raises(TypeError, match="must be named 'bad_<what>'"):
        type("Bad", (EngineBase,), _hooks(name="bad", options={"gain": EngineOption(1.0, number(), "a gain")}))


def test_every_registered_engine_names_its_options_after_itself():
    for name in engine_names(include_reference=True):
        cls = get_engine_class(name)
        assert cls.options and all(option.startswith(f"{name}_") for option in cls.options), (name, list(cls.options))
        assert all(option.doc and "\n" not in option.doc for option in cls.options.values()), name


# -- the step template ------------------------------------------------------------------------------------


def test_damping_is_recomputed_before_every_physics_step():
    plant = plants.get("arm4")  # 0.05 N m s/rad on shoulder_pitch
    engine = PointMasses(plant)
    engine.set_state(np.zeros(4), np.array([0.0, 3.0, 0.0, 0.0]))
    tau = np.array([0.1, 0.2, 0.3, 0.4])
    qd, expected = np.array([0.0, 3.0, 0.0, 0.0]), []
    for _ in range(5):
        expected.append(tau - plant.damping * qd)
        qd = qd + engine.settings.dt * expected[-1]
    engine.step(tau, n_steps=5)
    assert engine.physics_steps == 5
    assert all(np.array_equal(got, want) for got, want in zip(engine.applied, expected))
    assert np.array_equal(engine.get_state()[1], qd)


def test_an_undamped_interval_applies_the_torque_itself():
    engine = PointMasses(plants.get("pendulum3"))
    engine.step(np.array([1.0, 2.0, 3.0]), n_steps=4)
    assert engine.physics_steps == 4 and all(np.array_equal(t, [1.0, 2.0, 3.0]) for t in engine.applied)


@pytest.mark.parametrize("n_steps", [0, -1])
def test_n_steps_below_one_is_refused(n_steps):
    engine = PointMasses(plants.get("pendulum1"))
    with pytest.raises(ValueError, match="n_steps"):
        engine.step(np.zeros(1), n_steps)
    assert engine.physics_steps == 0


def test_the_reference_engine_checks_its_torque_like_every_engine(make):
    engine = make("reference", "pendulum3")
    with pytest.raises(ValueError, match="expected \\(3,\\)"):
        engine.step(np.zeros(2))
    with pytest.raises(PhysicsError, match="non-finite torque"):
        engine.step(np.array([0.0, np.inf, 0.0]), n_steps=3)


def test_a_huge_but_finite_torque_is_not_called_non_finite():
    engine = PointMasses(plants.get("pendulum2"), EngineSettings(max_abs_q=1e308, max_abs_qd=1e308))
    engine.step(np.array([1e308, 1e308]))  # their sum overflows; each is finite
    assert np.all(np.isfinite(engine.get_state()[1]))


def test_get_state_after_a_failed_step_is_the_state_it_failed_in(make, engine_name, tmp_path, monkeypatch):
    """PyBullet and DART used to hand out the state read by the step BEFORE the failing one."""
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT
    engine = make(engine_name, "pendulum3")
    engine.step(np.zeros(3))  # its state is read (and kept for get_state) but not fetched
    with pytest.raises(PhysicsError):
        for _ in range(50):
            engine.step(np.full(3, 1e9))
    _, qd = engine.get_state()
    assert not np.all(np.abs(qd) <= 1.0), qd


def test_set_state_refuses_non_finite_values():
    engine = PointMasses(plants.get("pendulum1"))
    with pytest.raises(ValueError, match="finite"):
        engine.set_state([np.nan], [0.0])


# -- constraints from capabilities -------------------------------------------------------------------------


class PinningPointMasses(PointMasses):
    """Declares CAP_PIN_POINT and records what the base hands to its hook."""

    name = "template_pinning"
    capabilities = frozenset({CAP_PIN_POINT})

    def _add_pin_point(self, constraint):
        self.translated = [*getattr(self, "translated", []), constraint]


def test_the_base_hands_each_constraint_to_its_capability_hook():
    fourbar = plants.get("fourbar")
    engine = PinningPointMasses(fourbar)
    assert engine.translated == list(fourbar.constraints)
    with pytest.raises(EngineError, match="translated twice"):
        engine._translate_constraints()


def test_a_constraint_without_its_capability_is_refused_before_loading():
    loaded = []

    class Loads(PointMasses):
        name = "template_loads"

        def __init__(self, plant, settings=None):
            super().__init__(plant, settings)
            loaded.append(plant.name)

    with pytest.raises(
        UnsupportedFeatureError, match="engine 'template_loads' cannot enforce constraint PinPoint.*'pin_point'"
    ):
        Loads(plants.get("fourbar"))
    with pytest.raises(
        UnsupportedFeatureError, match="engine 'template_pinning' cannot enforce constraint CoupleJoints"
    ):
        PinningPointMasses(plants.get("pendulum3_coupled"))
    assert loaded == []


# -- strict settings and options ---------------------------------------------------------------------------


def test_a_misspelt_setting_is_an_error_with_a_suggestion(make, engine_name):
    with pytest.raises(EngineSettingsError) as info:
        make(engine_name, "pendulum1", integrater="rk4")
    message = str(info.value)
    assert f"engine '{engine_name}'" in message and "'integrater'" in message and "did you mean 'integrator'" in message
    assert "dt, integrator, gravity" in message and "\n" not in message
    for option in get_engine_class(engine_name).options:
        assert option in message


def test_simulate_refuses_an_unknown_setting_before_running():
    class Counting:
        name = "counting"
        calls = 0

        def reset(self, plant, control_dt):
            pass

        def compute(self, measurement):
            Counting.calls += 1
            return np.zeros(1)

        def describe(self):
            return {"name": "counting"}

    with pytest.raises(EngineError, match="unknown setting 'warp'"):
        harness.simulate("pendulum1", "mujoco", Counting(), q_ref=[0.0], duration=0.1, warp=9)
    assert Counting.calls == 0


@pytest.mark.parametrize(
    "engine, key, value, match",
    [
        ("mujoco", "mujoco_solrf", (0.01, 1.0), "did you mean 'mujoco_solref'"),
        ("mujoco", "mujoco_iterations", 0, "mujoco_iterations = 0 must be an integer in \\[1, inf\\]"),
        ("mujoco", "mujoco_solimp", (0.9,), "must be a list of 2 or 3 or 5"),
        ("pybullet", "pybullet_erp", 1.5, "pybullet_erp = 1.5 must be a number in \\[0, 1\\]"),
        ("dart", "dart_cfm", 0.0, "dart_cfm = 0.0 must be a number in \\[1e-09, inf\\]"),
        ("reference", "reference_rtol", 0.0, "reference_rtol = 0.0 must be a number in"),
        ("reference", "reference_max_step", -1.0, "reference_max_step = -1.0 must be a number in \\(0, inf\\] or none"),
        ("reference", "reference_baumgarte", "50", "reference_baumgarte = '50' must be a number"),
    ],
)
def test_check_engine_settings_refuses_bad_keys_and_values(engine, key, value, match):
    with pytest.raises(EngineSettingsError, match=match) as info:
        check_engine_settings(engine, {key: value})
    assert f"engine '{engine}'" in str(info.value) and "\n" not in str(info.value)


def test_check_engine_settings_builds_no_engine(monkeypatch):
    cls = get_engine_class("mujoco")

    def refuse(*args, **kwargs):
        raise AssertionError("an engine was built")

    monkeypatch.setattr(cls, "__init__", refuse)
    check_engine_settings("mujoco", {"integrator": "rk4", "dt": 5e-4, "mujoco_solref": [0.004, 1.0]})
    with pytest.raises(EngineSettingsError, match="dt = -1"):
        check_engine_settings("mujoco", {"dt": -1})


def test_options_of_other_engines_are_ignored_and_recorded_as_such(make):
    shared = {"mujoco_solref": (0.01, 1.0), "dart_erp": 0.2, "pybullet_global_erp": 0.5}
    for engine in ("mujoco", "pybullet", "dart", "reference"):
        check_engine_settings(engine, shared)
    record = make("pybullet", "fourbar", **shared).settings_record()["settings"]
    assert record["options"]["pybullet_global_erp"] == 0.5
    assert record["ignored_options"] == {"mujoco_solref": (0.01, 1.0), "dart_erp": 0.2}


def test_the_longest_registered_prefix_owns_an_option():
    class Variant(PointMasses):
        name = "template_point_masses_v2"
        options = {"template_point_masses_v2_gain": EngineOption(1.0, number(0.0), "a gain")}

    register_engine(PointMasses.name, PointMasses)
    register_engine(Variant.name, Variant)
    try:
        # 'template_point_masses_v2_gain' belongs to the variant, so the shorter-named engine ignores it
        check_engine_settings(PointMasses.name, {"template_point_masses_v2_gain": 2.0})
        with pytest.raises(EngineSettingsError, match="unknown setting 'template_point_masses_gain'"):
            check_engine_settings(PointMasses.name, {"template_point_masses_gain": 2.0})
        variant = Variant(plants.get("pendulum1"), EngineSettings(options={"template_point_masses_v2_gain": 2.0}))
        assert variant.option_values == {"template_point_masses_v2_gain": 2.0}
    finally:
        unregister_engine(Variant.name)
        unregister_engine(PointMasses.name)


def test_every_option_is_recorded_with_its_default(make, engine_name):
    record = make(engine_name, "pendulum1", EngineSettings(dt=5e-4)).settings_record()["settings"]["options"]
    cls = get_engine_class(engine_name)
    assert set(record) == set(cls.options)
    if engine_name == "mujoco":
        assert record["mujoco_solref"] == [1e-3, 1.0]  # 2 dt
        assert record["mujoco_solimp"] == [0.99, 0.999, 0.001, 0.5, 2.0]


def test_a_short_solimp_is_completed_with_mujocos_defaults(make):
    engine = make("mujoco", "fourbar", mujoco_solimp=[0.9, 0.95])
    assert engine.option_values["mujoco_solimp"] == (0.9, 0.95, 0.001, 0.5, 2.0)
    assert engine.settings_record()["constraints"]["equalities"][0]["solimp"] == [0.9, 0.95, 0.001, 0.5, 2.0]


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("gravity", (0.0, -9.81), "gravity"),
        ("integrator", 3, "integrator"),
        ("max_abs_q", 0, "max_abs_q"),
        ("options", [("a", 1)], "options"),
    ],
)
def test_engine_settings_fields_are_checked(field, value, match):
    with pytest.raises(EngineSettingsError, match=match):
        EngineSettings(**{field: value})


# -- the registry ------------------------------------------------------------------------------------------


def test_the_registry_is_the_generic_one():
    assert isinstance(ENGINES, Registry)
    simulators = engine_names()
    assert {"dart", "mujoco", "pybullet"} <= set(simulators) and "reference" not in simulators
    assert set(engine_names(builtin_only=True)) <= set(simulators)
    assert engine_names(include_reference=True) == sorted([*simulators, "reference"])


def test_an_unknown_engine_suggests_the_closest():
    expected = "unknown engine 'mujoko' \\(did you mean 'mujoco'\\?\\); known engines: dart, "
    with pytest.raises(UnknownEngineError, match=expected) as info:
        get_engine_class("mujoko")
    assert isinstance(info.value, KeyError) and "\n" not in str(info.value)


def test_unregister_refuses_unknown_and_built_in_names():
    with pytest.raises(UnknownEngineError, match="unknown engine 'nope'"):
        unregister_engine("nope")
    for name in ("mujoco", "reference"):
        with pytest.raises(EngineError, match="built in and cannot be removed"):
            unregister_engine(name)
    assert "mujoco" in engine_names()


def test_register_refuses_what_is_not_an_engine_class():
    with pytest.raises(EngineError, match="register a class"):
        register_engine("not_a_class", object())
    with pytest.raises(EngineError, match="lacks"):
        register_engine("not_an_engine", dict)
    with pytest.raises(EngineError, match="already registered"):
        register_engine("mujoco", PointMasses)


def test_a_reference_engine_is_listed_only_on_request():
    register_engine("template_reference", PointMasses, reference=True)
    try:
        assert "template_reference" not in engine_names()
        assert "template_reference" in engine_names(include_reference=True)
    finally:
        unregister_engine("template_reference")
    assert "template_reference" not in ENGINES.references


def test_a_missing_simulator_names_the_package_to_install():
    from harness.engines import EngineRegistry

    registry = EngineRegistry()
    registry.register("dart", "simxval_no_such_simulator:Engine")
    with pytest.raises(EngineError, match="engine 'dart' needs a package that is not installed .*; pip install dartpy"):
        registry.get("dart")


def test_import_harness_imports_no_simulator():
    code = (
        "import sys, harness; harness.engine_names(); "
        "print(sorted(m for m in ('mujoco', 'pybullet', 'dartpy', 'pydrake', 'pinocchio') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
