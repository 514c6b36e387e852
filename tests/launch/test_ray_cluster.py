"""`--cluster` values, the endpoint each node dials, and the one-line errors (no Ray started)."""

from __future__ import annotations

import sys

import pytest

from swarm.cli import main
from swarm.config import ConfigError
from swarm.launch.ray_cluster import (
    RAY_INSTALL,
    ClusterSpec,
    dial_endpoint,
    import_ray,
    parse_cluster,
    run_ray_train,
)
from swarm.launch.train import plan_train, train_roles
from swarm.learn.config import TrainConfig


@pytest.mark.parametrize(
    ("value", "spec"),
    [
        ("", ClusterSpec()),
        ("ray", ClusterSpec("ray")),
        ("ray:auto", ClusterSpec("ray", "auto")),
        ("ray:10.0.0.5:6379", ClusterSpec("ray", "10.0.0.5:6379")),
        ("ray:head.local:6379", ClusterSpec("ray", "head.local:6379")),
        ("ray://head:10001", ClusterSpec("ray", "ray://head:10001")),
        ("ray://head", ClusterSpec("ray", "ray://head")),
        ("ray://[fd00::5]:10001", ClusterSpec("ray", "ray://[fd00::5]:10001")),
    ],
)
def test_cluster_values(value: str, spec: ClusterSpec) -> None:
    assert parse_cluster(value) == spec
    assert spec.client == value.startswith("ray://")


@pytest.mark.parametrize(
    "value", ["slurm", "ray:", "ray:head", "ray://", "ray:head:port", "ray://a b:1", "Ray"]
)
def test_bad_cluster_values_name_the_option(value: str) -> None:
    with pytest.raises(ConfigError, match=r"^--cluster must be ray, ") as exc:
        parse_cluster(value)
    assert "\n" not in str(exc.value)


def test_the_router_host_dials_loopback_and_other_hosts_its_ip() -> None:
    here, there = "10.0.0.1", "10.0.0.2"
    assert dial_endpoint("tcp/0.0.0.0:7448", here, here) == "tcp/127.0.0.1:7448"
    assert dial_endpoint("tcp/127.0.0.1:7448", here, here) == "tcp/127.0.0.1:7448"
    assert dial_endpoint("tcp/0.0.0.0:7448", here, there) == "tcp/10.0.0.1:7448"
    assert dial_endpoint("tls/0.0.0.0:7448", here, there) == "tls/10.0.0.1:7448"
    assert dial_endpoint("tcp/[::]:7448", "fd00::1", "fd00::2") == "tcp/[fd00::1]:7448"
    assert dial_endpoint("tcp/10.0.0.1:7448", here, there) == "tcp/10.0.0.1:7448"


@pytest.mark.parametrize("listen", ["tcp/127.0.0.1:7448", "tcp/localhost:7448", "tcp/[::1]:7448"])
def test_a_router_on_loopback_is_refused_for_another_host(listen: str) -> None:
    with pytest.raises(ConfigError, match=r"out of reach.*--listen tcp/0\.0\.0\.0:7448$"):
        dial_endpoint(listen, "10.0.0.1", "10.0.0.2")


def test_a_malformed_listen_names_the_option() -> None:
    with pytest.raises(ConfigError, match=r"^--listen must be PROTO/HOST:PORT"):
        dial_endpoint("127.0.0.1:7448", "10.0.0.1", "10.0.0.2")


def test_no_ray_is_one_line_naming_the_extra(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(ConfigError, match="needs Ray") as exc:
        import_ray()
    assert RAY_INSTALL in str(exc.value) and "[cluster]" in RAY_INSTALL
    assert main(["train", "--cluster", "ray", "--out", "unused"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"swarm train: error: {exc.value}"


def test_a_bad_cluster_on_the_command_line_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--cluster", "slurm"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("swarm train: error: --cluster must be"), err


def test_a_numbered_gpu_is_refused_before_ray_starts(tmp_path) -> None:
    import ray

    cfg = TrainConfig(device="cuda:1", out=str(tmp_path))
    with pytest.raises(ConfigError, match="use --device cuda"):
        run_ray_train(cfg)
    assert not ray.is_initialized()


def test_every_launcher_plans_the_same_roles() -> None:
    cfg = TrainConfig(actors=3)
    names = [name for name, _, _ in train_roles(cfg)]
    assert names == ["learner/train", "actor/actor0", "actor/actor1", "actor/actor2"]
    assert [name for name, _ in plan_train(cfg, "tcp/127.0.0.1:7448")] == ["router/router", *names]


def test_importing_the_launcher_and_the_cli_imports_no_ray() -> None:
    import subprocess

    code = "import sys, swarm.cli, swarm.launch.ray_cluster; sys.exit('ray' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
