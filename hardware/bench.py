"""The emulated board on a bench: fixed analog input, no joint; and the measured numbers.

:class:`BenchClock` is a lockstep clock like :class:`~hardware.cosim.CoSimClock` but
with a voltage you set by hand instead of a simulated joint, for firmware tests
(ADC, PWM, watchdog, limits). ``python -m hardware.bench`` prints the numbers docs/hardware.md
describes: firmware size, emulation speed, watchdog latency.
"""
from __future__ import annotations

import contextlib
import math
import re
import sys
import time
from pathlib import Path

from hardware import protocol as P
from hardware.emulator import FIRMWARE_DIR, Emulator, Outputs, build_firmware, make
from hardware.serial_plant import SerialPlant


class BenchClock:
    """Steps the emulator 1 ms at a time with ``millivolts`` on A0; records every output change."""

    def __init__(self, emu: Emulator, millivolts: float = 2500.0) -> None:
        self.emu = emu
        self.millivolts = millivolts
        self.t_ms = 0
        self.events: list[Outputs] = []
        self.outputs: Outputs | None = None
        self.resets = 0

    def now(self) -> float:
        return self.t_ms * 1e-3

    def step(self, link) -> None:
        self.emu.set_adc_mv(0, self.millivolts)
        r = self.emu.step(1, host_tx_total=link.tx_bytes)
        self.events.extend(r.events)
        self.outputs = r.outputs
        self.t_ms += 1
        link.pump(min_rx_total=r.tx_total)

    def advance(self, until_s: float, link) -> None:
        target = math.ceil(until_s * 1000.0 - 1e-6)
        while self.t_ms < target:
            self.step(link)

    def port_opened(self, link) -> None:
        self.emu.reset()
        self.resets += 1
        r = self.emu.step(0)
        link.tx_bytes, link.rx_bytes = r.rx_total, r.tx_total

    def telemetry(self) -> dict[str, float]:
        return {}


@contextlib.contextmanager
def bench(millivolts: float = 2500.0, **plant_kwargs):
    """(emulator, clock, connected plant) with a fixed input voltage."""
    with Emulator() as emu:
        clock = BenchClock(emu, millivolts)
        plant = SerialPlant(emu.pty, clock=clock, session_seed=plant_kwargs.pop("session_seed", 1),
                            **plant_kwargs)
        try:
            plant.open()
            yield emu, clock, plant
        finally:
            plant.close()


def hold(plant: SerialPlant, seconds: float, left: float = 0.0, right: float = 0.0, fan: bool = False) -> None:
    """Keep commanding the same duties for ``seconds`` (one command per control period)."""
    t_end = plant.clock.now() - plant.t0 + seconds
    while plant.clock.now() - plant.t0 < t_end - 1e-9:
        plant.write(left, right, fan)
        plant.wait_until(min(t_end, plant.clock.now() - plant.t0 + plant.period_s))


def silent(plant: SerialPlant, seconds: float) -> None:
    """Let time pass without sending anything (the host went quiet)."""
    plant.clock.advance(plant.clock.now() + seconds, plant)


def watchdog_latency_ms(watchdog_ms: int = 250) -> float:
    """Emulated ms from the host writing its last command to both duties at zero (1 ms resolution)."""
    with bench(safety=P.SafetyConfig(watchdog_ms=watchdog_ms)) as (emu, clock, plant):
        hold(plant, 0.1, 0.5, 0.5)
        t_last = plant.last_tx_s * 1000.0  # the host sends nothing from here on
        clock.events.clear()
        silent(plant, (watchdog_ms + 50) / 1000.0)
        off = [e for e in clock.events if e.pwm_left == 0 and e.pwm_right == 0]
        if not off:
            raise AssertionError("the duties never went to zero")
        # Harness time and the clock's time are the same count of emulated ms.
        return off[0].t_us / 1000.0 - t_last


def firmware_size() -> dict[str, int]:
    build_firmware()
    out = make(FIRMWARE_DIR, "size")
    prog = re.search(r"Program:\s+(\d+) bytes", out)
    data = re.search(r"Data:\s+(\d+) bytes", out)
    return {"program_bytes": int(prog.group(1)) if prog else -1, "data_bytes": int(data.group(1)) if data else -1}


def emulation_speed(seconds: float = 5.0) -> dict[str, float]:
    """Emulated seconds per wall second: firmware alone (bench) and the full co-simulation."""
    from hardware.connect import open_serial_plant
    from smajoint_mj.core.params import JointParams

    with bench() as (emu, clock, plant):
        t = time.perf_counter()
        hold(plant, seconds, 0.3, 0.0, True)
        fw = seconds / (time.perf_counter() - t)
    with open_serial_plant(emulate=True, params=JointParams()) as plant:
        t = time.perf_counter()
        hold(plant, seconds, 0.3, 0.0, True)
        co = seconds / (time.perf_counter() - t)
    return {"firmware_only": fw, "cosim_with_mujoco": co}


def _last_time_s(path: Path) -> float | None:
    """time_s of the last complete row of a streamed run CSV (None before the first)."""
    try:
        with path.open("rb") as fh:
            header = fh.readline().decode().strip().split(",")
            fh.seek(0, 2)
            fh.seek(max(fh.tell() - 8192, 0))
            lines = fh.read().split(b"\n")
    except OSError:
        return None
    complete = [ln for ln in lines[:-1] if ln]  # the last piece may be a half-written row
    if "time_s" not in header or len(complete) < 2:
        return None
    try:
        return float(complete[-1].decode().split(",")[header.index("time_s")])
    except (ValueError, IndexError):
        return None


def _rss_bytes(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError("no VmRSS")


def hil_memory(at_s: tuple[float, ...] = (60.0, 300.0), experiment: str = "step") -> dict[float, int]:
    """RSS (bytes) of a ``smajoint hil --emulate`` process as its emulated time passes each of ``at_s``.

    The run is the CLI itself in a subprocess (``--no-figure``), watched through the rows it
    streams to ``<experiment>.partial.csv`` (flushed every 0.5 s of emulated time).
    The RSS at 60 s and at 300 s must differ by less than 10 %.
    """
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        duration = max(at_s) + 2.0
        cmd = [sys.executable, "-m", "smajoint_mj.cli.main", "hil", "--emulate", experiment, "--duration",
               f"{duration:g}", "--no-figure", "--out", str(out)]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        rss: dict[float, int] = {}
        try:
            pending = sorted(at_s)
            while pending and proc.poll() is None:
                t = _last_time_s(out / f"{experiment}.partial.csv")
                if t is not None and t >= pending[0]:
                    rss[pending.pop(0)] = _rss_bytes(proc.pid)
                time.sleep(0.05)
            _, err = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        if proc.returncode != 0 or len(rss) != len(at_s):
            raise RuntimeError(f"hil run failed (exit {proc.returncode}): {err.strip().splitlines()[-1:]}")
    return rss


def main() -> None:
    size = firmware_size()
    print(f"firmware: {size['program_bytes']} bytes flash, {size['data_bytes']} bytes RAM (atmega328p)")
    speed = emulation_speed()
    print(f"emulation speed: {speed['firmware_only']:.2f} emulated s / wall s (firmware + serial plant), "
          f"{speed['cosim_with_mujoco']:.2f} (lockstep co-simulation with the MuJoCo joint)")
    print(f"watchdog latency (250 ms watchdog): {watchdog_latency_ms():.1f} ms emulated")
    if "--memory" in sys.argv:  # about 150 s of wall time (300 s emulated)
        rss = hil_memory()
        (t1, r1), (t2, r2) = sorted(rss.items())
        print(f"hil --emulate step: RSS {r1 / 2**20:.1f} MiB at {t1:g} s, {r2 / 2**20:.1f} MiB at {t2:g} s "
              f"emulated ({(r2 - r1) / r1:+.1%})")


if __name__ == "__main__":
    main()
