"""The closed loop, from checked inputs to a trajectory (``harness.simulate``, ``harness.simulate_batch``).

- :mod:`~harness.sim.inputs`: the checked inputs of a case (time steps, ``control_ticks``, reference, start, limits,
  sensor), ``BatchCase`` and ``LoopError``;
- :mod:`~harness.sim.tick`: the rules of one control tick on (B, n) arrays (reference, sensor, torque limits,
  divergence, the controller's priming);
- :mod:`~harness.sim.lockstep`: the loop that applies them to B cases in lock-step, its logs and the cases' ends;
- :mod:`~harness.sim.loop`: ``simulate``, one case (B = 1, the caller's controller and engine);
- :mod:`~harness.sim.batch`: ``simulate_batch``, B cases (batched controllers, the engines' batch steppers);
- :mod:`~harness.sim.trajectory`: ``Trajectory``, what a run returns.

Importing this package imports none of them.
"""
