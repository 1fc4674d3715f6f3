"""Real arms end to end on every engine: the predicted stability window of the model-free gain confirmed at both
ends, the Kinova Jaco2 of example-robot-data tracking from an experiment file with package_dirs, and per-joint and
matrix gains through `simxval run` and `simxval report` without false warnings.

The window runs use a small step (0.02 rad on every joint, so the loop stays linear to 1e-3 of the step),
control_dt = 2 ms over dt = 1 ms physics steps (so the zero-order hold spans two steps and the ideal and
finite-difference estimators differ), and the settling requirement of the lower end: within 10 % of the step from
2.5 s on (controllers.gamma_window(settling_time=2.5, reduction=0.1)). Measured on every engine (peak error over
2.5 .. 2.8 s over the band, at 0.9 / 1.1 x low): pendulum3 1.18-1.23 / 0.76 (scalar), 1.38 / 0.71 (inertia); kinova
2.2 / 0.37 (inertia); each the linear prediction to 3 digits. At 0.95 x high a 1 s run ends within 4-20 % of the
step; at 1.05 x high it grows past the step (to 6-20 x it) or diverges.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import controllers
import harness
import plants
from controllers import GammaWarning, ModelFree, closed_loop
from harness.run.runner import gamma_warnings, run_experiment
from harness.spec.experiment import load, parse
from harness.verdict.metrics import Tracking, tracking_metrics
from plants.builtin import example_robot_data_dir

ENGINES = harness.engine_names(builtin_only=True)
KP, KD = 25.0, 10.0
DT, CONTROL_DT = 1e-3, 2e-3  # s
STEP = 0.02  # rad, on every joint
SETTLING, REDUCTION, TAIL = 2.5, 0.1, 0.3  # s, fraction of the step, s of run after the settling time
HIGH_RUN = 1.0  # s
#: At 0.95 x high a 1 s run ends below this fraction of the step [0.20 pendulum3 scalar-ideal .. 0.04 kinova].
CONVERGED = 0.25

WINDOWS = [
    (plant, shape, estimator)
    for plant, shapes in (("pendulum3", (None, "inertia")), ("kinova", ("inertia",)))
    for shape in shapes
    for estimator in ("ideal", "finite_difference")
]


def _id(value):
    return "scalar" if value is None else str(value)


def _run(plant: plants.Plant, gamma, estimator: str, duration: float, engine: str) -> harness.Trajectory:
    """A step of STEP rad on every joint to plant.q0, from rest with u0 = g(q0), on ``engine``."""
    target = np.asarray(plant.q0)
    q0 = target - STEP
    start = plant.with_(q0=tuple(q0))  # the estimator is primed with the start position
    controller = ModelFree(gamma, KP, KD, estimator=estimator, u0=plant.reference().gravity(q0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GammaWarning)
        return harness.simulate(
            start, engine, controller, q_ref=target, duration=duration, dt=DT, control_dt=CONTROL_DT
        )


def _loop(plant, shape, estimator):
    return closed_loop(plant, CONTROL_DT, kp=KP, kd=KD, estimator=estimator, shape=shape, dt=DT)


@pytest.fixture(scope="module", params=WINDOWS, ids=lambda w: "-".join(map(_id, w)))
def window(request):
    name, shape, estimator = request.param
    plant = plants.get(name)
    loop = _loop(plant, shape, estimator)
    low, high = loop.window(SETTLING, REDUCTION, step=np.full(plant.n, STEP))
    return plant, loop, estimator, low, high


@pytest.mark.parametrize("engine", ENGINES)
def test_the_lower_end_is_where_the_engines_start_to_settle(window, engine):
    plant, loop, estimator, low, _ = window
    tracking = Tracking(error=REDUCTION * STEP, time=SETTLING)
    slow = _run(plant, loop.gain(0.9 * low), estimator, SETTLING + TAIL, engine)
    fast = _run(plant, loop.gain(1.1 * low), estimator, SETTLING + TAIL, engine)
    assert slow.status == fast.status == "ok"
    assert tracking_metrics(slow, tracking)["tracked"] == 0.0, "0.9 x low settled"
    assert tracking_metrics(fast, tracking)["tracked"] == 1.0, "1.1 x low did not settle"


@pytest.mark.parametrize("engine", ENGINES)
def test_the_upper_end_is_where_the_engines_stop_converging(window, engine):
    plant, loop, estimator, _, high = window
    below = _run(plant, loop.gain(0.95 * high), estimator, HIGH_RUN, engine)
    above = _run(plant, loop.gain(1.05 * high), estimator, HIGH_RUN, engine)
    assert below.status == "ok" and np.abs(below.q[-1] - below.q_ref[-1]).max() < CONVERGED * STEP
    assert above.status == "diverged" or np.abs(above.q[-1] - above.q_ref[-1]).max() > STEP


@pytest.mark.parametrize("estimator", ["ideal", "finite_difference"])
def test_the_kinova_has_no_scalar_window_and_the_engines_agree(estimator):
    kinova = plants.get("kinova")
    loop = _loop(kinova, None, estimator)
    with pytest.raises(controllers.ControllerError, match="no gain of this shape is stable"):
        loop.upper()
    s, rho = loop._scan()
    least_unstable = float(s[np.argmin(rho)])  # rho = 1.0034 (ideal), 1.0018 (finite differences) per 2 ms
    assert rho.min() > 1.0
    for engine in ENGINES:
        run = _run(kinova, least_unstable, estimator, 2.0, engine)  # predicted: 6.6 x (2.5 x) the step at 2 s
        error = np.abs(run.q - run.q_ref).max(axis=1)
        assert run.status == "diverged" or error[-1] > STEP, engine  # the step grows instead of shrinking


# ---- the Kinova from an experiment file


KINOVA_URDF = """
[experiment]
name = "kinova_urdf"
engines = {engines}

[tolerances]
q_max_dev = 1e-8

[[scenario]]
name = "step"
urdf = "{urdf}"
package_dirs = ["{share}"]
q0 = {q0}
target = {target}
duration = 3.0
dt = 1e-3
tracking_error = 1e-4
tracking_time = 2.5

[[controller]]
label = "model_free"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0, estimator = "finite_difference", gamma_shape = "inertia", gamma = "best", \
           u0 = "gravity" }}
"""


def test_the_kinova_urdf_with_package_dirs_tracks_on_every_engine(tmp_path):
    import pandas as pd

    share = example_robot_data_dir()
    builtin = load("kinova")
    scenario = builtin.scenarios[0]
    kinova = plants.get("kinova")
    text = KINOVA_URDF.format(
        engines=json.dumps(ENGINES),
        urdf=share / "example-robot-data/robots/kinova_description/robots/kinova.urdf",
        share=share,
        q0=json.dumps(list(kinova.q0)),
        target=json.dumps(scenario["target"]),
    )
    experiment = parse(text, source="kinova_urdf.toml", base_dir=tmp_path)
    cases = experiment.cases()
    assert not gamma_warnings(cases, experiment.plants())
    summary = run_experiment(experiment, tmp_path / "out", executor="serial", progress=False, report=False)
    assert summary.statuses == {"ok": len(ENGINES)}
    table = pd.read_parquet(tmp_path / "out" / "cases.parquet")
    # measured 3.0e-6 rad after 3 s (in the band from 2.2 s on)
    assert (table["final_error"] <= 1e-4).all(), table["final_error"].tolist()
    assert set(table["tracking"]) == {"tracked"}
    assert json.loads(table["model_knowledge"].iloc[0]).keys() == {"gamma", "u0"}
    verdicts = pd.read_parquet(tmp_path / "out" / "verdicts.parquet")
    assert verdicts["engine_independent"].all() and (verdicts["worst_q_dev"] <= 1e-8).all()  # measured 1.1e-15 rad
    # the gain is the best of the inertia shape at the target, the same as the built-in file's plant = "kinova"
    gamma = np.asarray(cases[0].controller.params["gamma"])
    expected = closed_loop(
        kinova, 1e-3, kp=KP, kd=KD, estimator="finite_difference", shape="inertia", q=scenario["target"]
    )
    assert np.allclose(gamma, expected.gain(expected.best()), rtol=1e-9)


def test_the_builtin_kinova_experiment_resolves_the_model_free_gain():
    experiment = load("kinova")
    cases = experiment.cases(experiment.engines[:1])
    model_free = [c for c in cases if c.controller.type == "model_free"]
    assert {c.controller.grid_point["estimator"] for c in model_free} == {"finite_difference", "ideal"}
    kinova = plants.get("kinova")
    for case in model_free:
        params = case.controller.params
        assert np.allclose(params["u0"], kinova.reference().gravity(np.asarray(kinova.q0)), rtol=0, atol=1e-12)
        assert len(params["gamma"]) == 6 and "gamma_shape" not in params
        assert set(case.controller.model_knowledge) == {"gamma", "u0"}
    assert not gamma_warnings(cases, experiment.plants())


# ---- per-joint and matrix gains through a run


GAINS = """
[experiment]
name = "gains"
engines = {engines}

[[scenario]]
name = "step"
plant = "pendulum2"
target = [0.3, 0.0]
duration = 1.5
tracking_error = 1e-2

[[controller]]
label = "per_joint"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0, gamma = [90.0, 12.0] }}

[[controller]]
label = "matrix"
type = "model_free"
params = {{ kp = 25.0, kd = 10.0, gamma = [[90.0, 10.0], [10.0, 12.0]] }}
"""


def test_per_joint_and_matrix_gains_run_and_report_without_a_false_warning(tmp_path, cli):
    import pandas as pd

    path = tmp_path / "gains.toml"
    path.write_text(GAINS.format(engines=json.dumps(ENGINES)))
    experiment = load(path)
    plant = plants.get("pendulum2")
    bound = controllers.gamma_bound(plant, 1e-3)
    # about the best inertia-shaped gain (129.8 x diag M = [71.5, 8.7]): rho 0.9962 (per-joint) and 0.9961 (matrix),
    # while 90 is 3 x the scalar gamma_bound the old check compared max(gamma) with, warning for both
    assert 90.0 > 3 * bound
    assert gamma_warnings(experiment.cases(), experiment.plants()) == []
    code, out, err = cli(["run", path, "--out", tmp_path / "out", "--executor", "serial", "--no-progress"])
    assert code == 0 and "warning" not in err and "error" not in err, (out, err)
    assert f"ok {2 * len(ENGINES)}" in out and "2/2 groups engine-independent" in out, out
    table = pd.read_parquet(tmp_path / "out" / "cases.parquet")
    assert set(table["tracking"]) == {"tracked"}
    stored = {row["controller"]: json.loads(row["params"])["gamma"] for _, row in table.iterrows()}
    assert stored == {"per_joint": [90.0, 12.0], "matrix": [[90.0, 10.0], [10.0, 12.0]]}
    (tmp_path / "out" / "report.md").unlink()
    code, out, err = cli(["report", tmp_path / "out"])
    assert code == 0 and (tmp_path / "out" / "report.md").is_file(), (out, err)


def test_a_gain_above_its_window_still_warns():
    text = GAINS.format(engines=json.dumps(ENGINES)).replace("gamma = [90.0, 12.0]", "gamma = [900.0, 120.0]")
    experiment = parse(text, source="gains.toml")
    lines = gamma_warnings(experiment.cases(), experiment.plants())
    assert len(lines) == 1 and lines[0].startswith("step/per_joint: gamma = [900.0, 120.0] exceeds the stability bound")


def test_stable_but_not_tracking_shows_as_such(tmp_path):
    import pandas as pd

    # pendulum2, 0.3 rad step, 3 s, tracked = within 1e-3 rad from 2.4 s on (the defaults). Predicted settling of the
    # linearised loop: 9.9 s at 0.05 x gamma_bound (stable: rho = 0.99957), 1.9 s at 0.5 x
    text = GAINS.format(engines=json.dumps(ENGINES[:1]))
    for old, new in (
        ("duration = 1.5\ntracking_error = 1e-2", "duration = 3.0"),
        ("gamma = [90.0, 12.0]", "gamma_fraction = 0.05"),
        ("gamma = [[90.0, 10.0], [10.0, 12.0]]", "gamma_fraction = 0.5"),
    ):
        text = text.replace(old, new)
    experiment = parse(text, source="gains.toml")
    run_experiment(experiment, tmp_path, executor="serial", progress=False, report=False)
    table = pd.read_parquet(tmp_path / "cases.parquet").set_index("controller")
    assert table.loc["per_joint", "status"] == "ok" and table.loc["per_joint", "tracking"] == "not tracking"
    assert table.loc["matrix", "status"] == "ok" and table.loc["matrix", "tracking"] == "tracked"
    assert table.loc["matrix", "tracking_deadline"] == pytest.approx(2.4)
    assert table.loc["matrix", "tracking_band"] == 1e-3
