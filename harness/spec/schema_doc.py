"""``docs/experiments.md``, the experiment-file reference, generated from the parser's own tables so it cannot drift:
every key of :data:`harness.spec.schema.SCHEMA` (type, unit, default, example), the settings and options each
registered engine accepts in ``engine_settings``, and the constructor parameters of each registered controller
(what ``params`` and ``grid`` may name).

::

    python -m harness.spec.schema_doc           # (re)write docs/experiments.md
    python -m harness.spec.schema_doc --check   # exit 1, saying so, if the file differs from what SCHEMA gives

The test suite runs the check (tests/docs/test_docs.py), so a key added to SCHEMA without regenerating fails.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import re
import sys
from pathlib import Path

#: Where the reference lives in the source tree.
DEFAULT_PATH = Path(__file__).resolve().parents[2] / "docs" / "experiments.md"

_TABLE_HEADINGS = {
    "experiment": "`[experiment]`: the experiment as a whole (one table)",
    "tolerances": "`[tolerances]`: what decides a verdict (one table; a scenario's `tolerances` overrides it)",
    "scenario": "`[[scenario]]`: a plant, a step and the conditions of the run (one or more)",
    "controller": "`[[controller]]`: a controller and its parameters (one or more)",
}


def _cell(text: object) -> str:
    """Markdown table cell: pipes escaped, newlines folded."""
    return str(text).replace("|", "\\|").replace("\n", " ") if text not in (None, "") else ""


def _value(value: object) -> str:
    return "none" if value is None else str(value)


def _text(text: object) -> str:
    """A prose cell: also HTML's special characters as entities (``reports/<name>`` is not a tag)."""
    return _cell(text).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _heading(table: str) -> str:
    if table in _TABLE_HEADINGS:
        return _TABLE_HEADINGS[table]
    parent, _, child = table.partition(".")
    return f"`{child}` keys of a `[[{parent}]]` that the experiment resolves first (in `{child}` or `grid`)"


def _schema_section() -> list[str]:
    from harness.spec.schema import SCHEMA

    lines = []
    for table, keys in SCHEMA.items():
        lines += [
            f"## {_heading(table)}",
            "",
            "| key | type | unit | default | description | example |",
            "|---|---|---|---|---|---|",
        ]
        for key in keys:
            default = "**required**" if key.required else _cell(key.default) and f"`{_cell(key.default)}`"
            example = f"`{key.name} = {_cell(key.example)}`" if key.example else ""
            lines.append(
                f"| `{key.name}` | {key.type_names} | {_text(key.unit)} | {default} | {_text(key.doc)} | {example} |"
            )
        lines.append("")
    return lines


def _attribute_docs(cls: type) -> dict[str, str]:
    """name -> text of the ``Attributes:`` section of a Google-style class docstring."""
    doc = inspect.getdoc(cls) or ""
    if "Attributes:" not in doc:
        return {}
    out: dict[str, str] = {}
    current = None
    for line in doc.split("Attributes:", 1)[1].splitlines():
        match = re.match(r"^    (\w+(?:, \w+)*): (.*)$", line)
        if match:
            names, text = match.group(1).split(", "), match.group(2)
            current = names
            for name in names:
                out[name] = text
        elif current and line.startswith("        "):
            for name in current:
                out[name] += " " + line.strip()
        elif line.strip() and not line.startswith(" "):
            break
    return out


def _engine_section() -> list[str]:
    from harness.engines import EngineSettings, engine_names, get_engine_class

    docs = _attribute_docs(EngineSettings)
    lines = [
        "## `engine_settings` of a scenario",
        "",
        "One table of physics settings for every engine of the experiment: the `EngineSettings` fields below, "
        "and engine options named `<engine>_<option>` of the built-in engines (a plugin's engine documents its "
        "own), "
        "each acting on its engine only (an option of another engine of the experiment is ignored by the others; "
        "any other key is an error). `dt` is the scenario's own key.",
        "",
        "| setting | default | description |",
        "|---|---|---|",
    ]
    for spec in dataclasses.fields(EngineSettings):
        if spec.name in ("options", "dt"):
            continue
        default = spec.default if spec.default is not dataclasses.MISSING else spec.default_factory()
        lines.append(f"| `{spec.name}` | `{_cell(_value(default))}` | {_text(docs.get(spec.name, ''))} |")
    lines.append("")
    settings = EngineSettings()
    for engine in engine_names(include_reference=True, builtin_only=True):  # not what a test registered
        cls = get_engine_class(engine)
        lines += [f"### Options of engine `{engine}`", ""]
        if not cls.options:
            lines += ["None.", ""]
            continue
        lines += ["| option | default | description |", "|---|---|---|"]
        for name, option in cls.options.items():
            default = option.default_for(settings)
            shown = f"`{_cell(_value(default))}`" + (
                " (at dt = 1 ms; depends on the settings)" if callable(option.default) else ""
            )
            lines.append(f"| `{name}` | {shown} | {_text(option.doc)} |")
        lines.append("")
    return lines


def _controller_section() -> list[str]:
    import controllers

    lines = [
        "## Controller `type`s and their `params`",
        "",
        "`params` (and `grid`) name the constructor parameters of the controller `type` (with the resolved keys "
        "above); an unknown parameter is an error when the file is parsed. Units and shapes are in each class's "
        "docstring (the API reference).",
        "",
        "| type | class | parameters (default) | what it is |",
        "|---|---|---|---|",
    ]
    for name in controllers.controller_names():
        if not controllers._REGISTRY.is_builtin(name):  # a controller a test or a plugin registered
            continue
        cls = controllers.CONTROLLERS.get(name)
        parameters = [p for p in inspect.signature(cls.__init__).parameters.values() if p.name != "self"]
        shown = (
            ", ".join(
                f"`{p.name}`" + ("" if p.default is inspect.Parameter.empty else f" ({p.default!r})")
                for p in parameters
            )
            or "none"
        )
        summary = (inspect.getdoc(cls) or "").split("\n\n")[0].replace("\n", " ")
        lines.append(f"| `{name}` | `{cls.__module__}.{cls.__qualname__}` | {_cell(shown)} | {_text(summary)} |")
    lines.append("")
    return lines


def experiment_reference() -> str:
    """The Markdown text of docs/experiments.md."""
    from importlib import resources

    from harness.spec.experiment import experiment_names

    example_name = "quick" if "quick" in experiment_names() else experiment_names()[0]
    example = (resources.files("harness") / "experiment_files" / f"{example_name}.toml").read_text().strip()
    lines = [
        "<!-- generated by `python -m harness.spec.schema_doc` from harness.spec.schema.SCHEMA: do not edit -->",
        "",
        "# Experiment files",
        "",
        "An experiment is a TOML file that expands into cases: every scenario x every controller (x each point of "
        "its `grid`) x every setting listed as a grid (`torque_limits`, `noise_std`, `quantization`) x every seed "
        "x every engine. Cases that differ only in the engine form a group, and each group gets a verdict "
        "(engine-independent or not, and why). Run one with `simxval run FILE.toml` (or `simxval run NAME` for a "
        "built-in one: `simxval list`).",
        "",
        "Every key is checked when the file is parsed: an unknown key, a wrong type or an impossible value is a "
        "one-line error naming the file and the key. Paths are relative to the experiment file.",
        "",
        f"The built-in experiment `{example_name}` (`harness/experiment_files/{example_name}.toml`):",
        "",
        "```toml",
        example,
        "```",
        "",
        *_schema_section(),
        *_engine_section(),
        *_controller_section(),
    ]
    return "\n".join(lines).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m harness.spec.schema_doc", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "path", nargs="?", type=Path, default=DEFAULT_PATH, help="the file (default docs/experiments.md)"
    )
    parser.add_argument("--check", action="store_true", help="exit 1 if the file differs instead of writing it")
    args = parser.parse_args(argv)
    text = experiment_reference()
    if args.check:
        current = args.path.read_text() if args.path.is_file() else None
        if current != text:
            print(
                f"{args.path} is not what harness.spec.schema.SCHEMA gives; run "
                "`python -m harness.spec.schema_doc` "
                "and commit the result",
                file=sys.stderr,
            )
            return 1
        print(f"{args.path}: up to date")
        return 0
    args.path.parent.mkdir(parents=True, exist_ok=True)
    args.path.write_text(text)
    print(f"wrote {args.path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
