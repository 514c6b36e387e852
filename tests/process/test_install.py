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


def copy_sources_and_venv(tmp_path: Path) -> tuple[Path, Path]:
    """The sources the Dockerfile copies, in ``tmp_path/src``, and a fresh venv without pip."""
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
    return src, venv


@pytest.mark.slow
def test_a_wheel_install_runs_the_learned_policies(tmp_path: Path, endpoint: str) -> None:
    # The sources the Dockerfile copies, built and installed (not editable) into a fresh venv.
    src, venv = copy_sources_and_venv(tmp_path)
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


def dockerfile_pip_steps(extras: str) -> list[list[str]]:
    """The Dockerfile's ``pip install`` commands for build argument EXTRAS=``extras``, in order
    (its ``if [ -n "$EXTRAS" ]`` step only when ``extras`` is set)."""
    import shlex

    text = (REPO / "infra" / "Dockerfile").read_text()
    run = text[text.index("RUN set -e;") :].split("\nWORKDIR", 1)[0].replace("\\\n", " ")
    steps = []
    for part in run.split(";"):
        part = part.strip()
        if part.startswith("then "):
            if not extras:
                continue
            part = part.removeprefix("then ").strip()
        if part.startswith("pip install"):
            steps.append(shlex.split(part.replace("$EXTRAS", extras)))
    return steps


@pytest.mark.slow
def test_the_train_image_installs_the_cpu_torch_and_keeps_it(tmp_path: Path) -> None:
    # The train image's steps (EXTRAS=[train]) in a fresh venv: torch alone without its
    # dependencies, then swarm[train]. The CPU index (--index-url "$TORCH_INDEX") is left out:
    # this machine's pip configuration finds torch 2.13.0+cpu on disk. The second step is a dry
    # run (its resolution: a real install of every dependency would take minutes).
    steps = dockerfile_pip_steps("[train]")
    assert len(steps) == 2
    assert [step[-1] for step in dockerfile_pip_steps("")] == ["."]  # the robots' image
    torch_step, swarm_step = steps
    assert torch_step[torch_step.index("--index-url") + 1] == "$TORCH_INDEX"
    assert "--no-deps" in torch_step and torch_step[-1] == "torch"
    assert swarm_step[-1] == ".[train]"
    src, venv = copy_sources_and_venv(tmp_path)
    pip = [sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python")]
    i = torch_step.index("--index-url")
    # --no-compile: byte-compiling torch's sources is most of the install's time here (45 s of
    # 60); what is installed, and what the next step then resolves, is the same.
    run([*pip, *torch_step[1:i], *torch_step[i + 2 :], "-q", "--no-compile"], src, 300)
    probe = "import importlib.metadata as m; print(m.version('torch'))"
    torch = run([str(venv / "bin" / "python"), "-c", probe], src, 30).stdout.strip()
    assert torch.split("+")[0] == "2.13.0", torch
    report = tmp_path / "report.json"
    run([*pip, *swarm_step[1:], "-q", "--dry-run", "--report", str(report)], src, 300)
    install = {
        r["metadata"]["name"].lower(): r["metadata"]["version"]
        for r in json.loads(report.read_text())["install"]
    }
    assert "torch" not in install, install  # the CPU build already satisfies the pin
    assert not [n for n in install if n.startswith("nvidia")], install  # no CUDA
    lines = (REPO / "constraints.txt").read_text().splitlines()
    pins = dict(line.lower().split("==") for line in lines if "==" in line)
    for name in ("tensorboard", "sympy", "networkx", "filelock", "numpy", "eclipse-zenoh"):
        assert install.get(name) == pins[name], name
    assert install["swarm"] == "0.1.0"
