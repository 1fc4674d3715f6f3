"""What the report reads of a run folder and how it facets it: the cases labelled (variant, setting, case label),
each scenario's panels, colours and line styles (:class:`_Scenario`), the stored trajectories (:class:`_Run`), the
joints shown and the pairwise deviation of two runs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Sequence

import numpy as np

from harness.report.style import (
    ENGINE_LINESTYLES,
    LINESTYLE_NAMES,
    _palette,
    drawn_variants,
    format_value,
    series_marker,
)
from harness.results.store import WITH_TRAJECTORY, RunFolder

#: Joints drawn per figure: every joint up to this many (a 7-joint arm shows all seven), else the ones with the
#: largest error, ties broken by the joint order (named in the caption).
MAX_JOINT_PANELS = 12


# ---------------------------------------------------------------------------------------------------------
# labels


def _json(text: Any) -> dict[str, Any]:
    return json.loads(text) if isinstance(text, str) and text else {}


def _variant(row) -> str:
    """The controller and what distinguishes its cases: label, gamma (resolved) and the grid point."""
    params, point = _json(row["params"]), _json(row["grid_point"])
    label = str(row["controller"])
    if "gamma" in params:
        label += f" γ={format_value(params['gamma'])}"
    for key, value in sorted(point.items()):
        if key not in ("gamma_fraction", "gamma"):
            label += f" {key}={format_value(value)}"
    return label


def _limits_label(value: Any) -> str:
    if isinstance(value, str) and value.startswith("["):
        value = format_value(json.loads(value))
    return {"none": "no torque limits", "plant": "torque limits (plant)"}.get(value, f"torque limits {value} N m")


def _setting(row, several_dt: bool = False) -> str:
    """The scenario's grid point a case belongs to: torque limits, noise, quantization, and the physics step when the
    scenario has a grid of them (``dt = [...]``)."""
    text = _limits_label(row["torque_limits"])
    if several_dt:
        text += f", dt {format_value(row['dt'])} s"
    if row.get("noise_std", 0):
        text += f", noise {format_value(row['noise_std'])} rad"
    if row.get("quantization", 0):
        text += f", quantization {format_value(row['quantization'])} rad"
    return text


def labelled(cases):
    """The cases table with the report's labels added: ``variant`` (controller and parameters), ``setting``
    (torque limits, noise, quantization, a dt grid's step) and ``case_label`` (the variant and, with several seeds,
    the seed)."""
    cases = cases.copy()
    cases["variant"] = [_variant(row) for _, row in cases.iterrows()]
    several_dt = {s: g["dt"].nunique() > 1 for s, g in cases.groupby("scenario")} if "dt" in cases else {}
    cases["setting"] = [_setting(row, several_dt.get(row["scenario"], False)) for _, row in cases.iterrows()]
    several_seeds = {s: g["seed"].nunique() > 1 for s, g in cases.groupby("scenario")}
    cases["case_label"] = [
        row["variant"] + (f", seed {int(row['seed'])}" if several_seeds[row["scenario"]] else "")
        for _, row in cases.iterrows()
    ]
    return cases


@dataclass
class _Scenario:
    """What the figures of one scenario share: its cases, their settings, labels, colours and styles."""

    name: str
    cases: Any  # DataFrame rows of this scenario
    settings: list[str]
    variants: list[str]  # one colour and marker each, in the sweep's order (controller, then grid point)
    colours: dict[str, Any]
    markers: dict[str, str]  # "" for the first eight variants (see harness.report.style.series_marker)
    controllers: list[str]
    styles: dict[str, int]  # controller -> index into ENGINE_LINESTYLES
    seeds: list[int]
    q_max_dev: float | None
    _controller_of: dict[str, str] | None = field(default=None, repr=False, compare=False)

    @property
    def drawn(self) -> list[str]:
        """The variants the figures draw (harness.report.style.drawn_variants)."""
        return drawn_variants(self.variants)

    def drawn_caption(self) -> str:
        """A caption sentence when not every variant is drawn, else ""."""
        if len(self.drawn) == len(self.variants):
            return ""
        return (
            f" {len(self.drawn)} of the {len(self.variants)} controller variants are drawn, evenly spaced in the "
            "sweep's order (the first and the last included); the sweep figure and the tables hold every case."
        )

    def style_of(self, variant: str) -> Any:
        """The line style of a variant: its controller's."""
        if self._controller_of is None:
            self._controller_of = dict(zip(self.cases["variant"], self.cases["controller"]))
        return ENGINE_LINESTYLES[self.styles[self._controller_of[variant]] % len(ENGINE_LINESTYLES)]

    @property
    def legend_labels(self) -> list[str]:
        """One per drawn variant, naming the seeds that share its colour."""
        if len(self.seeds) < 2:
            return list(self.drawn)
        seeds = ", ".join(str(s) for s in self.seeds)
        return [f"{variant} (seeds {seeds})" for variant in self.drawn]

    def seeds_caption(self) -> str:
        if len(self.seeds) < 2:
            return f"seed {self.seeds[0]}" if self.seeds else ""
        return f"the seeds ({', '.join(map(str, self.seeds))}) of a variant share its colour"

    def style_caption(self) -> str:
        parts = [f"{LINESTYLE_NAMES[self.styles[c] % len(LINESTYLE_NAMES)]} {c}" for c in self.controllers]
        return "line style = controller (" + ", ".join(parts) + ")"


def _grid_key(row) -> tuple:
    """A case's grid point as a sort key: numbers by value, anything else by its text, keys in name order."""
    point = _json(row["grid_point"])
    return tuple(
        (key, 0, float(v), "") if isinstance(v, (int, float)) and not isinstance(v, bool) else (key, 1, 0.0, str(v))
        for key, v in sorted(point.items())
    )


def scenario_tolerances(experiment: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """scenario -> its tolerances, as the experiment's record stores them (entries that are not tables left out)."""
    tolerances = experiment.get("scenario_tolerances")
    return {k: v for k, v in tolerances.items() if isinstance(v, dict)} if isinstance(tolerances, dict) else {}


def _scenario(cases, name: str, tolerances: dict[str, Any]) -> _Scenario:
    sub = cases[cases["scenario"] == name]
    controllers = list(dict.fromkeys(sub["controller"]))
    first_rows = sub.drop_duplicates("variant")
    order = sorted(
        range(len(first_rows)),
        key=lambda i: (controllers.index(first_rows["controller"].iloc[i]), _grid_key(first_rows.iloc[i]), i),
    )
    variants = [first_rows["variant"].iloc[i] for i in order]
    drawn = drawn_variants(variants)
    styled = drawn + [v for v in variants if v not in set(drawn)]  # the drawn ones get the first colours
    tol = (tolerances.get(name) or {}).get("q_max_dev")
    return _Scenario(
        name=name,
        cases=sub,
        settings=list(dict.fromkeys(sub["setting"])),
        variants=variants,
        colours=dict(zip(styled, _palette(len(styled)))),
        markers={v: series_marker(i) for i, v in enumerate(styled)},
        controllers=controllers,
        styles={c: i for i, c in enumerate(controllers)},
        seeds=sorted(int(x) for x in sub["seed"].unique()),
        q_max_dev=tol,
    )


# ---------------------------------------------------------------------------------------------------------
# stored runs


@dataclass
class _Run:
    """What the figures read of a stored case: t (K,) s, q and error (K, n) rad, joint names, status and, for a
    constrained plant, ||phi(q)|| (K,) (m or rad)."""

    t: np.ndarray
    q: np.ndarray
    error: np.ndarray
    joints: tuple[str, ...]
    status: str
    engine: str
    constraint_violation: np.ndarray | None = None
    #: deviations from other runs already computed (id of the other run -> deviation): the static and the
    #: interactive figures compare the same pairs
    compared: dict[int, Any] = field(default_factory=dict, repr=False, compare=False)


def _load(out: Path):
    """(the labelled cases table, case_id -> _Run of every case whose status has a trajectory). StoreError (one
    line) if a trajectory is missing, altered or unreadable: a figure never silently leaves out an engine."""
    folder = RunFolder(out)
    cases = labelled(folder.read_cases())
    return cases, load_runs(folder, cases)


def load_runs(folder: RunFolder, cases) -> dict[str, _Run]:
    """case_id -> _Run of every case of ``cases`` whose status has a trajectory: each file read once, only the
    columns the figures draw (the constraint violation only where the case has one)."""
    runs: dict[str, _Run] = {}
    constrained = (
        cases["max_constraint_violation"].notna()
        if "max_constraint_violation" in cases
        else np.zeros(len(cases), dtype=bool)
    )
    for case_id, status, engine, with_phi in zip(cases["case_id"], cases["status"], cases["engine"], constrained):
        if status not in WITH_TRAJECTORY:
            continue
        columns = ["t", "joint", "q", "error", *(["constraint_violation"] if with_phi else [])]
        frame = folder.load_trajectory(case_id, columns=columns)
        t = frame["t"].to_numpy()
        n = int(np.count_nonzero(t == t[0])) if len(t) else 0  # rows of the first tick: one per joint
        if not n:
            continue
        joints = tuple(frame["joint"].iloc[:n].tolist())
        runs[case_id] = _Run(
            t[::n],
            frame["q"].to_numpy().reshape(-1, n),
            frame["error"].to_numpy().reshape(-1, n),
            joints,
            status,
            engine,
            frame["constraint_violation"].to_numpy()[::n] if with_phi else None,
        )
    return runs


def _joints_shown(runs: Sequence[_Run]) -> tuple[list[int], str]:
    """Joint indices to draw (every joint up to MAX_JOINT_PANELS, else those with the largest |error|, a tie
    going to the earlier joint) and a caption fragment naming them."""
    joints = runs[0].joints
    if len(joints) <= MAX_JOINT_PANELS:
        return list(range(len(joints))), "rows = joints"
    worst = np.zeros(len(joints))
    for run in runs:
        worst = np.maximum(worst, np.nanmax(np.abs(run.error), axis=0))
    shown = sorted(int(i) for i in np.argsort(-worst, kind="stable")[:MAX_JOINT_PANELS])
    return shown, (
        f"rows = the {MAX_JOINT_PANELS} of {len(joints)} joints with the largest error "
        f"({', '.join(joints[i] for i in shown)})"
    )


def _groups(sub, runs: dict[str, _Run]) -> list[tuple[Any, dict[str, _Run]]]:
    """(first row, engine -> run) per case group of ``sub`` that has runs."""
    out = []
    for _, group in sub.groupby("group_id", sort=False):
        by_engine = {row["engine"]: runs[row["case_id"]] for _, row in group.iterrows() if row["case_id"] in runs}
        if by_engine:
            out.append((group.iloc[0], by_engine))
    return out


def _pair_deviation(a: _Run, b: _Run):
    from harness.verdict.deviation import compare_trajectories

    as_trajectory = lambda run: SimpleNamespace(t=run.t, q=run.q, joints=run.joints, engine=run.engine)  # noqa: E731
    return compare_trajectories(as_trajectory(a), as_trajectory(b), "q")


def _deviations(sub, runs: dict[str, _Run], pairs: Sequence[tuple[str, str]]):
    """(first row of the case group, pair index, (a, b), deviation) for every case group of ``sub`` and every engine
    pair (a, b) of ``pairs`` whose two runs the group has and that share at least one compared tick."""
    for first, by_engine in _groups(sub, runs):
        for r, (a, b) in enumerate(pairs):
            if a not in by_engine or b not in by_engine:
                continue
            run_a, run_b = by_engine[a], by_engine[b]
            dev = run_a.compared.get(id(run_b))
            if dev is None:
                dev = run_a.compared[id(run_b)] = _pair_deviation(run_a, run_b)
            if dev.rows_compared:
                yield first, r, (a, b), dev
