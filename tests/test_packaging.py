"""The package as a user installs it: plain setuptools, the MJCF model inside the wheel, and
``smajoint/Joint-v0`` registered the way gymnasium 1.x registers third-party environments (by
importing a module), with nothing of smajoint run at interpreter start."""
from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from smajoint_mj.envs import ENV_ID

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
OUR_TOP_LEVEL = ("smajoint_mj", "controllers", "hardware")


def python(code: str, cwd: Path = ROOT, env: dict | None = None) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter of this venv."""
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd, timeout=300,
                          env=env)


def test_the_build_is_plain_setuptools():
    build = PYPROJECT["build-system"]
    assert build["build-backend"] == "setuptools.build_meta" and "backend-path" not in build
    # gymnasium 1.x reads no entry points: one would only suggest a plugin mechanism that is not there
    assert "gymnasium.envs" not in PYPROJECT["project"].get("entry-points", {})
    assert not (ROOT / "build_backend").exists()


def test_the_listed_packages_are_the_trees():
    """pyproject lists its packages (the finder cannot map models/): a new package must be listed."""
    found = {".".join(f.parent.relative_to(ROOT).parts) for pkg in OUR_TOP_LEVEL for f in (ROOT / pkg).rglob("__init__.py")
             if "__pycache__" not in f.parts}
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    assert listed == found | {"smajoint_mj.models"}
    assert PYPROJECT["tool"]["setuptools"]["package-dir"] == {"smajoint_mj.models": "models"}


def test_nothing_of_smajoint_runs_at_interpreter_start():
    # no startup hook in site-packages, and a bare interpreter has imported none of our modules
    # (nor gymnasium) and added no finder of ours to sys.meta_path
    site_dirs = [Path(d) for d in (*site.getsitepackages(), site.getusersitepackages())]
    hooks = [p.name for d in site_dirs if d.is_dir() for p in d.iterdir() if p.name.startswith("smajoint_gym_hook")]
    assert hooks == []
    out = python("import sys; print([m for m in sys.modules if m.split('.')[0] in "
                 f"{(*OUR_TOP_LEVEL, 'gymnasium', 'smajoint_gym_hook')!r}]); "
                 "print([getattr(f, '__name__', type(f).__name__) for f in sys.meta_path])", cwd=Path("/"))
    assert out.returncode == 0, out.stderr
    modules, finders = out.stdout.splitlines()
    assert modules == "[]"
    assert "_GymnasiumFinder" not in finders


def test_without_the_import_gymnasium_does_not_know_the_id():
    out = python(f"import gymnasium; gymnasium.make({ENV_ID!r})")
    assert out.returncode != 0 and "NamespaceNotFound" in out.stderr, out.stdout + out.stderr


def test_importing_the_package_registers_the_env():
    # registering imports nothing heavy: the entry points are strings, loaded by make()
    code = ("import sys, gymnasium as gym, smajoint_mj.envs; gym.register_envs(smajoint_mj.envs); "
            "heavy = [m for m in ('mujoco', 'smajoint_mj.sim', 'smajoint_mj.envs.env') if m in sys.modules]; "
            "print(heavy); smajoint_mj.envs.register(); "  # idempotent
            f"e = gym.make({ENV_ID!r}); obs, _ = e.reset(seed=0); print(type(e.unwrapped).__name__, obs.shape); "
            f"v = gym.make_vec({ENV_ID!r}, num_envs=2, vectorization_mode='vector_entry_point'); "
            "obs, _ = v.reset(seed=0); print(type(v).__name__, obs.shape)")
    out = python(code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == ["[]", "JointEnv (14,)", "JointVectorEnv (2, 14)"]


def test_the_module_id_form_imports_the_package_itself():
    code = ("import sys, gymnasium as gym; assert 'smajoint_mj' not in sys.modules; "
            f"e = gym.make('smajoint_mj.envs:{ENV_ID}'); print(e.spec.id, type(e.unwrapped).__name__); "
            f"v = gym.make_vec('smajoint_mj.envs:{ENV_ID}', num_envs=2, vectorization_mode='vector_entry_point'); "
            "print(type(v).__name__)")
    out = python(code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [ENV_ID, "JointEnv", "JointVectorEnv"]


def test_models_dir_prefers_the_checkout_and_falls_back_to_the_wheels_copy(tmp_path):
    from smajoint_mj.sim.model import MODELS_DIR, models_dir

    assert MODELS_DIR == ROOT / "models"  # this checkout (an editable install imports it from here)
    pkg = tmp_path / "site" / "smajoint_mj"
    (pkg / "models").mkdir(parents=True)
    assert models_dir(pkg) == pkg / "models"  # an installed wheel: no models/ beside the package
    (tmp_path / "site" / "models").mkdir()
    (tmp_path / "site" / "models" / "smajoint.xml").write_text("<mujoco/>")
    assert models_dir(pkg) == tmp_path / "site" / "models"  # a checkout


def _source_copy(tmp_path: Path) -> Path:
    """The sources as an sdist would have them (setuptools writes build/ and *.egg-info/ into the
    tree it builds, so never into the checkout)."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "MANIFEST.in", "README.md", "LICENSE"):
        if (ROOT / name).exists():
            shutil.copy2(ROOT / name, src / name)
    for name in (*OUR_TOP_LEVEL, "models"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "build", "*.o", "*.elf",
                                                                               "*.hex", "*.nbi", "*.nbc"))
    return src


@pytest.mark.slow
def test_a_wheel_installed_away_from_the_checkout_loads_the_model_and_makes_the_env(tmp_path):
    """``pip install .`` (a wheel, into a folder of its own) carries models/ as smajoint_mj/models/."""
    src = _source_copy(tmp_path)
    dist = tmp_path / "dist"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
                        "-w", str(dist), str(src)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    wheel = next(dist.glob("smajoint-*.whl"))
    site_dir = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        z.extractall(site_dir)
    assert {"smajoint_mj/models/smajoint.xml", "smajoint_mj/models/scene.xml", "smajoint_mj/models/README.md",
            "smajoint_mj/core/presets/paper-fit.toml", "hardware/PROTOCOL.md"} <= names
    for mechanism, mjcf in (("paper_joint", None), ("bias_spring", "bias_spring.xml"), ("finger", "finger.xml")):
        folder = f"smajoint_mj/models/{mechanism}/"  # each mechanism folder whole (docs/mechanisms.md)
        assert {folder + "mechanism.toml", folder + "README.md"} | ({folder + mjcf} if mjcf else set()) <= names
    assert not [n for n in names if n.endswith(".pth") or "/" not in n]  # nothing at site-packages' root
    code = ("import smajoint_mj, smajoint_mj.envs, gymnasium, smajoint_mj.sim.model as m; "
            f"assert smajoint_mj.__file__.startswith({str(site_dir)!r}), smajoint_mj.__file__; "
            "print(m.MODELS_DIR); print(m.load_model().njnt); "
            "import smajoint_mj.sim.mechanism as mm; assert sorted(mm.shipped_mechanisms()) == "
            "['bias_spring', 'finger', 'paper_joint']; mm.MechanismSim(mm.load_mechanism('finger')); "
            f"e = gymnasium.make({ENV_ID!r}); print(e.reset(seed=0)[0].shape)")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    # -I would drop the venv's site-packages too; PYTHONPATH puts the unpacked wheel before the
    # editable install, and the cwd (tmp_path) is not the checkout
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                       env={**env, "PYTHONPATH": str(site_dir)})
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.splitlines()
    assert lines[0] == str(site_dir / "smajoint_mj" / "models")
    assert int(lines[1]) >= 1 and lines[2] == "(14,)"
