"""Drake's continuous mode in the convergence study: its rows are offered by default, converge with their
integrators' orders, and extrapolate to the continuous Pinocchio reference."""

from __future__ import annotations

import pytest

from harness.converge.study import NOMINAL_ORDER, converge, default_engines

pytest.importorskip("pydrake")

pytestmark = pytest.mark.engines

#: the paper's Fig. 1 computed-torque case, shortened to 0.3 s; levels dt = 1, 0.5, 0.25 ms
CASE = "paper:fig1:computed_torque:0"


def test_drake_rows_are_offered():
    assert {"drake", "drake:rk3", "drake:implicit_euler"} <= set(default_engines())
    assert NOMINAL_ORDER["rk3"] == 3.0 and NOMINAL_ORDER["implicit_euler"] == 1.0


@pytest.fixture(scope="module")
def study():
    return converge(
        CASE,
        engines=["drake", "drake:rk3", "drake:implicit_euler"],
        dt=1e-3,
        levels=3,
        duration=0.3,
        reference_check=False,
    )


def test_rk3_converges_with_order_three_to_the_reference(study):
    row = study.row("drake:rk3")
    # measured: errors 2.1e-9, 2.7e-10, 3.4e-11 rad, orders 2.99, 2.99; residual 1.6e-13 rad: Drake's continuous
    # model is Pinocchio's to what the finest level resolves (the whole 5 s case, 4 levels: order 2.997,
    # residual 2.5e-14 rad)
    assert row.status == "ok", row.message
    assert abs(row.order - 3.0) <= 0.1 and abs(row.orders[-1] - 3.0) <= 0.1, row.orders
    assert row.residual <= 1e-11, row.residual


@pytest.mark.parametrize("label", ["drake", "drake:implicit_euler"])
def test_first_order_rows_extrapolate_to_the_reference(study, label):
    row = study.row(label)
    # measured: orders 1.000 (discrete plant, semi-implicit Euler) and 0.999 (implicit Euler: at accuracy 1e-4
    # its error control does not cut the steps of this loop); Romberg residuals 8.6e-10 and 2.2e-10 rad
    assert row.status == "ok", row.message
    assert abs(row.order - 1.0) <= 0.05, row.orders
    assert row.residual_romberg <= 1e-8, row.residual_romberg
