"""Host memory of hil runs (issue 13, item 10): samples go to disk as they arrive, memory stays flat.

Measured on the loaded 2-core machine (`python -m hardware.bench --memory`): RSS 245.8 MiB at
60 s and 256.8 MiB at 300 s of emulated time (+4.5 %); before this change 279.0 and 353.2 MiB
(+26.6 %, 3.2 kB a tick). What still grows is the run's own columns, ~0.4 kB a tick.
"""
import numpy as np
import pytest

from hardware.bench import hold
from hardware.connect import SAMPLE_COLUMNS, open_serial_plant, write_samples
from smajoint_mj.core.params import JointParams

pytestmark = pytest.mark.avr  # the real firmware in simavr (tests/conftest.py)


def test_samples_stream_to_disk_and_only_the_newest_stay_in_memory(tmp_path):
    path = tmp_path / "samples.csv"
    with open_serial_plant(emulate=True, params=JointParams(), samples_csv=path, keep_samples=50) as plant:
        hold(plant, 2.0, 0.3, 0.0)
        kept = list(plant.samples)
        total = plant.stats.samples
    write_samples(plant, path)  # the streamed file is the complete one: nothing rewritten from memory
    rows = np.genfromtxt(path, delimiter=",", names=True)
    assert rows.dtype.names == SAMPLE_COLUMNS
    assert total >= 200 and len(rows) == total  # every sample on disk (2 s at 100 Hz, plus the handshake)
    assert len(kept) == 50 and [r.seq for r in kept] == list(rows["seq"][-50:].astype(int))
    assert np.all(np.diff(rows["seq"]) == 1)  # none lost on the way to disk

# RSS at 60 s against 300 s is measured by the bench, not a test (issue 13): python -m hardware.bench --memory
