#!/usr/bin/env python3
"""Make docs/rerun-viewer.png headless: run an experiment with --rrd, open it in the rerun viewer, screenshot.

    python scripts/rerun_screenshot.py [--duration 13] [--out docs/rerun-viewer.png]

No GPU and no display needed. The rerun viewer renders with wgpu on Mesa's software Vulkan
(lavapipe) and takes the screenshot itself (``rerun --screenshot-to``) from its own frame; it
still needs an X server to open a window on, so without $DISPLAY this starts a private Xvnc
(Debian: tigervnc-standalone-server; Xvfb also works for --screenshot-to) and stops it after.
Debian packages: mesa-vulkan-drivers, tigervnc-standalone-server (or xvfb), xdotool (optional:
moves the pointer out of the way so no hover tooltip is in the picture).

The time cursor is put at the end of the run (``play_state="following"``): with the default
13 s of the staircase the joint is at the +30 deg step, the left bundle hot (red).
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def start_x(display: str, size: str) -> subprocess.Popen | None:
    """A private X server for the viewer window, or None if $DISPLAY is set."""
    if os.environ.get("DISPLAY"):
        return None
    w, h = size.split("x")
    if shutil.which("Xvnc"):
        cmd = ["Xvnc", display, "-geometry", f"{w}x{h}", "-depth", "24", "-SecurityTypes", "None",
               "-localhost", "yes", "-rfbport", str(5900 + int(display[1:]))]
    elif shutil.which("Xvfb"):
        cmd = ["Xvfb", display, "-screen", "0", f"{w}x{h}x24"]
    else:
        sys.exit("no X server: apt-get install tigervnc-standalone-server (or xvfb)")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.5)
    os.environ["DISPLAY"] = display
    if shutil.which("xdotool"):
        subprocess.run(["xdotool", "mousemove", str(int(w) - 1), str(int(h) - 1)], check=False)
    return proc


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=13.0, help="seconds of the step staircase (default 13)")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "rerun-viewer.png")
    ap.add_argument("--size", default="1600x1000", help="viewer window in logical points")
    ap.add_argument("--width", type=int, default=1600, help="width of the saved PNG (downscaled)")
    ap.add_argument("--keep", type=Path, help="keep the run folder (CSV, .rrd) here")
    ap.add_argument("--display", default=":97")
    args = ap.parse_args()

    from smajoint_mj.cli.main import main as cli

    work = args.keep or Path(tempfile.mkdtemp(prefix="rerun-shot-"))
    rrd = work / "run.rrd"
    code = cli.main(["step", "--duration", f"{args.duration:g}", "--rrd", str(rrd), "--video",
                     "--no-figure", "--out", str(work)])
    if code != 0:
        return code

    import rerun.blueprint as rrb

    from smajoint_mj.io.rerun.layout import APP_ID, TIMELINE, make_blueprint

    rbl = work / "screenshot.rbl"
    make_blueprint(True, True, time_panel=rrb.TimePanel(timeline=TIMELINE, state="collapsed",
                                                         play_state="following")).save(APP_ID, str(rbl))
    xproc = start_x(args.display, args.size)
    raw = work / "screenshot-raw.png"
    try:
        env = dict(os.environ, XDG_RUNTIME_DIR=os.environ.get("XDG_RUNTIME_DIR") or tempfile.mkdtemp())
        viewer = str(Path(sys.executable).parent / "rerun")
        subprocess.run([viewer if Path(viewer).exists() else "rerun", "--screenshot-to", str(raw),
                        "--window-size", args.size, "--hide-welcome-screen", str(rrd), str(rbl)],
                       check=True, timeout=180, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    finally:
        if xproc is not None:
            xproc.terminate()
            xproc.wait(timeout=10)

    from PIL import Image

    im = Image.open(raw).convert("RGB")
    if im.width > args.width:
        im = im.resize((args.width, round(im.height * args.width / im.width)), Image.LANCZOS)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    im.save(args.out, optimize=True)
    print(f"wrote {args.out} ({im.width}x{im.height}) from {rrd}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
