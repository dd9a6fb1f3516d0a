"""The experiment record: everything the commands, ``paper``, ``sweep``, ``hil``, batching and the
figures need to know about one experiment, in one place.

An experiment is one :class:`Experiment` entry in :data:`smajoint_mj.experiments.paper.EXPERIMENTS`
plus its reference and metrics functions; both CLIs (``smajoint NAME``, ``smajoint hil NAME``),
``smajoint sweep NAME``, the batched runner and the figure writer read the entry.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class RunOptions:
    """The per-run choices an experiment may take: ``freq_hz`` (sines), ``seed`` (random signals), and
    ``warmup_s`` (every closed-loop experiment): seconds the controller holds the reference's first
    value before the reference starts (default 0; :func:`~smajoint_mj.experiments.loop.run_loop`)."""

    freq_hz: float | None = None
    seed: int | None = None
    warmup_s: float | None = None


@dataclass(frozen=True)
class Experiment:
    """One experiment. The callables take the run's :class:`RunOptions` (already defaulted)."""

    name: str
    summary: str  # one line, for --help and `smajoint experiments`
    figure: str  # the paper's figure it reproduces ("" if none)
    duration_s: Callable[[RunOptions], float]  # default duration
    reference: Callable[[RunOptions], Callable[[float], float]]  # t (s) -> theta_ref (deg)
    metrics: Callable[[Any, RunOptions, Any], dict[str, float]]  # (Recording, options, JointParams) -> metrics
    controller: str  # default controller: a name of controllers.CONTROLLERS
    sweep_metric: str  # what `smajoint sweep` plots by default
    panels: tuple[str, ...]  # the figure's panels, top to bottom (see smajoint_mj.io.figures)
    title: Callable[[RunOptions], str]  # the figure's title
    gains: Mapping[str, float] = field(default_factory=dict)  # the default controller's parameters
    closed_loop: bool = True  # takes --controller
    options: tuple[str, ...] = ()  # which RunOptions fields apply ("freq_hz", "seed")
    defaults: RunOptions = RunOptions()
    full_power_s: float | None = None  # continuous full power per side the run needs on a board
    fan: bool = True  # Section 4: the fan runs in every experiment
    paper_runs: tuple[RunOptions, ...] = ()  # the runs `smajoint paper` makes (longest first)
    # a load disturbance on the hinge, (RunOptions, JointParams) -> core.plant.LoadPulse in the
    # reference's time (None: none); the plant must take one (the twin, the emulated board)
    load: Callable[[RunOptions, Any], Any] | None = None
    setpoint: bool = False  # a set-point run (piecewise-constant reference): the operator may move it

    def resolve(self, opts: RunOptions | None = None) -> RunOptions:
        """``opts`` with the experiment's defaults filled in; options it does not take are refused."""
        opts = opts or RunOptions()
        for name in ("freq_hz", "seed"):
            if getattr(opts, name) is not None and name not in self.options:
                raise ValueError(f"{self.name} takes no {name.replace('_hz', '')} option")
        if opts.warmup_s and not self.closed_loop:
            raise ValueError(f"{self.name} is an open-loop program: it takes no warm-up")
        return RunOptions(
            freq_hz=opts.freq_hz if opts.freq_hz is not None else self.defaults.freq_hz,
            seed=opts.seed if opts.seed is not None else self.defaults.seed,
            warmup_s=float(opts.warmup_s or 0.0),
        )

    def key(self, opts: RunOptions) -> str:
        """The run's name in the paper table and summaries: ``sine-0.05``, ``step``."""
        return f"{self.name}-{opts.freq_hz:g}" if "freq_hz" in self.options else self.name

    def label(self, opts: RunOptions) -> str:
        """The run's folder name: ``sine-0.05hz``, ``step``."""
        return f"{self.name}-{opts.freq_hz:g}hz" if "freq_hz" in self.options else self.name


class Registry(Mapping[str, Experiment]):
    """Experiments by name, in the order they were added; an unknown name is a one-line KeyError."""

    def __init__(self, entries: list[Experiment] | None = None) -> None:
        self._entries: dict[str, Experiment] = {}
        for e in entries or []:
            self.add(e)

    def add(self, entry: Experiment) -> Experiment:
        if entry.name in self._entries:
            raise ValueError(f"experiment '{entry.name}' is already registered")
        self._entries[entry.name] = entry
        return entry

    def __getitem__(self, name: str) -> Experiment:
        try:
            return self._entries[name]
        except KeyError:
            raise KeyError(f"unknown experiment '{name}' (known: {', '.join(self._entries)})") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)
