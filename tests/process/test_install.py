"""A non-editable install (what infra/Dockerfile builds) finds the shipped models."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def test_the_listed_packages_are_the_trees() -> None:
    # pyproject.toml lists its packages (so that models/ can be mapped to swarm.models): every
    # folder of Python files under swarm/ and agents/ must be listed there, or a wheel lacks it.
    setuptools = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = {
        ".".join(folder.relative_to(REPO).parts)
        for top in ("swarm", "agents")
        for folder in {module.parent for module in (REPO / top).rglob("*.py")}
    }
    listed = set(setuptools["packages"])
    assert found - listed == set(), "add these to [tool.setuptools] packages in pyproject.toml"
    assert listed - found == {"swarm.models"}, "listed in pyproject.toml but not in the tree"
    assert setuptools["package-dir"] == {"swarm.models": "models"}
    assert (REPO / "models" / "__init__.py").is_file()


def dockerfile_sources() -> list[str]:
    """What infra/Dockerfile copies into its build folder (``COPY SRC... DEST``)."""
    lines = (REPO / "infra" / "Dockerfile").read_text().splitlines()
    return [src for line in lines if line.startswith("COPY ") for src in line.split()[1:-1]]


def run(cmd: list[str], cwd: Path, timeout: float) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{cmd}: exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return proc


@pytest.mark.slow
def test_a_wheel_install_runs_the_learned_policies(tmp_path: Path, endpoint: str) -> None:
    # The sources the Dockerfile copies, built and installed (not editable) into a fresh venv.
    src = tmp_path / "src"
    src.mkdir()
    for name in dockerfile_sources():
        if (REPO / name).is_dir():
            ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
            shutil.copytree(REPO / name, src / name, ignore=ignore)
        else:
            shutil.copy2(REPO / name, src / name)
    venv = tmp_path / "venv"
    run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp_path, 60)
    python = venv / "bin" / "python"
    pip = [sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps"]
    run([*pip, "-c", str(src / "constraints.txt"), str(src)], tmp_path, 240)
    # Its dependencies come from this venv (a path entry: this venv's .pth files, the editable
    # swarm's among them, are not read), swarm itself only from the wheel.
    proc = run([str(python), "-c", "import site; print(site.getsitepackages()[0])"], tmp_path, 30)
    site = Path(proc.stdout.strip())
    deps = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    (site / "_test_deps.pth").write_text("".join(f"{p}\n" for p in deps))
    probe = (
        "import json, swarm; from swarm.policy.registry import model_path;"
        "print(json.dumps([swarm.__file__, str(model_path('', 'reach'))]))"
    )
    swarm_file, reach = json.loads(run([str(python), "-c", probe], tmp_path, 30).stdout)
    assert Path(swarm_file).is_relative_to(site), swarm_file
    assert Path(reach) == site / "swarm" / "models" / "reach.safetensors"

    # From a folder that is not the repository: the followers load the shipped DQN models.
    out = tmp_path / "run"
    # 3 s: too short to reach the target, which is not the point here (--strict false).
    cmd = [str(venv / "bin" / "swarm"), "up", "--followers", "1", "--duration", "3", "--quiet"]
    run([*cmd, "--strict", "false", "--out", str(out), "--listen", endpoint], tmp_path, 120)
    metrics = json.loads((out / "metrics.json").read_text())
    assert all(not e["unexpected"] and e["returncode"] == 0 for e in metrics["processes"].values())
    assert metrics["problems"] in ([], ["never reached its target: f1"]), metrics["problems"]
    assert metrics["config"]["policy"] == "dqn"
    assert metrics["config"]["follower"]["policy"] == "dqn"
    assert metrics["config"]["follower"]["reach_model"] == ""  # the shipped ones
    assert not metrics["processes"]["follower/f1"]["unexpected"]
