"""The startup hook: ``gymnasium.make("smajoint/Joint-v0")`` in a fresh interpreter with nothing
imported first, the switch that turns it off, and the .pth the build backend puts in the wheel."""
from __future__ import annotations

import base64
import hashlib
import os
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "build_backend"))
import smajoint_build  # noqa: E402  (the in-tree build backend: pyproject's backend-path)

from smajoint_mj.gym_hook import DISABLE_VAR, ENV_ID  # noqa: E402

# Before `import gymnasium`, nothing heavy may have been loaded by the hook; after it, make() works.
MAKE = ("import sys; heavy = [m for m in ('smajoint_mj', 'numpy', 'mujoco', 'gymnasium') if m in sys.modules]; "
        "assert not heavy, heavy; import gymnasium; "
        f"e = gymnasium.make('{ENV_ID}'); obs, _ = e.reset(seed=0); print(e.unwrapped.__class__.__name__, obs.shape)")


def python(code: str, disable: bool = False, extra_env: dict | None = None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != DISABLE_VAR}
    env.update(extra_env or {})
    if disable:
        env[DISABLE_VAR] = "1"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env,
                          timeout=300)


def test_the_installed_hook_makes_the_env_with_nothing_imported():
    site_dirs = [*site.getsitepackages(), site.getusersitepackages()]
    assert any((Path(d) / smajoint_build.PTH_NAME).is_file() for d in site_dirs), (
        f"{smajoint_build.PTH_NAME} is not installed with smajoint in {sys.prefix}: reinstall with "
        "`pip install -e .` (the build backend in build_backend/ adds it)")
    out = python(MAKE)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["JointEnv", "(14,)"]
    # switched off, gymnasium knows nothing of the id: the hook was what registered it
    off = python(MAKE, disable=True)
    assert off.returncode != 0 and "NamespaceNotFound" in off.stderr, off.stdout + off.stderr


def _pth_dir(tmp_path: Path) -> Path:
    """A directory with the files the backend puts at the root of the wheel."""
    site_dir = tmp_path / "site"
    site_dir.mkdir()
    for name, data in smajoint_build.hook_files().items():
        (site_dir / name).write_bytes(data)
    return site_dir


def test_the_hook_the_backend_builds_registers_once_gymnasium_is_imported(tmp_path):
    # The .pth and the module exactly as the wheel gets them, from this tree's source (no reinstall
    # needed): read by site.addsitedir as site.py reads site-packages at startup.
    site_dir = _pth_dir(tmp_path)
    load = f"import site; site.addsitedir({str(site_dir)!r}); "
    out = python(load + MAKE)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["JointEnv", "(14,)"]
    off = python(load + MAKE, disable=True)
    assert off.returncode != 0 and "NamespaceNotFound" in off.stderr
    # gymnasium imported before the hook ran: it registers at once
    late = python(f"import gymnasium; {load}print('{ENV_ID}' in gymnasium.registry)")
    assert late.stdout.split() == ["True"], late.stderr


def test_an_error_inside_the_hook_never_breaks_the_import(tmp_path):
    # A "gymnasium" without a registry: the hook's register() raises inside the import; the import
    # must still succeed, and so must the interpreter.
    fake = tmp_path / "fake"
    (fake / "gymnasium").mkdir(parents=True)
    (fake / "gymnasium" / "__init__.py").write_text("VALUE = 42\n")
    site_dir = _pth_dir(tmp_path)
    code = (f"import sys; sys.path.insert(0, {str(fake)!r}); import site; site.addsitedir({str(site_dir)!r}); "
            "import gymnasium; print(gymnasium.VALUE, type(gymnasium.__spec__.loader).__name__, "
            "'exec_module' in vars(gymnasium.__spec__.loader))")
    out = python(code)
    assert out.returncode == 0, out.stderr
    # the module is gymnasium's own, its loader the normal one, no longer wrapped
    assert out.stdout.split() == ["42", "SourceFileLoader", "False"]


def test_the_backend_adds_the_files_and_their_record_lines(tmp_path):
    wheel = tmp_path / "demo-1.0-py3-none-any.whl"
    record = "demo/__init__.py,sha256=x,0\ndemo-1.0.dist-info/RECORD,,\n"
    with zipfile.ZipFile(wheel, "w") as z:
        z.writestr("demo/__init__.py", "")
        z.writestr("demo-1.0.dist-info/RECORD", record)
    smajoint_build.add_files(wheel)
    pth, module = smajoint_build.PTH_NAME, "smajoint_gym_hook.py"
    with zipfile.ZipFile(wheel) as z:
        data = {name: z.read(name) for name in (pth, module)}
        lines = z.read("demo-1.0.dist-info/RECORD").decode().splitlines()
        assert sorted(z.namelist()) == sorted(["demo/__init__.py", "demo-1.0.dist-info/RECORD", pth, module])
    assert data[pth].startswith(b"import ") and data[pth].count(b"\n") == 1  # site.py runs one "import" line
    assert data[module].endswith((ROOT / "smajoint_mj" / "gym_hook.py").read_bytes())
    # the wheel spec's hash: urlsafe base64 of the sha256, no padding; RECORD's own line stays last
    digest = {n: base64.urlsafe_b64encode(hashlib.sha256(d).digest()).rstrip(b"=").decode() for n, d in data.items()}
    assert lines == ["demo/__init__.py,sha256=x,0", f"{pth},sha256={digest[pth]},{len(data[pth])}",
                     f"{module},sha256={digest[module]},{len(data[module])}", "demo-1.0.dist-info/RECORD,,"]
    smajoint_build.add_files(wheel)  # idempotent: still one line per file
    with zipfile.ZipFile(wheel) as z:
        again = z.read("demo-1.0.dist-info/RECORD").decode().splitlines()
        assert again == lines and len(z.namelist()) == 4


def test_a_missing_hook_module_is_silent(tmp_path):
    # the .pth without its module (a half-removed install): no "Error processing line" at startup
    site_dir = tmp_path / "site"
    site_dir.mkdir()
    (site_dir / smajoint_build.PTH_NAME).write_text(smajoint_build.PTH_LINE)
    out = python(f"import site; site.addsitedir({str(site_dir)!r}); print('ok')")
    assert out.returncode == 0 and out.stdout.split() == ["ok"] and out.stderr == "", out.stderr


@pytest.mark.parametrize("value, off", [("1", True), ("yes", True), ("0", False), ("", False)])
def test_the_switch(value, off, monkeypatch):
    from smajoint_mj import gym_hook

    monkeypatch.setenv(DISABLE_VAR, value)
    assert gym_hook.disabled() is off


def test_models_dir_prefers_the_checkout_and_falls_back_to_the_wheels_copy(tmp_path):
    from smajoint_mj.sim.model import models_dir

    pkg = tmp_path / "site" / "smajoint_mj"
    (pkg / "models").mkdir(parents=True)
    assert models_dir(pkg) == pkg / "models"  # an installed wheel: no models/ beside the package
    (tmp_path / "site" / "models").mkdir()
    (tmp_path / "site" / "models" / "smajoint.xml").write_text("<mujoco/>")
    assert models_dir(pkg) == tmp_path / "site" / "models"  # a checkout


@pytest.mark.slow
def test_a_wheel_install_loads_the_model_without_the_checkout(tmp_path):
    """The wheel carries models/ as smajoint_mj/models/: a package unpacked away from the repo loads it."""
    import shutil
    import zipfile

    # from a copy of the sources: setuptools writes build/ and *.egg-info/ into the tree it builds
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "MANIFEST.in", "README.md", "LICENSE"):
        if (ROOT / name).exists():
            shutil.copy2(ROOT / name, src / name)
    for name in ("build_backend", "smajoint_mj", "controllers", "hardware", "models"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.o", "*.elf", "*.hex"))
    out = tmp_path / "dist"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
                        "-w", str(out), str(src)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    wheel = next(out.glob("smajoint-*.whl"))
    site_dir = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        assert {"smajoint_mj/models/smajoint.xml", "smajoint_mj/models/scene.xml"} <= set(z.namelist())
        z.extractall(site_dir)
    code = ("import smajoint_mj, smajoint_mj.sim.model as m; "
            f"assert smajoint_mj.__file__.startswith({str(site_dir)!r}), smajoint_mj.__file__; "
            "print(m.MODELS_DIR, m.load_model().njnt)")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                       env={**env, "PYTHONPATH": str(site_dir)})
    assert r.returncode == 0, r.stderr[-2000:]
    assert str(site_dir / "smajoint_mj" / "models") in r.stdout
