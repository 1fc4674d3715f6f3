"""Joint position limits on MuJoCo and PyBullet (issue 21, slice 1): a one-link pendulum driven into its limit.

The plant: a 1 kg link, centre of mass 0.5 m below the joint, hanging at q = 0 under gravity -z, upper limit
0.5 rad, lower -3.0 rad; a constant 5 N m from rest at q = 0 reaches the limit at about 0.27 s at 3.38 rad/s. The
limit torque is the engine-free implied constraint torque tau_c = M(q) (q'+ - q') / dt + b(q, q') - tau (Pinocchio:
exact for the semi-implicit Euler step both engines take), compared with the statics g(upper) - tau at rest.
Each engine trap has a probe test that switches its neutralisation off and sees the measured difference return.
"""

from __future__ import annotations

import functools

import numpy as np
import pybullet
import pytest

import plants
from harness.engines import EngineSettings, make_engine
from harness.engines.pybullet_engine import PybulletEngine

pytestmark = pytest.mark.engines

ENGINES = ("mujoco", "pybullet")
UPPER, LOWER = 0.5, -3.0  # rad
TAU = 5.0  # N m
DURATION = 1.0  # s
DT = 1e-3  # s
FINE_DT = DT / 4

URDF = f"""<?xml version="1.0"?>
<robot name="pendulum1_limit_test">
  <link name="base"><inertial><mass value="1"/>
    <inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="joint1" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/><parent link="base"/><child link="link1"/><axis xyz="0 1 0"/>
    <limit lower="{LOWER}" upper="{UPPER}" effort="1000" velocity="1000"/>
  </joint>
  <link name="link1"><inertial><origin xyz="0 0 -0.5"/><mass value="1.0"/>
    <inertia ixx="0.0835" iyy="0.08333333333333333" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
</robot>
"""


class _KeptLimits:
    """``plant`` (whose engine URDF has no limits) seen as keeping ``position_limits``: the engine alone sets them."""

    def __init__(self, plant, position_limits):
        self._plant = plant
        self.limits = "keep"
        self.position_limits = np.asarray(position_limits, dtype=float)

    def __getattr__(self, name):
        return getattr(self._plant, name)


@functools.cache
def _plants(folder: str):
    path = f"{folder}/pendulum1_limit_test.urdf"
    with open(path, "w") as f:
        f.write(URDF)
    free = plants.Plant.from_urdf(path, name="pendulum1_limit_test")
    kept = plants.Plant.from_urdf(path, name="pendulum1_limit_test", limits="keep")
    assert kept.position_limits.tolist() == [[LOWER, UPPER]]
    return free, kept


@pytest.fixture(scope="module")
def pendulums(tmp_path_factory):
    """(free plant, plant keeping its limits)."""
    return _plants(str(tmp_path_factory.mktemp("limits")))


def run(engine_name, plant, dt=DT, preset="rigid"):
    """q, q' (steps + 1,) from rest at q = 0 under TAU for DURATION, and the engine's settings record."""
    engine = make_engine(engine_name, plant, EngineSettings(dt=dt, contact_preset=preset))
    try:
        engine.set_state(np.zeros(1), np.zeros(1))
        q, qd = [0.0], [0.0]
        for _ in range(round(DURATION / dt)):
            engine.step(np.array([TAU]))
            state = engine.get_state()
            q.append(float(state[0][0]))
            qd.append(float(state[1][0]))
        return np.array(q), np.array(qd), engine.settings_record()
    finally:
        engine.close()


@functools.cache
def _cached_run(engine_name, plant, dt, preset):
    return run(engine_name, plant, dt, preset)


def measures(engine_name, plants_pair, dt=DT, preset="rigid") -> dict:
    """The quantities of the limit strike (rad, N m, steps); see the module docstring."""
    free, kept = plants_pair
    q_free = _cached_run(engine_name, free, dt, "rigid")[0]
    q, qd, record = _cached_run(engine_name, kept, dt, preset)
    crossing, onset = int(np.argmax(q_free > UPPER)), int(np.argmax(q > UPPER))
    reference = free.reference()
    k = len(q) - 2  # the last step, at rest
    tau_c = (
        reference.mass_matrix(q[k : k + 1])[0, 0] * (qd[k + 1] - qd[k]) / dt
        + reference.bias(q[k : k + 1], qd[k : k + 1])[0]
        - TAU
    )
    statics = reference.bias(np.array([UPPER]), np.zeros(1))[0] - TAU
    return {
        "pre_contact": float(np.max(np.abs(q[:crossing] - q_free[:crossing]))),
        "crossing": crossing,
        "onset": onset,
        "peak_penetration": float(np.max(np.maximum(q - UPPER, LOWER - q))),
        "resting_offset": abs(q[-1] - UPPER),
        "tau_c": tau_c,
        "statics": statics,
        "rebound": float(-qd[onset:].min() / qd[onset - 1]),
        "record": record,
    }


@pytest.mark.parametrize("engine_name", ENGINES)
def test_before_contact_the_trajectory_is_the_free_one(engine_name, pendulums):
    m = measures(engine_name, pendulums)
    assert m["crossing"] > 200  # the free pendulum does cross the limit
    assert m["pre_contact"] <= 1e-12


@pytest.mark.parametrize("engine_name", ENGINES)
def test_contact_starts_within_one_step_of_the_free_crossing(engine_name, pendulums):
    m = measures(engine_name, pendulums)
    assert abs(m["onset"] - m["crossing"]) <= 1


@pytest.mark.parametrize("engine_name", ENGINES)
def test_resting_limit_torque_is_the_statics(engine_name, pendulums):
    m = measures(engine_name, pendulums)
    assert m["statics"] == pytest.approx(-2.648418, abs=1e-6)  # m g l sin(0.5) - 5 N m
    assert abs(m["tau_c"] - m["statics"]) <= 1e-4 * abs(m["statics"])


@pytest.mark.parametrize("engine_name", ENGINES)
def test_rigid_preset_rests_on_the_limit(engine_name, pendulums):
    assert measures(engine_name, pendulums)["resting_offset"] <= 1e-6


@pytest.mark.parametrize("engine_name", ENGINES)
def test_peak_penetration_shrinks_with_dt(engine_name, pendulums):
    coarse = measures(engine_name, pendulums, DT)["peak_penetration"]
    fine = measures(engine_name, pendulums, FINE_DT)["peak_penetration"]
    assert 0 < coarse < 1e-2
    assert fine <= 1.1 * coarse / 4


@pytest.mark.parametrize("engine_name", ENGINES)
@pytest.mark.parametrize("preset", ["rigid", "default"])
def test_every_limit_value_set_is_recorded(engine_name, preset, pendulums):
    record = measures(engine_name, pendulums, preset=preset)["record"]
    assert record["settings"]["contact_preset"] == preset
    limits = record["limits"]
    assert limits["contact_preset"] == preset
    assert [(j["joint"], j["range"]) for j in limits["joints"]] == [("joint1", [LOWER, UPPER])]
    text = " ".join(record["neutralised_defaults"])
    assert "joint limits kept" in text and f"{preset} preset" in text
    if engine_name == "mujoco":
        solref = [2 * DT, 1.0] if preset == "rigid" else [0.02, 1.0]  # the latter: MuJoCo's own default
        assert limits["joints"][0]["solref"] == pytest.approx(solref)
        assert f"jnt_solref {limits['joints'][0]['solref']}" in text
    else:
        assert ("erp 0.8" in text) == (preset == "rigid")


@pytest.mark.parametrize("engine_name", ENGINES)
def test_a_plant_without_kept_limits_is_untouched(engine_name, pendulums):
    free, kept = pendulums
    q, _, record = _cached_run(engine_name, free, DT, "rigid")
    assert q.max() > 1.0  # swings through where the limit would be
    assert "limits" not in record
    assert not any("limit" in line for line in record["neutralised_defaults"])


@pytest.mark.parametrize("engine_name", ENGINES)
def test_audit_sees_the_tree_model_beyond_the_limit(engine_name, pendulums):
    free, kept = pendulums
    q, qd, tau = np.array([0.7]), np.array([2.0]), np.array([TAU])  # 0.2 rad past the limit, moving into it
    expected = free.reference().forward_dynamics(q, qd, tau)
    engine = make_engine(engine_name, kept, EngineSettings(dt=DT))
    try:
        assert engine.forward_dynamics(q, qd, tau) == pytest.approx(expected, rel=1e-9)
        engine.set_state(q, qd)  # the limit still acts after the audit
        engine.step(tau)
        assert engine.get_state()[1][0] <= 0  # stopped (the free pendulum: 2.0055 rad/s)
    finally:
        engine.close()


# -- probes: each neutralisation switched off brings back what it removes


def test_probe_mujoco_default_solref_leaves_the_pendulum_sunk_into_the_limit(pendulums):
    default = measures("mujoco", pendulums, preset="default")
    rigid = measures("mujoco", pendulums, preset="rigid")
    assert default["resting_offset"] > 1e-4 > 1e-6 >= rigid["resting_offset"]  # 3.1e-4 against 3.2e-9 rad
    assert default["peak_penetration"] > 10 * rigid["peak_penetration"]  # 2.4e-2 against 1.7e-3 rad
    assert abs(default["tau_c"] - default["statics"]) > 1e-4 * abs(default["statics"])  # 5.1e-4 relative


def test_probe_mujoco_clamps_a_limit_time_constant_below_two_steps(pendulums):
    """Why the rigid solref is (2 dt, 1): asking for dt / 2 gives the very same trajectory."""
    free, kept = pendulums
    trajectories = []
    for time_constant in (2 * DT, DT / 2):
        engine = make_engine("mujoco", kept, EngineSettings(dt=DT))
        try:
            engine.model.jnt_solref[0] = (time_constant, 1.0)
            engine.set_state(np.zeros(1), np.zeros(1))
            engine.step(np.array([TAU]), n_steps=400)
            trajectories.append(engine.get_state()[0])
        finally:
            engine.close()
    assert trajectories[0][0] > UPPER - 1e-3  # at the limit
    assert np.array_equal(trajectories[0], trajectories[1])


@pytest.mark.parametrize("engine_name", ENGINES)
def test_the_engine_sets_the_limits_itself(engine_name, pendulums):
    """Limits from ``position_limits`` alone (an engine URDF without them) act as the URDF's do."""
    free, kept = pendulums
    q_urdf = _cached_run(engine_name, kept, DT, "rigid")[0]
    q_own = run(engine_name, _KeptLimits(free, [[LOWER, UPPER]]))[0]
    assert np.array_equal(q_own, q_urdf)


def test_probe_pybullet_max_joint_velocity_in_the_same_call_drops_the_limits(pendulums, monkeypatch):
    free, _ = pendulums
    kept = _KeptLimits(free, [[LOWER, UPPER]])  # no limit in the engine URDF: only the engine's call sets it

    def set_with_max_joint_velocity(self, link, lower, upper):
        pybullet.changeDynamics(
            self.body, link, maxJointVelocity=1e5, jointLowerLimit=lower, jointUpperLimit=upper,
            physicsClientId=self.client,
        )  # fmt: skip

    assert run("pybullet", kept)[0].max() - UPPER < 2e-3
    monkeypatch.setattr(PybulletEngine, "_set_joint_limits", set_with_max_joint_velocity)
    q = run("pybullet", kept)[0]
    assert q.max() - UPPER > 1.0  # the limit is gone: it swings through as the free pendulum does


def test_probe_pybullet_erp_moves_only_the_rebound(pendulums):
    """The rigid preset's erp 0.8 rests exactly on the limit; PyBullet's 0.2 rests one ulp past it and rebounds
    less (a band quantity); the peak penetration is the same (the last step's travel)."""
    default = measures("pybullet", pendulums, preset="default")
    rigid = measures("pybullet", pendulums, preset="rigid")
    assert rigid["rebound"] > 0.3 > 0.2 > default["rebound"]  # 0.41 against 0.10 of the impact speed
    assert rigid["peak_penetration"] == pytest.approx(default["peak_penetration"], rel=1e-12)
    assert rigid["resting_offset"] <= default["resting_offset"] <= 1e-15
