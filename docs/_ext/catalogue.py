"""The docs' catalogue pages, written from the registries at every build (never committed).

The parameters (:mod:`smajoint_mj.core.params`), the presets, the experiments
(:data:`smajoint_mj.experiments.paper.EXPERIMENTS`), the controllers
(:data:`controllers.registry.CONTROLLERS`), the recorded columns
(:data:`smajoint_mj.core.columns.COLUMNS`) and the API reference (every module of the three
packages, in the layer order of :data:`smajoint_mj.layers.LAYERS`) are each read from the one
place they are defined, so a page can never disagree with the code it describes. The tables go
to ``docs/_generated/include/`` (included by the hand-written pages); the API pages to
``docs/_generated/api/``.
"""
from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from pathlib import Path

DOCS = Path(__file__).resolve().parent.parent
OUT = DOCS / "_generated"
PACKAGES = ("smajoint_mj", "controllers", "hardware")


def _cell(value: object) -> str:
    """Text safe in a Markdown pipe table: pipes, angle brackets and stars escaped."""
    text = str(value).replace("\n", " ")
    for ch in "|<>*":
        text = text.replace(ch, "\\" + ch)
    return text


def _table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _code(text: object) -> str:
    return f"`{text}`"


def parameters() -> str:
    from smajoint_mj.core.params import SECTIONS, JointParams, bounds_text

    p = JointParams()
    parts = []
    for section in SECTIONS:
        sub = getattr(p, section)
        doc = (type(sub).__doc__ or "").strip().split("\n\n")[0].replace("\n", " ")
        rows = [(_code(f"{section}.{f.name}"), _code(getattr(sub, f.name)), bounds_text(f), f.metadata["source"])
                for f in dataclasses.fields(sub)]
        parts.append(f"### `[{section}]`\n\n{doc}\n\n" + _table(("key", "default", "range", "source"), rows))
    return "\n".join(parts)


def presets() -> str:
    from smajoint_mj.core.params import PRESET_NOTES

    return _table(("preset", "what it is"), [(_code(name), note) for name, note in PRESET_NOTES.items()])


def _duration(exp) -> str:
    try:
        return f"{exp.duration_s(exp.resolve(exp.defaults)):g} s"
    except (TypeError, ValueError):  # a duration that depends on an option with no default
        return "by its options"


def experiments() -> str:
    from smajoint_mj.experiments.paper import EXPERIMENTS

    rows = []
    for name, exp in EXPERIMENTS.items():
        gains = ", ".join(f"{k} = {v:g}" for k, v in exp.gains.items())
        runs = ", ".join(exp.key(exp.resolve(o)) for o in exp.paper_runs) or "-"
        rows.append((_code(name), exp.summary, exp.figure or "-", _duration(exp),
                     f"`{exp.controller}`" + (f" ({gains})" if gains else ""),
                     ", ".join(exp.options) or "-", _code(exp.sweep_metric), runs,
                     f"{exp.full_power_s:g} s" if exp.full_power_s is not None else "-"))
    return _table(("name", "what", "figure", "default duration", "default controller", "options", "sweep metric",
                   "`smajoint paper` runs", "full power on a board"), rows)


def paper_values() -> str:
    from smajoint_mj.experiments.paper import PAPER_VALUES

    rows = [(_code(run), _code(key), f"{value:g}", source)
            for run, values in PAPER_VALUES.items() for key, (value, source) in values.items()]
    return _table(("run", "metric", "paper", "source"), rows)


def controllers() -> str:
    from controllers.registry import CONTROLLERS

    parts = []
    for name, spec in CONTROLLERS.items():
        loop = "Closed loop" if spec.closed_loop else "Open loop"
        head = f"### `{name}`\n\n{_cell(spec.summary)}. {loop}.\n\n"
        if not spec.gains:
            parts.append(head + "No parameters.\n")
            continue
        rows = [(_code(k), f"{g.default:g}", g.unit or "-", f"[{g.lo:g}, {g.hi:g}]",
                 f"[{g.search[0]:g}, {g.search[1]:g}]" if g.search else "-", g.doc or "")
                for k, g in spec.gains.items()]
        parts.append(head + _table(("parameter", "default", "unit", "range", "`smajoint tune` searches", "what"), rows))
    return "\n".join(parts)


def columns() -> str:
    from smajoint_mj.core.columns import COLUMNS

    rows = [(_code(c.name), c.unit or "-", c.label, _code(c.panel) if c.panel else "not plotted") for c in COLUMNS]
    return _table(("column", "unit", "label", "panel (rerun path under `plots/`)"), rows)


def column_families() -> str:
    from smajoint_mj.core.columns import FAMILIES

    rows = [(_code(f.pattern), f.unit or "-", f.label) for f in FAMILIES]
    return _table(("column", "unit", "label"), rows)


def _modules() -> list[str]:
    names = []
    for pkg in PACKAGES:
        mod = importlib.import_module(pkg)
        names.append(pkg)
        names += [m.name for m in pkgutil.walk_packages(mod.__path__, pkg + ".")]
    return sorted(n for n in names if not n.endswith("__main__"))


def api_pages() -> dict[str, str]:
    """One page per layer, its modules in order; a module no layer lists is refused (as the
    import-graph test refuses it)."""
    from smajoint_mj.layers import LAYERS, layer_of

    by_layer: dict[str, list[str]] = {}
    for name in _modules():
        layer = layer_of(name) or (layer_of("smajoint_mj.core") if name == "smajoint_mj" else None)  # the bare package
        if layer is None:
            raise RuntimeError(f"{name} is in no layer of smajoint_mj.layers.LAYERS")
        by_layer.setdefault(layer[1], []).append(name)
    pages = {}
    rank = 0
    for layers in LAYERS:
        for layer, packages in layers:
            if layer not in by_layer:
                continue
            rank += 1
            lines = [f"# {rank}. {layer}: {', '.join(f'`{p}`' for p in packages)}", ""]
            for mod in by_layer[layer]:
                lines += [f"## `{mod}`", "", "```{eval-rst}", f".. automodule:: {mod}", "   :members:", "```", ""]
            pages[f"{rank:02d}-{layer}"] = "\n".join(lines)
    return pages


def _write(path: Path, text: str) -> None:
    """Write only on change: Sphinx re-reads what changed, and an unchanged page stays as it was."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


def generate(app=None) -> None:
    include = OUT / "include"
    for name, make in (("parameters", parameters), ("presets", presets), ("experiments", experiments),
                       ("paper-values", paper_values), ("controllers", controllers), ("columns", columns),
                       ("column-families", column_families)):
        _write(include / f"{name}.md", make())
    api = OUT / "api"
    pages = api_pages()
    for stale in set(p.stem for p in api.glob("*.md")) - set(pages) if api.exists() else ():
        (api / f"{stale}.md").unlink()
    for name, text in pages.items():
        _write(api / f"{name}.md", text)


def setup(app):
    app.connect("builder-inited", generate)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
