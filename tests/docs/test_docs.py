"""docs/experiments.md is what harness.spec.experiment.SCHEMA gives, and SCHEMA covers every key the parser accepts.

The parser checks every table against SCHEMA (harness.spec.experiment._check_table), so the keys it accepts are SCHEMA's
as long as (1) it refuses any other key, (2) it accepts each SCHEMA key, and (3) every key it reads from a table is
in SCHEMA; each is tested here, and the reference is compared with the committed file.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

from harness.spec import schema_doc
from harness.spec.experiment import SCHEMA, TABLES, ExperimentError, parse

REPO = Path(__file__).resolve().parents[2]
#: the modules that parse experiment files (harness/spec/)
EXPERIMENTS_SOURCES = sorted(
    p for p in (REPO / "harness" / "spec").glob("*.py") if p.name not in ("cases.py", "schema_doc.py")
)

MINIMAL = {
    "experiment": 'name = "docs_check"\nengines = ["mujoco"]',
    "tolerances": "",
    "scenario": 'name = "step"\nplant = "pendulum2"\ntarget = [0.3, 0.0]',
    "controller": 'label = "pd"\ntype = "pd"\nparams = { kp = 10.0, kd = 1.0 }',
}
HEADERS = {
    "experiment": "[experiment]",
    "tolerances": "[tolerances]",
    "scenario": "[[scenario]]",
    "controller": "[[controller]]",
}


def experiment_text(table: str | None = None, line: str = "") -> str:
    """A valid experiment file, with ``line`` added to (or replacing the same key of) ``table``."""
    parts = []
    for name, body in MINIMAL.items():
        lines = [entry for entry in body.splitlines() if entry]
        if name == table and line:
            key = line.split("=", 1)[0].strip()
            lines = [entry for entry in lines if entry.split("=", 1)[0].strip() != key] + [line]
        if lines or name == table:
            parts.append("\n".join([HEADERS[name], *lines]))
    return "\n\n".join(parts) + "\n"


def test_the_minimal_file_parses():
    parse(experiment_text(), source="docs-test")


def test_the_committed_reference_is_the_generated_one():
    committed = schema_doc.DEFAULT_PATH.read_text()
    assert committed == schema_doc.experiment_reference(), (
        "docs/experiments.md is out of date with harness.spec.experiment.SCHEMA: "
        "run `python -m harness.spec.schema_doc`"
    )


def test_the_reference_lists_every_key_with_its_type_unit_default_and_example():
    text = schema_doc.experiment_reference()
    for table, keys in SCHEMA.items():
        for key in keys:
            row = next(
                (line for line in text.splitlines() if line.startswith(f"| `{key.name}` | {key.type_names} |")), None
            )
            assert row is not None, f"{table}.{key.name} is not in the reference"
            if key.example:
                assert f"`{key.name} = " in row, (table, key.name)
            if key.required:
                assert "**required**" in row


@pytest.mark.parametrize("table", [t for t in TABLES if t in MINIMAL])
def test_a_key_outside_schema_is_refused(table):
    with pytest.raises(ExperimentError, match=f"unknown key {table}(\\[0\\])?.not_a_key; valid keys: "):
        parse(experiment_text(table, "not_a_key = 1"), source="docs-test")


def test_a_key_outside_schema_is_refused_in_a_scenarios_tolerances():
    with pytest.raises(ExperimentError, match=r"unknown key scenario\[0\].tolerances.q_max; valid keys: "):
        parse(experiment_text("scenario", "tolerances = { q_max = 1.0 }"), source="docs-test")


@pytest.mark.parametrize(
    "table, key",
    [(t, k) for t in TABLES if t in MINIMAL for k in SCHEMA[t]],
    ids=lambda v: v if isinstance(v, str) else v.name,
)
def test_every_schema_key_is_accepted_and_its_example_has_the_declared_type(table, key):
    if not key.example:
        pytest.skip(f"{table}.{key.name} has no example")
    value = tomllib.loads(f"v = {key.example}")["v"]
    assert isinstance(value, key.types) and (bool in key.types or not isinstance(value, bool)), (key.name, value)
    try:
        parse(experiment_text(table, f"{key.name} = {key.example}"), source="docs-test")
    except (
        ExperimentError
    ) as exc:  # the example may not fit the minimal file (a urdf that is not there): not a key error
        assert "unknown key" not in str(exc) and "should be" not in str(exc), str(exc)


#: variable names of harness/spec/experiment.py that hold a parsed table, and the SCHEMA table they hold
TABLE_VARIABLES = {
    "head": "experiment",
    "scenario": "scenario",
    "controller": "controller",
    "params": "controller.params",
}


def _keys_read() -> dict[str, set[str]]:
    """Variable -> the string keys experiments.py reads from it (x.get("k"), x["k"], "k" in x)."""
    found: dict[str, set[str]] = {}
    nodes = [node for path in EXPERIMENTS_SOURCES for node in ast.walk(ast.parse(path.read_text()))]
    for node in nodes:
        base = key = None
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr in ("get", "pop")
            and node.args
            and isinstance(node.args[0], ast.Constant)
        ):
            base, key = node.func.value, node.args[0].value
        elif isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant):
            base, key = node.value, node.slice.value
        elif (
            isinstance(node, ast.Compare)
            and isinstance(node.left, ast.Constant)
            and isinstance(node.ops[0], (ast.In, ast.NotIn))
        ):
            base, key = node.comparators[0], node.left.value
        if isinstance(base, ast.Name) and isinstance(key, str):
            found.setdefault(base.id, set()).add(key)
    return found


def test_every_key_the_parser_reads_from_a_table_is_in_schema():
    found = _keys_read()
    assert found.get("scenario") and found.get("controller"), (
        "the scan of harness/spec/experiment.py found no table reads"
    )
    assert found.get("data", set()) <= set(TABLES)
    for variable, table in TABLE_VARIABLES.items():
        if table not in SCHEMA:
            continue
        undocumented = found.get(variable, set()) - {key.name for key in SCHEMA[table]}
        assert not undocumented, (
            f"harness/spec/experiment.py reads {sorted(undocumented)} from {variable} ({table}), not in SCHEMA"
        )


def test_check_mode_reports_a_stale_file(tmp_path, capsys):
    stale = tmp_path / "experiments.md"
    stale.write_text("old\n")
    assert schema_doc.main([str(stale), "--check"]) == 1
    assert "run `python -m harness.spec.schema_doc`" in capsys.readouterr().err
    assert schema_doc.main([str(stale)]) == 0 and schema_doc.main([str(stale), "--check"]) == 0
