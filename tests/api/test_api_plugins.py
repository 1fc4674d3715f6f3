"""The extension points through the public API only: a new plant from a URDF, a third-party engine,
entry points, and the example scripts."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import controllers
import harness
import plants
from harness.checks.conformance import check_engine
from harness.engines import EngineBase, EngineSettings, register_engine, unregister_engine
from harness.run.runner import run_experiment
from harness.spec.experiment import parse
from plants.builtin import example_robot_data_dir

REPO = Path(__file__).resolve().parents[2]

#: UR5 (example-robot-data, not built in): audit measured <= 7e-15 relative on all three engines, 1 s of
#: computed torque agrees across engines to 6e-17 rad; the bounds are the foundation's.
AUDIT_REL = 1e-9
CLOSED_LOOP_RAD = 1e-8


@pytest.fixture(scope="module")
def ur5():
    share = example_robot_data_dir()
    plant = plants.Plant.from_urdf(
        share / "example-robot-data" / "robots" / "ur_description" / "urdf" / "ur5_robot.urdf",
        name="ur5_api_test",
        package_dirs=[share],
        q0=[0.0, -1.2, 1.0, -0.5, 0.3, 0.0],
    )
    plants.register(plant, overwrite=True)
    yield plant
    plants.unregister("ur5_api_test")


@pytest.mark.engines
def test_new_plant_from_urdf_audit_and_closed_loop(ur5):
    assert "ur5_api_test" in plants.names()
    for engine in harness.engine_names():
        result = harness.audit("ur5_api_test", engine)
        assert max(result.mass_rel_err, result.bias_rel_err, result.qdd_rel_err) <= AUDIT_REL, (engine, result)
    target = np.array(ur5.q0) + np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.0])
    runs = {
        e: harness.simulate(
            "ur5_api_test", e, controllers.ComputedTorque(kp=100.0, kd=20.0), q_ref=target, duration=1.0
        )
        for e in harness.engine_names()
    }
    assert all(r.ok for r in runs.values())
    names = sorted(runs)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert np.max(np.abs(runs[a].q - runs[b].q)) <= CLOSED_LOOP_RAD, (a, b)


def test_a_plant_with_a_missing_mesh_package_is_refused(tmp_path):
    share = example_robot_data_dir()
    with pytest.raises(plants.URDFError, match="package_dirs"):
        plants.Plant.from_urdf(share / "example-robot-data" / "robots" / "ur_description" / "urdf" / "ur5_robot.urdf")


class PinocchioEulerEngine(EngineBase):
    """A third-party engine written against the template: Pinocchio's ABA stepped by semi-implicit Euler.
    EngineBase.step checks the torque, adds the joint damping before every step and checks the state."""

    name = "api_test_pinocchio"
    capabilities = frozenset({harness.engines.CAP_AUDIT})
    integrators = ("euler",)

    def __init__(self, plant, settings: EngineSettings | None = None):
        super().__init__(plant, settings)  # refuses a constrained plant: no constraint capability is declared
        from plants.reference import ReferenceDynamics

        # the tree model without damping: EngineBase.step adds -damping * q' to the torque before every step
        self._tree = ReferenceDynamics(
            plant.prepared.reference_path, plant.joints, np.zeros(plant.n), gravity=self.settings.gravity
        )
        self._tau = np.zeros(self.n)
        self.neutralised.append("none: Pinocchio has no hidden defaults")

    def _write_state(self, q, qd):
        self._q, self._qd = q.copy(), qd.copy()

    def _read_state(self):
        return self._q.copy(), self._qd.copy()

    def _apply_torque(self, tau):
        self._tau = tau

    def _physics_step(self):
        self._q, self._qd = self._tree.step_euler(self._q, self._qd, self._tau, self.settings.dt)

    def mass_matrix(self, q):
        return self._tree.mass_matrix(q)

    def bias(self, q, qd):
        return self._tree.bias(q, qd)

    def forward_dynamics(self, q, qd, tau):
        return self._tree.forward_dynamics(q, qd, tau)

    @classmethod
    def version(cls):
        return "test"

    def close(self):
        pass


@pytest.fixture
def third_party_engine():
    register_engine("api_test_pinocchio", PinocchioEulerEngine, overwrite=True)
    yield "api_test_pinocchio"
    unregister_engine("api_test_pinocchio")


def test_third_party_engine_passes_the_kit_and_runs_in_experiments(third_party_engine, tmp_path):
    check_engine(third_party_engine)
    assert third_party_engine in harness.engine_names()
    experiment = parse(
        f"""
[experiment]
name = "api_third_party"
engines = ["{third_party_engine}", "mujoco"]
[[scenario]]
name = "step"
plant = "pendulum2"
target = [0.3, 0.0]
duration = 0.5
[[controller]]
label = "ct"
type = "computed_torque"
params = {{ kp = 25.0, kd = 10.0 }}
""",
        source="test",
    )
    summary = run_experiment(experiment, tmp_path, executor="serial", progress=False)
    assert summary.statuses == {"ok": 2}
    assert summary.independent == 1  # MuJoCo and the Pinocchio engine agree to 1e-8 rad


def test_entry_points_register_plants_controllers_and_engines(tmp_path, monkeypatch):
    """A package declares all three through entry points; nothing of it is imported until asked for."""
    package = tmp_path / "simxval_plugin_demo"
    package.mkdir()
    (package / "__init__.py").write_text(
        textwrap.dedent("""
        import plants
        from controllers import PD

        def double_pendulum():
            return plants.get("pendulum2").with_(name="plugin_pendulum")

        class PluginPD(PD):
            name = "plugin_pd"

        from controllers.estimators import FiniteDifference

        class PluginFD(FiniteDifference):
            name = "plugin_fd"
    """)
    )
    info = tmp_path / "simxval_plugin_demo-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: simxval-plugin-demo\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        textwrap.dedent("""
        [simxval.plants]
        plugin_pendulum = simxval_plugin_demo:double_pendulum
        [simxval.controllers]
        plugin_pd = simxval_plugin_demo:PluginPD
        [simxval.estimators]
        plugin_fd = simxval_plugin_demo:PluginFD
        [simxval.engines]
        plugin_engine = harness.engines.reference_engine:ReferenceEngine
    """)
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    import controllers as controllers_pkg
    import controllers.estimators as estimators_pkg
    import harness.engines as engines_pkg

    # every registry reads its entry-point group once: make each read it again, now that the package is there
    for registry in (
        plants.PLANTS,
        controllers_pkg._REGISTRY,
        estimators_pkg._REGISTRY,
        getattr(engines_pkg, "ENGINES", engines_pkg),
    ):
        monkeypatch.setattr(registry, "_entry_points_loaded", False)
    try:
        assert "plugin_pendulum" in plants.names()
        assert "simxval_plugin_demo" not in sys.modules  # listed lazily
        assert plants.get("plugin_pendulum").n == 2
        assert "plugin_pd" in controllers.controller_names()
        assert controllers.make_controller("plugin_pd", kp=5.0, kd=1.0).name == "plugin_pd"
        assert controllers.make_estimator("plugin_fd").name == "plugin_fd"
        assert "plugin_engine" in engines_pkg.engine_names()
        assert engines_pkg.get_engine_class("plugin_engine").__name__ == "ReferenceEngine"
    finally:
        plants.unregister("plugin_pendulum")
        controllers.unregister_controller("plugin_pd")
        controllers.unregister_estimator("plugin_fd")
        engines_pkg.unregister_engine("plugin_engine")


@pytest.mark.engines
@pytest.mark.parametrize("script", sorted(p.name for p in (REPO / "examples").glob("*.py")))
def test_example_runs(script, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run(
        [sys.executable, str(REPO / "examples" / script)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
