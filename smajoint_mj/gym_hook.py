"""The startup hook that registers ``smajoint/Joint-v0`` when gymnasium is imported.

gymnasium 1.x loads no plugin entry points (only an id of the form ``"module:id"`` imports
anything), so ``gymnasium.make("smajoint/Joint-v0")`` would fail unless something of ours ran
first. The install (``pip install -e .`` or a wheel: ``build_backend/smajoint_build.py``) puts a
copy of THIS file into site-packages as the top-level module ``smajoint_gym_hook``, and
``smajoint_gym_hook.pth`` whose line imports it and calls :func:`install` at interpreter startup.
That adds a finder at the front of ``sys.meta_path`` which does nothing until ``gymnasium`` itself
is imported; then it lets the normal finders find gymnasium, and right after gymnasium's
``__init__`` has run it registers the id with string entry points (nothing of smajoint, numpy or
mujoco is imported before ``make()`` is called), and removes itself.

Harmless by construction: every exception inside the hook is swallowed (the import of gymnasium
then goes on as if the hook were absent), and ``SMAJOINT_NO_GYM_HOOK=1`` in the environment turns
it off. This file imports only ``os`` and ``sys`` (both loaded at startup anyway) and nothing of
the package: importing ``smajoint_mj`` at every interpreter start would pin which checkout
``smajoint_mj`` comes from before ``sys.path`` is final. A copy, rather than the .pth running
this source, because a module is byte-compiled once at install (measured at startup: ~0.2 ms,
against ~2 ms to compile the source every time).
"""
import os
import sys

ENV_ID = "smajoint/Joint-v0"
DISABLE_VAR = "SMAJOINT_NO_GYM_HOOK"


def register(gymnasium) -> None:
    """Register ``smajoint/Joint-v0`` in ``gymnasium``'s registry (idempotent; strings only)."""
    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="smajoint_mj.envs.env:JointEnv",
        vector_entry_point="smajoint_mj.envs.vector:JointVectorEnv",
        # no max_episode_steps: the env truncates at its reference's length itself
        disable_env_checker=False,
    )


def disabled() -> bool:
    return os.environ.get(DISABLE_VAR, "").strip() not in ("", "0")


class _GymnasiumFinder:
    """A meta-path finder that only acts on the first import of ``gymnasium``."""

    @classmethod
    def find_spec(cls, name, path=None, target=None):
        if name != "gymnasium":
            return None
        try:
            sys.meta_path.remove(cls)  # once only, and so the search below does not find us again
            spec = None
            for finder in sys.meta_path:
                find = getattr(finder, "find_spec", None)
                spec = find(name, path, target) if find is not None else None
                if spec is not None:
                    break
            loader = getattr(spec, "loader", None)
            if loader is None or not hasattr(loader, "exec_module"):
                return spec
            run = loader.exec_module

            def exec_and_register(module):
                run(module)  # gymnasium's own errors propagate unchanged
                try:
                    register(module)
                except Exception:
                    pass  # never break an import of gymnasium because of us
                finally:
                    loader.__dict__.pop("exec_module", None)  # the loader is gymnasium's again

            loader.exec_module = exec_and_register
            return spec
        except Exception:
            return None  # the normal import machinery takes over


def install() -> None:
    """Arm the hook (called by the .pth line at startup): cheap, and never raises."""
    try:
        if disabled():
            return
        if "gymnasium" in sys.modules:  # imported already (e.g. by a sitecustomize)
            register(sys.modules["gymnasium"])
        elif not any(getattr(f, "__name__", "") == "_GymnasiumFinder" for f in sys.meta_path):
            sys.meta_path.insert(0, _GymnasiumFinder)
    except Exception:
        pass

