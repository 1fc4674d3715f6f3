"""Running an experiment, in the order of its data flow: :mod:`.preflight` (model checks, gain warnings, preload,
audit) -> :mod:`.batching` (which cases run together) -> :mod:`.executors` (where tasks run) -> :mod:`.tasks` (what
a worker runs and stores) -> :mod:`.experiment` (``run_experiment``, the steps in order). Nothing is imported here:
each module loads on first use."""
