"""Helpers of the shared-world batch tests (imported by name, as contact_runs is): a batch stepper's engines and
twins of them stepped alone alike, compared bit for bit."""

from __future__ import annotations

import numpy as np

from harness.engines import make_engine

#: the calls during which the rows ``left_out`` are left out of the batch's steps
LEFT_OUT_CALLS = range(10, 20)


def twins(engine: str, plant, count: int, seed: int, **settings):
    """``count`` engines for a batch and ``count`` to step alone, pairwise from the same random states."""
    batched = [make_engine(engine, plant, **settings) for _ in range(count)]
    alone = [make_engine(engine, plant, **settings) for _ in range(count)]
    rng = np.random.default_rng(seed)
    for engine_in_batch, twin in zip(batched, alone):
        q, qd = rng.uniform(-1.0, 1.0, (2, plant.n))
        engine_in_batch.set_state(q, qd)
        twin.set_state(q, qd)
    return batched, alone


def step_both(stepper, alone, calls: int, rng, left_out=()) -> None:
    """``calls`` steps of random torques (1 or 2 physics steps each) through the stepper and through each engine
    alone, the rows ``left_out`` skipped in ``LEFT_OUT_CALLS``; every row's state compared with np.array_equal
    after each call, and a row left out read while it is out."""
    size = len(alone)
    for call in range(calls):
        rows = np.array([row for row in range(size) if not (call in LEFT_OUT_CALLS and row in left_out)])
        tau = rng.uniform(-2.0, 2.0, (len(rows), alone[0].n))
        substeps = 1 + call % 2
        q, qd, failures = stepper.step(rows, tau, substeps)
        assert not failures
        for position, row in enumerate(rows):
            alone[row].step(tau[position], substeps)
            q_alone, qd_alone = alone[row].get_state()
            assert np.array_equal(q[position], q_alone) and np.array_equal(qd[position], qd_alone), (call, row)
        if call == LEFT_OUT_CALLS[5] and left_out:  # a row left out still reads as it was
            row = left_out[0]
            q_out, qd_out = stepper.state(np.array([row]))
            assert np.array_equal(q_out[0], alone[row].get_state()[0])
            assert np.array_equal(qd_out[0], alone[row].get_state()[1])


def close_and_compare(stepper, batched, alone) -> None:
    """Close the stepper: each engine then holds its row's state, that of its twin alone; close every engine."""
    stepper.close()
    for engine, twin in zip(batched, alone):
        assert all(np.array_equal(a, b) for a, b in zip(engine.get_state(), twin.get_state()))
    for engine in batched + alone:
        engine.close()


def keeps_one_each(engine: str, plant, expected_method: str, **settings) -> None:
    """A batch of ``plant`` on ``engine`` steps each engine in its own world: its stepper's method."""
    engines = [make_engine(engine, plant, **settings) for _ in range(2)]
    stepper = type(engines[0]).batch_stepper(engines)
    try:
        assert stepper.method == expected_method
    finally:
        stepper.close()
        for each in engines:
            each.close()
