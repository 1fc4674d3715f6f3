"""A real engine made to disagree, for the tests of cross_validate and of the pytest plugin.

``<base>_damped`` is the registered engine ``<base>`` (a real simulator) with an extra viscous joint torque
-EXTRA_DAMPING q' that no other engine applies: the model check passes (M, bias and q'' are the engine's
own and unchanged), but every closed-loop run with motion drifts away from the other engines.

As a pytest plugin (``pytest -p damped_engine``) it registers ``mujoco_damped`` when pytest configures, so
a user's test file can be run against it unchanged: ``--simxval-engines dart,mujoco_damped,pybullet``.
"""

from __future__ import annotations

from harness.engines import get_engine_class, register_engine, unregister_engine

#: N m s/rad, on every joint: large enough that 1 s of a step moves q by far more than 1e-8 rad
EXTRA_DAMPING = 0.05


def damped_engine_class(base: str = "mujoco", damping: float = EXTRA_DAMPING) -> type:
    """A subclass of engine ``base``'s class that adds -damping q' (N m) to the torque of every physics step."""
    parent = get_engine_class(base)

    class Damped(parent):
        name = f"{base}_damped"

        def _apply_torque(self, tau):
            super()._apply_torque(tau - damping * self._read_state()[1])

    Damped.__name__ = Damped.__qualname__ = f"{parent.__name__}Damped"
    return Damped


def register(base: str = "mujoco") -> str:
    """Register ``<base>_damped`` (replacing an earlier one); returns its name."""
    cls = damped_engine_class(base)
    register_engine(cls.name, cls, overwrite=True)
    return cls.name


def unregister(base: str = "mujoco") -> None:
    unregister_engine(f"{base}_damped")


def pytest_configure(config) -> None:  # as a plugin: -p damped_engine
    register("mujoco")
