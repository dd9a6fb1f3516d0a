"""The layer order of the project, written down once: a module may import only from its own layer
and from the layers below it (``tests/test_import_graph.py`` enforces it, imports inside
functions included).

From the bottom up: the ground (parameters, the wire model, the sensor, the plant protocol,
files, signals, columns, metrics); the controllers, which see only a plant; the simulation;
the board (firmware, emulator, serial plant); the experiments, which run a controller on any
plant; the writers at the edge; the studies and the learning environments, side by side; the
command line on top.
"""
from __future__ import annotations

# (layer name, its packages), bottom first. Layers on one line of LAYERS share a rank: they may
# not import each other.
LAYERS: tuple[tuple[tuple[str, tuple[str, ...]], ...], ...] = (
    (("core", ("smajoint_mj.core", "smajoint_mj.layers")),),  # and the bare package, which imports nothing
    (("controllers", ("controllers",)),),
    (("sim", ("smajoint_mj.sim",)),),
    (("hardware", ("hardware",)),),
    (("experiments", ("smajoint_mj.experiments",)),),
    (("io", ("smajoint_mj.io",)),),
    (("studies", ("smajoint_mj.studies",)), ("envs", ("smajoint_mj.envs",))),
    (("cli", ("smajoint_mj.cli", "smajoint_mj.__main__")),),
)


def layer_of(module: str) -> tuple[int, str] | None:
    """(rank, layer name) of a project module, by the longest package prefix; None if unlisted."""
    best = None
    for rank, layers in enumerate(LAYERS):
        for name, packages in layers:
            for pkg in packages:
                if (module == pkg or module.startswith(pkg + ".")) and (best is None or len(pkg) > best[0]):
                    best = (len(pkg), rank, name)
    return None if best is None else (best[1], best[2])


def may_import(importer: str, imported: str) -> bool:
    """Whether ``importer`` may import ``imported`` (both project modules) under the layer order."""
    if imported == "smajoint_mj":
        return True
    a, b = layer_of(importer), layer_of(imported)
    if a is None or b is None:
        return False
    return b[1] == a[1] or b[0] < a[0]
