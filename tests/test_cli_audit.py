"""`simxval audit` and `simxval list` through harness.cli.main (the console-script entry point)."""

from __future__ import annotations

import csv
import io
import json

import pytest

import harness
import plants

AUDIT_KEYS = {"plant", "engine", "mass_rel_err", "bias_rel_err", "qdd_rel_err", "settings"}


@pytest.mark.engines
def test_audit_json(cli, tol):
    code, out, err = cli(["audit", "--plant", "pendulum1", "--format", "json", "--samples", "5"])
    assert code == 0, err
    rows = json.loads(out)
    assert [row["engine"] for row in rows] == harness.engine_names()
    for row in rows:
        assert AUDIT_KEYS <= set(row)
        assert row["plant"] == "pendulum1"
        assert row["mass_rel_err"] <= tol.AUDIT_MASS_REL
        assert row["bias_rel_err"] <= tol.AUDIT_BIAS_REL
        assert row["qdd_rel_err"] <= tol.AUDIT_QDD_REL
        assert row["settings"]["engine"] == row["engine"] and row["settings"]["neutralised_defaults"]


@pytest.mark.engines
def test_audit_csv(cli, engine_name):
    code, out, err = cli(["audit", "-p", "pendulum2", "-e", engine_name, "--format", "csv", "--samples", "2"])
    assert code == 0, err
    header = out.splitlines()[0]
    assert (
        header == "plant,engine,samples,seed,mass_rel_err,bias_rel_err,qdd_rel_err,constrained_qdd_rel_err,"
        "constraint_formulation_rel_err"
    )
    rows = list(csv.DictReader(io.StringIO(out)))
    assert len(rows) == 1 and rows[0]["plant"] == "pendulum2" and rows[0]["engine"] == engine_name
    assert rows[0]["samples"] == "2"


@pytest.mark.engines
def test_audit_table(cli):
    code, out, err = cli(["audit", "-p", "pendulum1", "-e", harness.engine_names()[0], "--samples", "1"])
    assert code == 0, err
    assert "pendulum1" in out and "mass_rel_err" in out


@pytest.mark.parametrize(
    "argv, kind, known",
    [
        (["audit", "--plant", "nope"], "plant", plants.names),
        (["audit", "--plant", "pendulum1", "--engine", "nope"], "engine", harness.engine_names),
    ],
    ids=["unknown_plant", "unknown_engine"],
)
def test_unknown_name_is_a_user_error(cli, argv, kind, known):
    code, out, err = cli(argv)
    assert code == 2
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert f"unknown {kind} 'nope'" in lines[0]
    for name in known():
        assert name in lines[0]


def test_list(cli):
    code, out, err = cli(["list"])
    assert code == 0, err
    assert "plants:" in out and "engines:" in out
    plant_block = out.split("plants:")[1].split("engines:")[0]
    for name in plants.names():
        assert name in plant_block
    listed = set()
    for line in out.split("engines:\n")[1].splitlines():
        if not line.startswith("  "):
            break  # the next section (controllers, ...)
        listed.add(line.split()[0])
    assert listed == set(harness.engines.engine_names(include_reference=True))
