"""The report: Markdown and HTML with tables (pandas), static figures (matplotlib) and an interactive view of
the trajectories (Plotly, offline), from stored results only.

``write_report(out_dir)`` reads ``cases.parquet``, ``verdicts.parquet``, ``audit.json``, ``model_check.json``,
the experiment's record and the per-case trajectories, so a report can be regenerated without rerunning
anything. It writes ``report.md``, ``report.html`` (no script: every name in it is the user's text, escaped),
``interactive.html`` (the same trajectories to zoom, hover and toggle; plotly.js is inlined, so it needs no
network), one PNG per figure and scenario, and ``tables/*.csv``.

How the figures scale to sweeps: each scenario gets its own figures; inside one, the panels are the
scenario's *settings* (torque limits, noise, quantization: columns) and the joints or the engine pairs
(rows); each *case label* (controller, its parameters and, with several seeds, the seed) has one colour from
a colour-blind-safe palette (Okabe-Ito up to eight, viridis beyond) and each controller one line style; the
captions say which is which, from the data.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from dataclasses import dataclass
from html import escape
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Sequence

import numpy as np

from harness.results.store import (
    AUDIT_FILE,
    CONVERGE_FOLDER,
    FIGURE_FILES,
    INTERACTIVE_FILE,
    MODEL_CHECK_FILE,
    REPORT_FILES,
    REPORT_HTML,
    REPORT_MD,
    TABLES_FOLDER,
    VERDICTS_TABLE,
    WITH_TRAJECTORY,
    RunFolder,
    is_regular_file,
    read_json,
)
from harness.spec.experiment import safe_name

#: Metrics shown in the engines-as-columns table, with their units ("" when the metric is a label).
TABLE_METRICS = {
    "iae": "rad s",
    "final_error": "rad",
    "tracking": "",
    "overshoot_pct": "%",
    "rise_time": "s",
    "settling_time": "s",
    "peak_torque": "N m",
    "rms_torque": "N m",
    "time_saturated": "s",
    "max_constraint_violation": "m or rad",
}

#: Okabe & Ito's colour-blind-safe palette (Color Universal Design), black last.
OKABE_ITO = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000")
#: Line styles told apart in print and by colour-blind readers: one per engine, engine pair or controller.
ENGINE_LINESTYLES = ("-", "--", ":", "-.", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 3)), (0, (8, 2)))
_STYLE_NAMES = ("solid", "dashed", "dotted", "dash-dot", "dash-dot-dot", "sparse dots", "long dashes")
_PLOTLY_DASHES = ("solid", "dash", "dot", "dashdot", "longdashdot", "longdash")
#: Joints drawn per figure: every joint up to this many, else the ones with the largest error (named).
MAX_JOINT_PANELS = 6
#: Samples per line in the interactive view (a stride for trajectories, the max over each bin for deviations).
INTERACTIVE_POINTS = 400
#: Samples per line in the PNGs (a 4-inch panel at 110 dpi is 440 pixels wide).
PNG_POINTS = 1200
#: Deviations are drawn down to this floor (rad): identical runs would otherwise vanish from a log axis.
DEVIATION_FLOOR = 1e-17


# ---------------------------------------------------------------------------------------------------------
# labels


def format_value(value: Any) -> str:
    """A parameter for a label or a table cell: numbers to 3 significant digits, lists and nested lists (per-joint
    and matrix gains) element by element, anything else as text."""
    if isinstance(value, bool) or value is None:
        return str(value)
    if isinstance(value, (int, float, np.integer, np.floating)):
        value = float(value)
        if math.isnan(value):
            return "-"
        return f"{value:.3g}"
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}={format_value(v)}" for k, v in value.items()) + "}"
    return str(value)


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


def _setting(row) -> str:
    """The scenario's grid point a case belongs to: torque limits, noise, quantization."""
    text = _limits_label(row["torque_limits"])
    if row.get("noise_std", 0):
        text += f", noise {format_value(row['noise_std'])} rad"
    if row.get("quantization", 0):
        text += f", quantization {format_value(row['quantization'])} rad"
    return text


def _palette(count: int) -> list[Any]:
    """``count`` colours: Okabe-Ito while it lasts, else evenly spaced viridis (perceptually uniform, readable with
    colour-vision deficiencies), its pale yellow end left out."""
    if count <= len(OKABE_ITO):
        return list(OKABE_ITO[:count])
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    return [cmap(0.92 * i / (count - 1)) for i in range(count)]


def _hex(colour: Any) -> str:
    from matplotlib.colors import to_hex

    return to_hex(colour)


@dataclass
class _Scenario:
    """What the figures of one scenario share: its cases, their settings, labels, colours and styles."""

    name: str
    cases: Any  # DataFrame rows of this scenario
    settings: list[str]
    variants: list[str]  # one colour each
    colours: dict[str, Any]
    controllers: list[str]
    styles: dict[str, int]  # controller -> index into ENGINE_LINESTYLES
    seeds: list[int]
    q_max_dev: float | None

    def style_of(self, variant: str) -> Any:
        controller = self.cases.loc[self.cases["variant"] == variant, "controller"].iloc[0]
        return ENGINE_LINESTYLES[self.styles[controller] % len(ENGINE_LINESTYLES)]

    @property
    def legend_labels(self) -> list[str]:
        """One per variant, naming the seeds that share its colour."""
        if len(self.seeds) < 2:
            return list(self.variants)
        seeds = ", ".join(str(s) for s in self.seeds)
        return [f"{variant} (seeds {seeds})" for variant in self.variants]

    def seeds_caption(self) -> str:
        if len(self.seeds) < 2:
            return f"seed {self.seeds[0]}" if self.seeds else ""
        return f"the seeds ({', '.join(map(str, self.seeds))}) of a variant share its colour"

    def style_caption(self) -> str:
        parts = [f"{_STYLE_NAMES[self.styles[c] % len(_STYLE_NAMES)]} {c}" for c in self.controllers]
        return "line style = controller (" + ", ".join(parts) + ")"


def _scenario(cases, name: str, tolerances: dict[str, Any]) -> _Scenario:
    sub = cases[cases["scenario"] == name]
    variants = list(dict.fromkeys(sub["variant"]))
    controllers = list(dict.fromkeys(sub["controller"]))
    tol = (tolerances.get(name) or {}).get("q_max_dev")
    return _Scenario(
        name=name,
        cases=sub,
        settings=list(dict.fromkeys(sub["setting"])),
        variants=variants,
        colours=dict(zip(variants, _palette(len(variants)))),
        controllers=controllers,
        styles={c: i for i, c in enumerate(controllers)},
        seeds=sorted(int(x) for x in sub["seed"].unique()),
        q_max_dev=tol,
    )


# ---------------------------------------------------------------------------------------------------------
# stored runs


@dataclass
class _Run:
    """What the figures read of a stored case: t (K,) s, q and error (K, n) rad, joint names, status."""

    t: np.ndarray
    q: np.ndarray
    error: np.ndarray
    joints: tuple[str, ...]
    status: str
    engine: str


def labelled(cases):
    """The cases table with the report's labels added: ``variant`` (controller and parameters), ``setting``
    (torque limits, noise, quantization) and ``case_label`` (the variant and, with several seeds, the seed)."""
    cases = cases.copy()
    cases["variant"] = [_variant(row) for _, row in cases.iterrows()]
    cases["setting"] = [_setting(row) for _, row in cases.iterrows()]
    several_seeds = {s: g["seed"].nunique() > 1 for s, g in cases.groupby("scenario")}
    cases["case_label"] = [
        row["variant"] + (f", seed {int(row['seed'])}" if several_seeds[row["scenario"]] else "")
        for _, row in cases.iterrows()
    ]
    return cases


def _load(out: Path):
    """(the labelled cases table, case_id -> _Run of every case whose status has a trajectory). StoreError (one
    line) if a trajectory is missing, altered or unreadable: a figure never silently leaves out an engine."""
    folder = RunFolder(out)
    cases = labelled(folder.read_cases())
    runs: dict[str, _Run] = {}
    for case_id, status, engine in zip(cases["case_id"], cases["status"], cases["engine"]):
        if status not in WITH_TRAJECTORY:
            continue
        frame = folder.load_trajectory(case_id, columns=["t", "joint", "q", "error"])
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
        )
    return cases, runs


def _joints_shown(runs: Sequence[_Run]) -> tuple[list[int], str]:
    """Joint indices to draw (every joint up to MAX_JOINT_PANELS, else those with the largest |error|) and a
    caption fragment naming them."""
    joints = runs[0].joints
    if len(joints) <= MAX_JOINT_PANELS:
        return list(range(len(joints))), "rows = joints"
    worst = np.zeros(len(joints))
    for run in runs:
        worst = np.maximum(worst, np.nanmax(np.abs(run.error), axis=0))
    shown = sorted(int(i) for i in np.argsort(-worst)[:MAX_JOINT_PANELS])
    return shown, (
        f"rows = the {MAX_JOINT_PANELS} of {len(joints)} joints with the largest error "
        f"({', '.join(joints[i] for i in shown)})"
    )


def _figure(width: float, height: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def _save(fig, out: Path, pattern: str, scenario: str) -> Path:
    """The figure as ``out/<pattern with the scenario's safe name>`` (a PNG), through RunFolder.write_file."""
    return RunFolder(out).write_file(
        pattern.format(safe_name(scenario)), lambda tmp: fig.savefig(tmp, dpi=110, format="png")
    )


_GLYPHS: frozenset[int] | None = None


def _font_glyphs() -> frozenset[int]:
    """The code points the figures' fonts can draw (matplotlib's default sans-serif family with its fallbacks)."""
    global _GLYPHS
    if _GLYPHS is None:
        from matplotlib import font_manager
        from matplotlib.ft2font import FT2Font

        props = font_manager.FontProperties()
        try:  # the fonts matplotlib falls back through, in order (matplotlib >= 3.6)
            paths = font_manager.fontManager._find_fonts_by_props(props)
        except Exception:
            paths = [font_manager.findfont(props)]
        glyphs: set[int] = set()
        for path in paths:
            try:
                glyphs.update(FT2Font(str(path)).get_charmap())
            except (OSError, RuntimeError, ValueError):
                continue
        _GLYPHS = frozenset(glyphs)
    return _GLYPHS


def _drawable(text: Any) -> str:
    """Figure text as matplotlib draws it without a warning: characters its fonts lack (say CJK in a joint name)
    become "?", and "$" is escaped so a user's name is never parsed as mathtext. Tables and captions keep the
    original text."""
    glyphs = _font_glyphs()
    drawn = (ch == "\n" or (ch.isprintable() and ord(ch) in glyphs) for ch in str(text))
    return "".join("\\$" if ch == "$" else ch if ok else "?" for ch, ok in zip(str(text), drawn))


def _legend(fig, handles, labels, title: str) -> None:
    """The figure's legend inside the canvas, below the panels (constrained layout keeps room for it)."""
    if not labels:
        return
    columns = max(1, min(len(labels), int(fig.get_figwidth() // 3.2) or 1))
    fig.legend(
        handles,
        [_drawable(label) for label in labels],
        loc="outside lower center",
        ncols=columns,
        fontsize=8,
        title=_drawable(title),
        title_fontsize=8,
        frameon=False,
    )


def _decades(ax) -> None:
    """A log axis with a tick every few decades and no minor ticks (hundreds of minor ticks per panel made a
    24-panel figure take half a minute to lay out)."""
    from matplotlib.ticker import LogLocator, NullLocator

    ax.yaxis.set_major_locator(LogLocator(base=10, numticks=6))
    ax.yaxis.set_minor_locator(NullLocator())
    ax.grid(True, which="major", alpha=0.3)


def _variant_handles(scenario: _Scenario):
    from matplotlib.lines import Line2D

    return [
        Line2D([], [], color=scenario.colours[v], linestyle=scenario.style_of(v), linewidth=1.6)
        for v in scenario.variants
    ]


def _thinned(t: np.ndarray, values: np.ndarray, points: int) -> tuple[np.ndarray, np.ndarray]:
    """Every k-th sample so that about ``points`` remain (smooth responses lose nothing visible)."""
    stride = max(1, math.ceil(len(t) / points))
    return t[::stride], values[::stride]


# ---------------------------------------------------------------------------------------------------------
# figures


@dataclass(frozen=True)
class FigureOut:
    """A figure written to ``path``, its title and its caption (from the data); ``figure`` is the matplotlib Figure."""

    title: str
    path: Path
    caption: str
    figure: Any = None


def figure_step_responses(out: Path, scenario: _Scenario, runs: dict[str, _Run]) -> FigureOut | None:
    """Error q_j - q_ref_j over time: rows = joints, columns = settings; every engine drawn."""
    sub = scenario.cases[scenario.cases["case_id"].isin(runs)]
    if sub.empty:
        return None
    shown, rows_caption = _joints_shown([runs[c] for c in sub["case_id"]])
    joints = runs[sub.iloc[0]["case_id"]].joints
    columns = len(scenario.settings)
    fig = _figure(max(4.4 * columns, 6.5), 2.1 * len(shown) + 1.2 + 0.22 * math.ceil(len(scenario.variants) / 3))
    axes = fig.subplots(len(shown), columns, sharex=True, squeeze=False)
    diverged = False
    for _, row in sub.iterrows():
        run = runs[row["case_id"]]
        c = scenario.settings.index(row["setting"])
        colour, style = scenario.colours[row["variant"]], scenario.style_of(row["variant"])
        t, error = _thinned(run.t, run.error, PNG_POINTS)
        for r, j in enumerate(shown):
            ax = axes[r][c]
            ax.plot(t, error[:, j], color=colour, linestyle=style, linewidth=1.3)
            if run.status != "ok" and len(run.t):
                diverged = True
                ax.plot(run.t[-1], run.error[-1, j], marker="x", color=colour, markersize=7)
    for r, j in enumerate(shown):
        for c, setting in enumerate(scenario.settings):
            ax = axes[r][c]
            ax.axhline(0.0, color="grey", linewidth=0.6)
            ax.grid(True, alpha=0.3)
            if r == 0:
                ax.set_title(_drawable(setting), fontsize=9)
            if c == 0:
                ax.set_ylabel(_drawable(f"{joints[j]}: q - q_ref (rad)"), fontsize=8)
            if r == len(shown) - 1:
                ax.set_xlabel("time (s)")
    engines = sorted(sub["engine"].unique())
    _legend(fig, _variant_handles(scenario), scenario.legend_labels, "controller and parameters")
    fig.suptitle(_drawable(f"{scenario.name}: step response on every engine ({', '.join(engines)})"), fontsize=10)
    caption = (
        f"{scenario.name}: the error q - q_ref of each joint over time; {rows_caption}, columns = settings. "
        f"Colour = controller and parameters (legend; {scenario.seeds_caption()}); {scenario.style_caption()}. "
        "Every engine "
        f"({', '.join(engines)}) is drawn in the same colour and style, so the lines coincide where the engines "
        "agree: the cross-engine deviation figure shows the differences."
        + (" x marks where a run diverged." if diverged else "")
    )
    path = _save(fig, out, FIGURE_FILES[0], scenario.name)
    return FigureOut(f"Step responses: {scenario.name}", path, caption, fig)


def _groups(sub, runs: dict[str, _Run]) -> list[tuple[Any, dict[str, _Run]]]:
    """(first row, engine -> run) per case group of ``sub`` that has runs."""
    out = []
    for _, group in sub.groupby("group_id", sort=False):
        by_engine = {row["engine"]: runs[row["case_id"]] for _, row in group.iterrows() if row["case_id"] in runs}
        if by_engine:
            out.append((group.iloc[0], by_engine))
    return out


def _pair_deviation(a: _Run, b: _Run):
    from harness.crossval import compare_trajectories

    as_trajectory = lambda run: SimpleNamespace(t=run.t, q=run.q, joints=run.joints, engine=run.engine)  # noqa: E731
    return compare_trajectories(as_trajectory(a), as_trajectory(b), "q")


def figure_deviation(out: Path, scenario: _Scenario, runs: dict[str, _Run]) -> FigureOut | None:
    """max over joints |q_a - q_b| over time: rows = engine pairs, columns = settings; one line per case group."""
    sub = scenario.cases[scenario.cases["case_id"].isin(runs)]
    engines = sorted(sub["engine"].unique())
    if len(engines) < 2:
        return None
    pairs = list(itertools.combinations(engines, 2))
    columns = len(scenario.settings)
    fig = _figure(max(4.4 * columns, 6.5), 1.9 * len(pairs) + 1.2 + 0.22 * math.ceil(len(scenario.variants) / 3))
    axes = fig.subplots(len(pairs), columns, sharex=True, sharey=True, squeeze=False)
    axes[0][0].set_yscale("log")  # once: shared by every panel (semilogy per line re-sets the scale each time)
    worst = {(p, s): (0.0, "") for p in pairs for s in scenario.settings}
    for first, by_engine in _groups(sub, runs):
        c = scenario.settings.index(first["setting"])
        colour, style = scenario.colours[first["variant"]], scenario.style_of(first["variant"])
        for r, (a, b) in enumerate(pairs):
            if a not in by_engine or b not in by_engine:
                continue
            dev = _pair_deviation(by_engine[a], by_engine[b])
            if not dev.rows_compared:
                continue
            t, peaks = _binned_max(dev.t, np.maximum(dev.over_time, DEVIATION_FLOOR), PNG_POINTS)
            axes[r][c].plot(t, peaks, color=colour, linestyle=style, linewidth=1.1)
            key = ((a, b), first["setting"])
            if dev.max_abs >= worst[key][0]:
                worst[key] = (dev.max_abs, dev.worst_joint)
    for r, pair in enumerate(pairs):
        for c, setting in enumerate(scenario.settings):
            ax = axes[r][c]
            value, joint = worst[(pair, setting)]
            head = f"{setting}\n" if r == 0 else ""
            ax.set_title(
                _drawable(f"{head}{pair[0]} vs {pair[1]}: worst {value:.2g} rad" + (f" ({joint})" if joint else "")),
                fontsize=8,
            )
            if scenario.q_max_dev is not None:
                ax.axhline(scenario.q_max_dev, color="black", linewidth=0.8, linestyle=(0, (4, 2)))
            _decades(ax)
            if c == 0:
                ax.set_ylabel("max_j |q_a - q_b| (rad)", fontsize=8)
            if r == len(pairs) - 1:
                ax.set_xlabel("time (s)")
    _legend(fig, _variant_handles(scenario), scenario.legend_labels, "controller and parameters")
    fig.suptitle(_drawable(f"{scenario.name}: cross-engine deviation, every pair of {', '.join(engines)}"), fontsize=10)
    tolerance = (
        f" The dashed black line is the scenario's q_max_dev = {scenario.q_max_dev:.3g} rad."
        if scenario.q_max_dev is not None
        else ""
    )
    caption = (
        f"{scenario.name}: the largest deviation over joints, max_j |q_a - q_b| (rad, log scale; drawn down to "
        f"{DEVIATION_FLOOR:g} rad, which means identical), for every engine pair (rows; each panel's title names "
        f"its worst deviation and joint) and setting (columns). Colour = controller and parameters (legend; "
        f"{scenario.seeds_caption()}); {scenario.style_caption()}. Each line is drawn through the maximum of every "
        f"short interval, so no peak is lost. Runs that diverged are compared up to the divergence.{tolerance}"
    )
    path = _save(fig, out, FIGURE_FILES[1], scenario.name)
    return FigureOut(f"Cross-engine deviation: {scenario.name}", path, caption, fig)


def figure_constraints(out: Path, scenario: _Scenario) -> FigureOut | None:
    """||phi(q)|| over time: one panel per case label and setting, one line per engine."""
    folder = RunFolder(out)
    sub = scenario.cases
    if "max_constraint_violation" not in sub or sub["max_constraint_violation"].isna().all():
        return None
    panels = list(dict.fromkeys(zip(sub["case_label"], sub["setting"])))
    engines = sorted(sub["engine"].unique())
    colours = {e: OKABE_ITO[i % len(OKABE_ITO)] for i, e in enumerate(engines)}
    columns = min(len(panels), 4)
    rows = math.ceil(len(panels) / columns)
    fig = _figure(max(4.2 * columns, 6.5), 2.8 * rows + 1.0)
    axes = fig.subplots(rows, columns, sharey=True, squeeze=False)
    axes[0][0].set_yscale("log")
    several_settings = len(scenario.settings) > 1
    for k, (label, setting) in enumerate(panels):
        ax = axes[k // columns][k % columns]
        for _, row in sub[(sub["case_label"] == label) & (sub["setting"] == setting)].iterrows():
            if row["status"] not in WITH_TRAJECTORY:
                continue
            frame = folder.load_trajectory(row["case_id"], columns=["t", "joint", "constraint_violation"])
            first = frame.drop_duplicates("t")
            i = engines.index(row["engine"])
            ax.plot(
                first["t"],
                np.maximum(first["constraint_violation"], DEVIATION_FLOOR),
                color=colours[row["engine"]],
                linestyle=ENGINE_LINESTYLES[i % len(ENGINE_LINESTYLES)],
                linewidth=1.2,
            )
        ax.set_title(_drawable(label + (f"\n{setting}" if several_settings else "")), fontsize=8)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("||phi(q)|| (m or rad)" if k % columns == 0 else "")
        _decades(ax)
    for k in range(len(panels), rows * columns):
        axes[k // columns][k % columns].set_visible(False)
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color=colours[e], linestyle=ENGINE_LINESTYLES[i % len(ENGINE_LINESTYLES)])
        for i, e in enumerate(engines)
    ]
    _legend(fig, handles, engines, "engine")
    fig.suptitle(_drawable(f"{scenario.name}: constraint violation per engine"), fontsize=10)
    caption = (
        f"{scenario.name}: the constraint violation ||phi(q)|| over time (log scale), one panel per controller, "
        "parameters and seed; colour and line style = engine (legend)."
    )
    path = _save(fig, out, FIGURE_FILES[2], scenario.name)
    return FigureOut(f"Constraint violation: {scenario.name}", path, caption, fig)


# ---------------------------------------------------------------------------------------------------------
# the interactive view


def _strided(values: np.ndarray) -> tuple[np.ndarray, int]:
    stride = max(1, math.ceil(len(values) / INTERACTIVE_POINTS))
    return values[::stride], stride


def _binned_max(t: np.ndarray, values: np.ndarray, points: int = INTERACTIVE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(bin start times, max over each bin) for about ``points`` bins: a peak survives the down-sampling."""
    width = max(1, math.ceil(len(values) / points))
    cut = len(values) // width * width
    peaks = values[:cut].reshape(-1, width).max(axis=1)
    starts = t[:cut:width]
    if cut < len(values):
        peaks, starts = np.append(peaks, values[cut:].max()), np.append(starts, t[cut])
    return starts, peaks


def interactive_figures(scenario: _Scenario, runs: dict[str, _Run]) -> list[tuple[str, Any]]:
    """(title, plotly Figure) pairs for one scenario: the trajectories (rows = joints, columns = settings, one
    legend entry per case label and engine) and the pairwise deviations (rows = engine pairs)."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    sub = scenario.cases[scenario.cases["case_id"].isin(runs)]
    if sub.empty:
        return []
    shown, _ = _joints_shown([runs[c] for c in sub["case_id"]])
    joints = runs[sub.iloc[0]["case_id"]].joints
    engines = sorted(sub["engine"].unique())
    settings = scenario.settings
    text = lambda value: escape(str(value))  # noqa: E731 - Plotly renders a few HTML tags in text: user names stay text
    titles = [text(s) for s in settings] + [""] * (len(shown) - 1) * len(settings)
    fig = make_subplots(
        rows=len(shown),
        cols=len(settings),
        shared_xaxes=True,
        subplot_titles=titles,
        vertical_spacing=0.06,
        horizontal_spacing=0.05,
    )
    seen, traces, rows, cols = set(), [], [], []
    for _, row in sub.iterrows():
        run = runs[row["case_id"]]
        group = f"{row['case_label']} | {row['engine']}"
        colour = _hex(scenario.colours[row["variant"]])
        dash = _PLOTLY_DASHES[engines.index(row["engine"]) % len(_PLOTLY_DASHES)]
        for r, j in enumerate(shown):
            values, stride = _strided(run.error[:, j])
            traces.append(
                go.Scatter(
                    y=values.astype(np.float32),
                    x0=float(run.t[0]),
                    dx=float(run.t[stride] - run.t[0]) if len(run.t) > stride else 1.0,
                    mode="lines",
                    line={"color": colour, "dash": dash, "width": 1.4},
                    name=text(group),
                    legendgroup=text(group),
                    showlegend=group not in seen,
                    hovertemplate=f"{text(group)}<br>{text(row['setting'])}<br>{text(joints[j])}"
                    "<br>t = %{x:.4g} s<br>q - q_ref = %{y:.4g} rad<extra></extra>",
                )
            )
            rows.append(r + 1)
            cols.append(settings.index(row["setting"]) + 1)
            seen.add(group)
    fig.add_traces(traces, rows=rows, cols=cols)
    for r, j in enumerate(shown):
        fig.update_yaxes(title_text=text(f"{joints[j]}: q - q_ref (rad)"), row=r + 1, col=1)
    fig.update_xaxes(title_text="time (s)", row=len(shown), col=None)
    fig.update_layout(
        height=260 * len(shown) + 160,
        template="plotly_white",
        legend={"font": {"size": 10}},
        title={
            "text": text(
                f"{scenario.name}: error q - q_ref (colour = case, dash = engine: "
                + ", ".join(f"{_PLOTLY_DASHES[i % len(_PLOTLY_DASHES)]} {e}" for i, e in enumerate(engines))
                + ")"
            )
        },
    )
    out = [(f"{scenario.name}: trajectories", fig)]
    if len(engines) < 2:
        return out
    pairs = list(itertools.combinations(engines, 2))
    dev_fig = make_subplots(
        rows=len(pairs),
        cols=len(settings),
        shared_xaxes=True,
        shared_yaxes=True,
        subplot_titles=[text(s) for s in settings] + [""] * (len(pairs) - 1) * len(settings),
        vertical_spacing=0.05,
        horizontal_spacing=0.04,
    )
    seen, traces, rows, cols = set(), [], [], []
    for first, by_engine in _groups(sub, runs):
        label = first["case_label"]
        colour = _hex(scenario.colours[first["variant"]])
        for r, (a, b) in enumerate(pairs):
            if a not in by_engine or b not in by_engine:
                continue
            dev = _pair_deviation(by_engine[a], by_engine[b])
            if not dev.rows_compared:
                continue
            starts, peaks = _binned_max(dev.t, np.maximum(dev.over_time, DEVIATION_FLOOR))
            traces.append(
                go.Scatter(
                    x=starts.astype(np.float32),
                    y=peaks.astype(np.float32),
                    mode="lines",
                    line={"color": colour, "width": 1.2},
                    name=text(label),
                    legendgroup=text(label),
                    showlegend=label not in seen,
                    hovertemplate=f"{text(label)}<br>{text(a)} vs {text(b)}<br>t = %{{x:.4g}} s"
                    "<br>max_j |q_a - q_b| = %{y:.3g} rad<extra></extra>",
                )
            )
            rows.append(r + 1)
            cols.append(settings.index(first["setting"]) + 1)
            seen.add(label)
    if traces:
        dev_fig.add_traces(traces, rows=rows, cols=cols)
    dev_fig.update_yaxes(type="log", exponentformat="e")
    for r, (a, b) in enumerate(pairs):  # the pair names the row (titles per panel overlap once there are settings)
        dev_fig.update_yaxes(title_text=text(f"{a} vs {b} (rad)"), title_font={"size": 11}, row=r + 1, col=1)
    dev_fig.update_xaxes(title_text="time (s)", row=len(pairs), col=None)
    dev_fig.update_layout(
        height=200 * len(pairs) + 160,
        template="plotly_white",
        legend={"font": {"size": 10}},
        title={"text": text(f"{scenario.name}: max over joints |q_a - q_b| (rad), the max of each plotted interval")},
    )
    out.append((f"{scenario.name}: cross-engine deviation", dev_fig))
    return out


def _script_json(fig) -> str:
    """The figure as JSON that is safe inside <script>: no '<', '>' or '&' left (JSON string escapes instead)."""
    import plotly.io as pio

    return pio.to_json(fig, validate=False).replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def write_interactive(out: Path, title: str, figures: list[tuple[str, Any]]) -> Path | None:
    """interactive.html: every figure, with plotly.js inlined (no network at view time), fixed element ids (the
    file is reproducible)."""
    if not figures:
        return None
    from plotly.offline import get_plotlyjs

    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>{escape(title)}: interactive view</title>",
        "<style>body{font-family:sans-serif;margin:1em 2em;color:#222}</style>",
        "<script>",
        get_plotlyjs(),
        "</script></head><body>",
        f"<h1>{escape(title)}: interactive view</h1>",
        "<p>Zoom with the mouse, hover for values, click a legend entry to hide it, double-click to show it alone. "
        "Lines are down-sampled to about {} points (deviations: the maximum of each interval). The static figures "
        "and the tables are in <a href='report.html'>report.html</a>.</p>".format(INTERACTIVE_POINTS),
    ]
    for i, (heading, fig) in enumerate(figures):
        parts += [
            f"<h2>{escape(heading)}</h2>",
            f"<div id='figure-{i}'></div>",
            f"<script>(function(){{var f={_script_json(fig)};Plotly.newPlot('figure-{i}',f.data,f.layout,"
            "{responsive:true,displaylogo:false});})();</script>",
        ]
    parts.append("</body></html>")
    return RunFolder(out).write_text(INTERACTIVE_FILE, "\n".join(parts))


# ---------------------------------------------------------------------------------------------------------
# tables


def tables(out: Path, cases) -> dict[str, Any]:
    """The report's tables as DataFrames: audit, model check, metrics (engines as columns), verdicts, statuses."""
    import pandas as pd

    result: dict[str, Any] = {}
    audit_rows = read_json(out / AUDIT_FILE)
    if isinstance(audit_rows, list) and audit_rows and all(isinstance(row, dict) for row in audit_rows):
        audit = pd.DataFrame(audit_rows)
        keep = [
            c
            for c in (
                "plant",
                "engine",
                "mass_rel_err",
                "bias_rel_err",
                "qdd_rel_err",
                "constrained_qdd_rel_err",
                "constraint_formulation_rel_err",
                "error",
            )
            if c in audit
        ]
        result["audit"] = audit[keep]
    checks = read_json(out / MODEL_CHECK_FILE)
    if isinstance(checks, list) and checks and all(isinstance(row, dict) for row in checks):
        frame = pd.DataFrame(checks)
        columns = [c for c in ("plant", "engine", "ok", "mass_rel_err", "bias_rel_err", "qdd_rel_err") if c in frame]
        result["model_check"] = frame[columns]
    index = ["scenario", "variant", "setting", "seed"]
    metrics = [m for m in TABLE_METRICS if m in cases and not cases[m].isna().all()]
    if metrics:
        long = cases.melt(id_vars=[*index, "engine"], value_vars=metrics, var_name="metric")
        long["metric"] = [f"{m} ({TABLE_METRICS[m]})" if TABLE_METRICS[m] else m for m in long["metric"]]
        long["value"] = long["value"].astype(object)
        wide = long.pivot_table(
            index=[*index, "metric"], columns="engine", values="value", aggfunc="first", sort=False, dropna=False
        )
        wide.columns.name = None
        result["metrics"] = wide.reset_index()
    if metrics and is_regular_file(out / VERDICTS_TABLE):
        verdicts = RunFolder(out).read_table(VERDICTS_TABLE)
        if not verdicts.empty and "group_id" in verdicts:
            labels = cases.drop_duplicates("group_id").set_index("group_id")
            verdicts["variant"] = [labels["variant"].get(g, "") for g in verdicts["group_id"]]
            verdicts["setting"] = [labels["setting"].get(g, "") for g in verdicts["group_id"]]
            verdicts = verdicts.rename(columns={"reasons": "decided by"})
            shown = [
                "scenario",
                "variant",
                "setting",
                "seed",
                "verdict",
                "outcome",
                "expected",
                "decided by",
                "statuses",
                "worst_pair",
                "worst_q_dev",
                "q_tolerance",
                "samples",
            ]  # outcome, expected and samples are absent from verdicts stored before they existed
            result["verdicts"] = verdicts[[c for c in shown if c in verdicts.columns]]
    result["status"] = cases.groupby(["engine", "status"]).size().unstack(fill_value=0).reset_index()
    return result


def _provenance(out: Path, cases) -> dict[str, Any]:
    info: dict[str, Any] = {"engines": {}}
    for engine, group in cases.groupby("engine"):
        for case_id in group["case_id"]:
            record = RunFolder(out).load_record(case_id)
            if record and "settings" in record:
                info["engines"][engine] = record["settings"]["engine"]
                info.setdefault("provenance", record.get("provenance"))
                break
    info["seeds"] = sorted(int(s) for s in cases["seed"].unique())
    info["execution"] = _execution(out, cases)
    return info


def _execution(out: Path, cases) -> dict[str, Any]:
    """Which loop ran the cases (``settings.loop.batch`` of each case.json): per path ("vectorised": a controller's
    batch form in ``harness.simulate_batch``; "per-case": its scalar form, in a batch or alone through
    ``harness.simulate``) the number of cases, and the batch sizes seen."""
    paths: dict[str, int] = {}
    sizes: set[int] = set()
    folder = RunFolder(out)
    for case_id in cases["case_id"]:
        record = folder.load_record(case_id)
        batch = ((record or {}).get("settings") or {}).get("loop", {}).get("batch")
        if not isinstance(batch, dict):
            paths["not run"] = paths.get("not run", 0) + 1
            continue
        paths[str(batch.get("path"))] = paths.get(str(batch.get("path")), 0) + 1
        sizes.add(int(batch.get("size", 1)))
    return {"cases_by_path": dict(sorted(paths.items())), "batch_sizes": sorted(sizes)}


def _fmt(value: Any) -> str:
    if isinstance(value, (float, np.floating)):
        return format_value(value)
    if isinstance(value, (list, tuple, np.ndarray)):
        return format_value(value)
    return str(value)


# ---------------------------------------------------------------------------------------------------------
# the report


_SECTIONS = [
    (
        "Verdicts",
        "Each row is a group of cases that differ only in the engine (its controller, parameters, setting and "
        "seed). *verdict* is engine-independent when every engine that ran agrees within the tolerances, "
        "engine-dependent when there is evidence of a disagreement (a status, a divergence time, a trajectory or a "
        "metric), and unknown when the group could not be judged (a result missing, unreadable, or from an engine that "
        "does not hold the reference model). *decided by* gives the rules that decided, in order: which deviation or "
        "metric was compared with which tolerance, and whether a relative spread or an absolute floor let a metric "
        "pass. *worst_q_dev* is the largest pairwise max |q_a - q_b| over the run (rad), *q_tolerance* the scenario's "
        "q_max_dev, *samples* the time samples compared. *outcome* is what the controller did, whether or not the "
        "engines agree (tracked, not_tracking, diverged, or mixed when the engines differ), *expected* what the "
        "experiment declared (empty if nothing).",
        "verdicts",
    ),
    (
        "Model check",
        "Before any case ran, each engine's own M(q), bias and q'' at 4 random states against Pinocchio "
        "(relative errors). An engine that fails (ok = False) does not hold the reference model: its cases have status "
        "model_mismatch and are not compared.",
        "model_check",
    ),
    ("Metrics per engine", "One row per case group and metric, engines as columns.", "metrics"),
    (
        "Model audit",
        "Worst relative error over 20 random states of each engine's mass matrix, bias forces and forward "
        "dynamics against Pinocchio. For constrained plants, *constrained_qdd_rel_err* compares the motion part (the "
        "M-orthogonal projection onto Ker J) of one constrained step's acceleration with eq. 32; "
        "*constraint_formulation_rel_err* the whole acceleration, which differs because DART and PyBullet enforce the "
        "constraint at the velocity level, MuJoCo softly at the acceleration level (reported, not judged).",
        "audit",
    ),
    (
        "Time-step convergence",
        "Each engine's max |q - q_reference| (rad) against Pinocchio integrated by DOP853, at dt, "
        "dt/2, ...: *order* is the observed order of convergence, *numerical* the gap at the coarsest dt, "
        "*residual* the "
        "Richardson-extrapolated gap at dt -> 0 (two finest levels) and *residual_romberg* the extrapolation over all "
        "levels: what is left there is a modelling difference, not a numerical one.",
        "convergence",
    ),
    (
        "Cross-engine gap, numerical vs modelling",
        "Gap between engine pairs at the coarsest dt and extrapolated to dt -> 0 (rad).",
        "convergence_pairs",
    ),
    ("Case status", "Cases per engine and status.", "status"),
]

_STYLE = (
    "<style>body{font-family:sans-serif;max-width:1300px;margin:2em auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;font-size:12px;margin:1em 0}td,th{border:1px solid #ccc;padding:3px 6px;"
    "text-align:left;vertical-align:top}th{background:#f0f0f0}"
    "img{max-width:100%;border:1px solid #ddd}figure{margin:1em 0}figcaption{font-size:13px;color:#444;"
    "max-width:70em}code{background:#f4f4f4;padding:1px 3px}</style>"
)


def write_report(out_dir: str | Path) -> Path:
    """Write report.md, report.html, interactive.html, the figures and tables/*.csv into ``out_dir`` (and remove
    those an earlier report wrote that this one does not); return report.md.

    StoreError (one line) if a stored trajectory a figure needs is missing, altered or unreadable (no engine is
    left out silently), or if a file cannot be written (a symbolic link in its place or on the way to it, a
    read-only folder, a folder where the file goes). ``simxval report`` checks the trajectories and recompares
    before it calls this (see harness.cli.report_cmd)."""
    import pandas as pd

    out = Path(out_dir)
    folder = RunFolder(out)
    folder.refuse_links(REPORT_FILES)  # before anything is written
    cases, runs = _load(out)
    experiment = folder.experiment_info() or {}
    tolerances = experiment.get("scenario_tolerances")
    tolerances = {k: v for k, v in tolerances.items() if isinstance(v, dict)} if isinstance(tolerances, dict) else {}
    figures: list[FigureOut] = []
    interactive: list[tuple[str, Any]] = []
    for name in dict.fromkeys(cases["scenario"]):
        scenario = _scenario(cases, name, tolerances)
        for made in (
            figure_step_responses(out, scenario, runs),
            figure_deviation(out, scenario, runs),
            figure_constraints(out, scenario),
        ):
            if made is not None:
                figures.append(dataclasses.replace(made, figure=None))  # written: let matplotlib free it
        interactive += interactive_figures(scenario, runs)
    tabs = tables(out, cases)
    converge_dir = out / CONVERGE_FOLDER
    study = read_json(converge_dir / "converge.json")
    if isinstance(study, dict) and isinstance(study.get("engines"), list):
        keep = ["engine", "integrator", "status", "order", "residual", "residual_romberg", "numerical"]
        rows = pd.DataFrame(study["engines"])
        tabs["convergence"] = rows[[c for c in keep if c in rows]]
        if study.get("pairs"):
            tabs["convergence_pairs"] = pd.DataFrame(study["pairs"])
        if is_regular_file(converge_dir / "converge.png"):
            label = (study.get("case") if isinstance(study.get("case"), dict) else {}).get("label", "")
            figures.append(
                FigureOut(
                    f"Time-step convergence: {label}".rstrip(": "),
                    converge_dir / "converge.png",
                    "Each engine's gap to the continuous reference against the time step (log-log).",
                )
            )
    written = [figure.path for figure in figures]
    for key, frame in tabs.items():
        written.append(folder.write_file(f"{TABLES_FOLDER}/{key}.csv", lambda tmp, f=frame: f.to_csv(tmp, index=False)))
    prov = _provenance(out, cases)
    name = experiment.get("name", out.name)
    interactive_path = write_interactive(out, f"simxval report: {name}", interactive)

    n_ok = int((cases["status"] == "ok").sum())
    verdicts = tabs.get("verdicts")
    counts = {} if verdicts is None else verdicts["verdict"].value_counts().to_dict()
    n_groups = 0 if verdicts is None else len(verdicts)
    summary = (
        f"{len(cases)} cases ({n_ok} ok, {len(cases) - n_ok} not ok) on {cases['engine'].nunique()} engines; "
        f"{counts.get('engine-independent', 0)} of {n_groups} case groups engine-independent within tolerance, "
        f"{counts.get('engine-dependent', 0)} engine-dependent, {counts.get('unknown', 0)} unknown "
        "(could not be compared)."
    )
    mismatched = cases[cases["status"] == "model_mismatch"]
    if not mismatched.empty:
        pairs = sorted(set(zip(mismatched["plant"], mismatched["engine"])))
        summary += (
            " Not compared because the engine does not hold the reference model: "
            + ", ".join(f"{plant} on {engine}" for plant, engine in pairs)
            + " (see the model check)."
        )
    link_text = "Interactive view of the trajectories and deviations (zoom, hover, toggle; works offline)"

    md = [
        f"# simxval report: {_md(name)}",
        "",
        _md(experiment.get("description", "")),
        "",
        f"**Summary.** {_md(summary)}",
        "",
    ]
    html = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>simxval report: {escape(name)}</title>",
        _STYLE,
        "</head><body>",
        f"<h1>simxval report: {escape(name)}</h1>",
        f"<p>{escape(experiment.get('description', ''))}</p><p><b>Summary.</b> {escape(summary)}</p>",
    ]
    if interactive_path is not None:
        md += [f"[{link_text}]({INTERACTIVE_FILE})", ""]
        html.append(f"<p><a href='{INTERACTIVE_FILE}'>{escape(link_text)}</a></p>")
    for figure in figures:
        rel = figure.path.relative_to(out).as_posix()
        md += [f"## {_md(figure.title)}", "", f"![{_md(figure.title)}]({rel})", "", f"*{_md(figure.caption)}*", ""]
        html += [
            f"<h2>{escape(figure.title)}</h2>",
            "<figure>",
            f"<img src='{escape(rel)}' alt='{escape(figure.title)}'>",
            f"<figcaption>{escape(figure.caption)}</figcaption></figure>",
        ]
    for title, text, key in _SECTIONS:
        if key not in tabs:
            continue
        frame = tabs[key]
        safe = frame.map(lambda v: _md(_fmt(v)) if isinstance(v, (str, list, tuple)) else v)
        md += [
            f"## {title}",
            "",
            text,
            "",
            safe.to_markdown(index=False, floatfmt=".3g"),
            "",
            f"CSV: `tables/{key}.csv`",
            "",
        ]
        # escape="html": scenario names, labels and messages are the user's text (fixed ids: a reproducible file)
        styler = (
            frame.style.format(_fmt, escape="html").format_index(escape="html", axis=1).hide(axis="index").set_uuid(key)
        )
        numeric = list(frame.select_dtypes("number").columns)
        if numeric:
            styler = styler.set_properties(subset=numeric, **{"text-align": "right"})
        if key == "verdicts":
            colours = {
                "engine-independent": "background-color:#e6f4e6",
                "engine-dependent": "background-color:#fbe3e3",
                "unknown": "background-color:#fff3cd",
            }
            styler = styler.map(lambda v, colours=colours: colours.get(v, ""), subset=["verdict"])
            styler = styler.set_properties(subset=["decided by"], **{"text-align": "left", "min-width": "28em"})
        html += [
            f"<h2>{escape(title)}</h2>",
            f"<p>{escape(text)}</p>",
            styler.to_html(),
            f"<p>CSV: <code>tables/{key}.csv</code></p>",
        ]
    md += ["## Provenance", "", "```json", json.dumps(prov, indent=2, default=str), "```", ""]
    html += ["<h2>Provenance</h2>", f"<pre>{escape(json.dumps(prov, indent=2, default=str))}</pre>", "</body></html>"]
    written.append(folder.write_text(REPORT_HTML, "\n".join(html)))
    report_md = folder.write_text(REPORT_MD, "\n".join(md))
    if interactive_path is not None:
        written.append(interactive_path)
    folder.remove_unlisted(REPORT_FILES, [*written, report_md])
    return report_md


def _md(text: Any) -> str:
    """User text for Markdown: HTML characters as entities (a Markdown viewer may render raw HTML) and table
    pipes escaped."""
    return escape(str(text), quote=False).replace("|", "\\|")
