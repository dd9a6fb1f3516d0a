"""scripts/flake_hunt.py reads pytest's own JUnit report: a failure, an error and a skip each count."""
from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _hunt():
    spec = importlib.util.spec_from_file_location("flake_hunt", ROOT / "scripts" / "flake_hunt.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_a_real_junit_report_gives_the_failed_errored_and_skipped_tests(tmp_path):
    (tmp_path / "test_sample.py").write_text(
        "import pytest\n"
        "def test_ok(): pass\n"
        "def test_bad(): assert 1 == 2, 'one is not two'\n"
        "@pytest.fixture\n"
        "def broken(): raise RuntimeError('fixture broke')\n"
        "def test_error(broken): pass\n"
        "@pytest.mark.skip(reason='not here')\n"
        "def test_skipped(): pass\n")
    junit = tmp_path / "junit.xml"
    subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:randomly",
                    f"--junitxml={junit}", str(tmp_path / "test_sample.py")], cwd=tmp_path,
                   capture_output=True, check=False)
    failed, total, skipped = _hunt().failed_tests(junit)
    assert total == 4 and skipped == 1
    assert sorted(k.rsplit("::", 1)[1] for k in failed) == ["test_bad", "test_error"]
    assert "one is not two" in next(v for k, v in failed.items() if k.endswith("test_bad"))
