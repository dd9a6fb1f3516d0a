"""scripts/learn_policy.py: CMA-ES through the vector env ends no worse than the paper's PI on its
(deterministic) training objective, writes a policy `smajoint env` reads, and refuses bad input."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))

import learn_policy  # noqa: E402

from smajoint_mj.cli.main import main  # noqa: E402


@pytest.mark.slow
def test_search_beats_or_ties_the_paper_pi_on_its_training_set(tmp_path, capsys):
    out = tmp_path / "learn"
    assert learn_policy.main(["--quick", "--skip-paper", "--jobs", "1", "--generations", "2", "--out", str(out)]) == 0
    result = json.loads((out / "learn.json").read_text())
    train = result["comparison"][0]
    assert train["reference"].endswith("(training set)")
    # the paper's PI is a first-generation candidate and the objective is deterministic
    assert train["learned"] >= train["paper_pi"] - 1e-6
    assert len(result["history"]) == 2
    assert main(["env", "--reference", "random", "--duration", "1", "--episodes", "1",
                 "--policy-params", str(out / "policy.toml"), "--out", str(tmp_path / "env")]) == 0


def test_bad_input_is_one_line(capsys):
    assert learn_policy.main(["--popsize", "0"]) == 2
    assert capsys.readouterr().err.strip() == "learn_policy.py: error: --popsize must be >= 1"
    assert learn_policy.main(["--generations", "x"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
