"""The shipped scenarios as Gymnasium ids, ``ecpid/<scenario>-v0``.

Gymnasium 1.x has no plugin entry points (it dropped them in 1.0): a package registers
its ids when it is imported. Importing Gymnasium costs about 0.2 s, and every ``import
ecpid`` (the pytest plugin's included) would pay it, so :func:`install` registers the
ids at once where Gymnasium is already imported, and otherwise as soon as it is: a
finder on ``sys.meta_path`` wraps Gymnasium's own loader and registers after it has run.
Either way ``gymnasium.make("ecpid/pan_tilt_step-v0")`` works after ``import ecpid``.
"""

from __future__ import annotations

import importlib.util
import sys

#: The namespace and version of every id.
NAMESPACE, VERSION = "ecpid", 0
#: Where Gymnasium finds the environment class.
ENTRY_POINT = "ecpid.envs.gym:ScenarioEnv"


def env_ids() -> dict[str, str]:
    """Gymnasium id -> shipped scenario name."""
    # Here, not above: ``import ecpid`` loads this module, and its TOML reader only when asked.
    from ecpid.sim.loading import shipped_scenarios

    return {f"{NAMESPACE}/{name}-v{VERSION}": name for name in shipped_scenarios()}


def register_envs() -> None:
    """Register every id not yet registered (Gymnasium must be imported)."""
    registration = sys.modules["gymnasium.envs.registration"]
    for env_id, name in env_ids().items():
        if env_id not in registration.registry:
            registration.register(id=env_id, entry_point=ENTRY_POINT, kwargs={"scenario": name})


class _Registering:
    """Gymnasium's loader, then :func:`register_envs` (the loader protocol; not an
    ``importlib.abc`` subclass, whose import would cost ``import ecpid`` 20 ms)."""

    def __init__(self, loader):
        self._loader = loader

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        self._loader.exec_module(module)
        register_envs()

    def __getattr__(self, name):  # resources, source and the rest: the real loader's
        return getattr(self._loader, name)


class _AfterGymnasium:
    """Finds Gymnasium once, through the other finders, with a registering loader."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is not None and spec.loader is not None:
            spec.loader = _Registering(spec.loader)
        return spec


def install() -> None:
    """Register the ids now if Gymnasium is imported, else when it is (module docstring)."""
    if "gymnasium.envs.registration" in sys.modules:
        register_envs()
    elif not any(isinstance(finder, _AfterGymnasium) for finder in sys.meta_path):
        sys.meta_path.insert(0, _AfterGymnasium())
