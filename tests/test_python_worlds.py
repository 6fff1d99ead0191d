"""The project installs in both Python worlds of ROS 2 Jazzy, and its install prints no warnings.

- Python 3.11 with the ros-jazzy-* wheels of PyPI (the ros-wheels extra): the venv the
  rest of the suite runs in.
- Python 3.12, Jazzy's own (Ubuntu 24.04, a sourced /opt/ros/jazzy): no /opt/ros/jazzy
  exists here, so what is verified is the part that does not need ROS: under a 3.12
  interpreter the project's wheel builds and installs (its Requires-Python admits 3.12),
  and the PICE core and gait-feature test files pass against that install with the
  pinned numpy, scipy, osqp, pydantic and PyYAML (installed once into a 3.12 venv kept
  under .venv/, keyed by those pins). Not verified here: rclpy and the message
  packages of an apt Jazzy, pybullet (no cp312 wheel; pip compiles it), matplotlib,
  rosbags and mcap under 3.12.
- ``make`` picks the ROS by ROS_DISTRO: the Makefile's commands for each case (``make -n``).
"""

from __future__ import annotations

import glob
import hashlib
import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
# What the 3.12 check installs: the pins of the algorithm modules' dependencies, and pytest.
PURE_DEPENDENCIES = ("numpy", "scipy", "osqp", "pydantic", "PyYAML", "pytest", "filelock")  # filelock: conftest
PY312_TESTS = ["tests/test_pice_core.py", "tests/test_features.py"]


def _pin(name: str) -> str:
    pins = PYPROJECT["project"]["dependencies"] + PYPROJECT["project"]["optional-dependencies"]["dev"]
    return next(p for p in pins if re.split("[=<>]", p)[0].lower() == name.lower())


def _python312() -> str | None:
    found = shutil.which("python3.12")
    candidates = [found] if found else []
    candidates += sorted(glob.glob(os.path.expanduser("~/.pyenv/versions/3.12*/bin/python3.12")))
    for candidate in candidates:
        probe = subprocess.run([candidate, "-c", "import sys; print(sys.version_info[:2] == (3, 12))"],
                               capture_output=True, text=True)
        if probe.stdout.strip() == "True":
            return candidate
    return None


def test_wheel_builds_without_warnings_and_holds_every_yaml(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "-v", "--no-deps", "--no-build-isolation",
                            "-w", str(tmp_path), str(ROOT)],
                           capture_output=True, text=True, env=env, timeout=300)
    assert built.returncode == 0, built.stdout[-3000:] + built.stderr[-3000:]
    output = built.stdout + built.stderr
    # setuptools' deprecation and package-data warnings are Python warning classes ("...Warning");
    # distutils-style ones start "warning:". pip's own notices about this machine's index
    # configuration ("WARNING: Location ...") are neither.
    noisy = [line for line in output.splitlines() if "Warning" in line or "warning:" in line]
    assert not noisy, "\n".join(noisy[:20])
    wheel = next(tmp_path.glob("kneesim-*.whl"))
    packaged = {name for name in zipfile.ZipFile(wheel).namelist() if name.endswith(".yaml")}
    expected = set()
    for path in (ROOT / "src").glob("*/*/config/**/*.yaml"):  # src/<dist>/<package>/config/...
        expected.add(path.relative_to(ROOT / "src" / path.relative_to(ROOT / "src").parts[0]).as_posix())
    assert expected and expected <= packaged, sorted(expected - packaged)


def _venv312(python: str) -> Path:
    """A 3.12 venv with the pinned PURE_DEPENDENCIES, made once per set of pins (40 s), kept in .venv/."""
    pins = sorted(_pin(name) for name in PURE_DEPENDENCIES) + ["setuptools==" + setuptools_version()]
    venv = Path(sys.prefix) / f".py312-{hashlib.sha1(' '.join(pins).encode()).hexdigest()[:10]}"
    if not (venv / ".complete").exists():
        shutil.rmtree(venv, ignore_errors=True)
        subprocess.run([python, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
        # This venv's pip installs into the 3.12 one (pip --python): no pip bootstrap there.
        deps = subprocess.run([sys.executable, "-m", "pip", "--python", str(venv / "bin/python"), "install",
                               "--quiet", *pins], capture_output=True, text=True, timeout=900)
        assert deps.returncode == 0, deps.stderr[-3000:]
        (venv / ".complete").touch()
    return venv


def setuptools_version() -> str:
    import setuptools

    return setuptools.__version__


def test_non_ros_part_installs_and_passes_under_python312() -> None:
    python = _python312()
    if python is None:
        pytest.skip("no Python 3.12 interpreter on this machine (python3.12 on PATH or under ~/.pyenv)")
    venv = _venv312(python)
    # The project itself, built under 3.12: pip refuses it if Requires-Python excludes 3.12.
    project = subprocess.run([sys.executable, "-m", "pip", "--python", str(venv / "bin/python"), "install",
                              "--quiet", "--no-deps", "--no-build-isolation", "--force-reinstall", str(ROOT)],
                             capture_output=True, text=True, timeout=600)
    assert project.returncode == 0, project.stderr[-3000:]
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    ran = subprocess.run([str(venv / "bin/python"), "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          *PY312_TESTS, "-c", os.devnull, "--rootdir", str(ROOT)],
                         cwd=ROOT, capture_output=True, text=True, env=env, timeout=600)
    assert ran.returncode == 0, ran.stdout[-3000:] + ran.stderr[-3000:]
    assert re.search(r"\d+ passed", ran.stdout), ran.stdout[-500:]
    where = subprocess.run([str(venv / "bin/python"), "-c", "import sys, gait_sim, pice_tuner; "
                            "print(sys.version_info[:2]); print(gait_sim.__file__)"],
                           cwd=ROOT, capture_output=True, text=True, env=env, check=True).stdout.split("\n")
    assert where[0] == "(3, 12)"
    assert Path(where[1]).is_relative_to(venv), "the tests ran against the 3.12 install, not the source tree"


@pytest.mark.parametrize("sourced", [True, False], ids=["opt-ros-jazzy", "ros-wheels"])
def test_make_picks_the_ros_it_finds(sourced: bool) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_DISTRO", "MAKEFLAGS", "PYTHON")}
    if sourced:
        env["ROS_DISTRO"] = "jazzy"
    plan = subprocess.run(["make", "-n", "-B", ".venv/.installed"], cwd=ROOT, env=env, capture_output=True,
                          text=True, check=True).stdout
    venv = next(line for line in plan.splitlines() if " -m venv " in line)
    install = next(line for line in plan.splitlines() if "pip install" in line and "-e" in line)
    if sourced:
        assert "--system-site-packages" in venv and venv.startswith("/usr/bin/python3 ")
        assert "'.[dev]'" in install
        assert "the sourced ROS 2 Jazzy" in plan
    else:
        assert "--system-site-packages" not in venv
        assert "'.[dev,ros-wheels]'" in install
        assert "ros-jazzy-* wheels from PyPI" in plan
    extras = PYPROJECT["project"]["optional-dependencies"]
    assert all(d.startswith("ros-jazzy-") for d in extras["ros-wheels"])
    assert not [d for d in PYPROJECT["project"]["dependencies"] if d.startswith("ros-jazzy-")]
