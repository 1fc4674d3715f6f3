"""simxval's harness: engines, the closed loop, comparisons, experiments, reports and the CLI.

Heavy parts (simulators, pandas, matplotlib) load on first use:

>>> import harness
>>> harness.engine_names()
['dart', 'drake', 'mujoco', 'pybullet']
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version
from typing import Any

try:
    __version__ = _version("simxval")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

# imported eagerly (it is light): the submodule harness.checks.audit would otherwise shadow the function
# as soon as anything imports it
from harness.checks.audit import AuditResult, audit  # noqa: E402
from harness.engines import (
    Engine,
    EngineError,
    EngineSettings,
    PhysicsError,
    UnsupportedFeatureError,
    engine_names,
    make_engine,
    register_engine,
)

#: The public API, loaded on first use: name -> "module:attribute". Everything the README, docs/ and examples/ use
#: is here; the modules behind it are internal and may move.
_LAZY = {
    # experiments: files -> cases -> runs -> verdicts -> report
    "load": "harness.spec.experiment:load",
    "parse": "harness.spec.experiment:parse",
    "Experiment": "harness.spec.experiment:Experiment",
    "ExperimentError": "harness.spec.experiment:ExperimentError",
    "CaseSpec": "harness.spec.cases:CaseSpec",
    "run_experiment": "harness.run.experiment:run_experiment",
    "RunSummary": "harness.run.experiment:RunSummary",
    "write_report": "harness.report.render:write_report",
    "replay": "harness.replay:replay",
    "converge": "harness.converge.study:converge",
    "Tolerances": "harness.verdict.metrics:Tolerances",
    # engines and their conformance kit
    "EngineBase": "harness.engines.base:EngineBase",
    "get_engine_class": "harness.engines:get_engine_class",
    "unregister_engine": "harness.engines:unregister_engine",
    "check_engine": "harness.checks.conformance:check_engine",
    "EngineConformance": "harness.checks.conformance:EngineConformance",
    # the closed loop and cross-validation
    "simulate": "harness.sim.loop:simulate",
    "simulate_batch": "harness.sim.batch:simulate_batch",
    "BatchCase": "harness.sim.batch:BatchCase",
    "Trajectory": "harness.sim.loop:Trajectory",
    "cross_validate": "harness.crossval:cross_validate",
    "CrossValidation": "harness.crossval:CrossValidation",
    "compare_trajectories": "harness.crossval:compare_trajectories",
    "TrajectoryDeviation": "harness.crossval:TrajectoryDeviation",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        module, _, attr = _LAZY[name].partition(":")
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'harness' has no attribute {name!r}")


__all__ = [
    "__version__",
    "AuditResult",
    "audit",
    "Engine",
    "EngineError",
    "EngineSettings",
    "PhysicsError",
    "UnsupportedFeatureError",
    "engine_names",
    "make_engine",
    "register_engine",
    *_LAZY,
]
