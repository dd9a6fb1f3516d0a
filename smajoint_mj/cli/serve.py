"""``--serve [HOST:]PORT``: the live operator page beside a run (docs/operator-page.md).

    smajoint step --serve 8080
    smajoint hil --emulate step --shadow fit/fitted.toml --serve 8080

The page (:mod:`smajoint_mj.io.serve`) listens on 127.0.0.1 unless HOST says otherwise; port 0
takes a free one. Its address is said on stderr before the run starts. The web stack is
imported only when ``--serve`` is given.
"""
from __future__ import annotations

import argparse
import math
import socket

from smajoint_mj.cli.common import UserError, say

LOOPBACK = "127.0.0.1"


def add_serve_option(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("live operator page (docs/operator-page.md)")
    g.add_argument("--serve", metavar="[HOST:]PORT",
                   help="serve a live page of the run at http://HOST:PORT/ (HOST default 127.0.0.1, loopback "
                        "only; PORT 0: a free one): plots, stop, set-point, gains; a simulated run then keeps "
                        "to the wall clock")


def parse_address(text: str) -> tuple[str, int]:
    """(host, port) of ``[HOST:]PORT``; a mistake is a one-line UserError."""
    host, _, port_text = text.rpartition(":")
    host = host.strip("[]") or LOOPBACK
    try:
        port = int(port_text)
    except ValueError:
        raise UserError(f"--serve expects [HOST:]PORT, e.g. 8080 or 127.0.0.1:8080, got '{text}'") from None
    if not 0 <= port <= 65535:
        raise UserError(f"--serve: the port must be in 0..65535, got {port}")
    return host, port


def bind(host: str, port: int) -> socket.socket:
    """A listening socket at (host, port), or a one-line UserError (address in use, unknown host)."""
    try:
        info = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
        sock = socket.socket(info[0], socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(info[4])
    except OSError as err:
        raise UserError(f"--serve {host}:{port}: cannot listen there ({err.strerror or err})") from None
    return sock


def run_controls(args, experiment: str):
    """What the operator may change in this run, and the controller's gains at the start."""
    from controllers.registry import live_gains, load_controller_file, spec
    from smajoint_mj.experiments.operator import RunControls
    from smajoint_mj.experiments.paper import EXPERIMENTS

    exp = EXPERIMENTS[experiment]
    if getattr(args, "onboard", False):  # the firmware runs the PI: its gains are set at the start
        return RunControls(None, exp.setpoint), {}
    path = getattr(args, "controller_params", None)
    named, given = load_controller_file(path) if path is not None else (None, {})
    name = getattr(args, "controller", None) or named or exp.controller
    base = dict(exp.gains) if name == exp.controller else {}
    gains = spec(name).check({**base, **given})
    live = live_gains(name)
    current = {k: (None if math.isnan(gains[k]) else gains[k]) for k in live}
    return RunControls(name, exp.setpoint and spec(name).closed_loop, live), current


def operator_page(args, experiment: str, label: str, pace: bool = True):
    """(the page, its commands) of ``--serve``, started and said on stderr; (None, None) without it."""
    if getattr(args, "serve", None) is None:
        return None, None
    host, port = parse_address(args.serve)
    try:
        from smajoint_mj.io.serve import OperatorPage
    except ImportError as err:
        raise UserError(f"--serve needs the web stack ({err.name} is missing): pip install 'smajoint[serve]'") \
            from None
    from smajoint_mj.experiments.operator import OperatorCommands

    controls, gains = run_controls(args, experiment)
    commands = OperatorCommands(controls)
    info = {"name": label, "experiment": experiment, "controller": controls.controller, "gains": gains}
    page = OperatorPage(bind(host, port), commands, info, pace=pace)
    page.start()
    exposed = "" if page.host in (LOOPBACK, "::1", "localhost") else \
        " (reachable from the network: anyone who can reach it can stop and steer the run)"
    say(f"smajoint: operator page at {page.url}{exposed}")
    return page, commands


def record(run, commands) -> None:
    """The operator's actions, in the run's summary (meta.operator)."""
    if commands is not None:
        run.meta["operator"] = list(commands.log)
