"""Making, reading, extending and exporting a secure profile; the bus options that use it."""

from __future__ import annotations

import json
import stat
from pathlib import Path

import pytest

from swarm.bus import Bus, BusError
from swarm.cli import main
from swarm.config import BusConfig, ConfigError
from swarm.launch.local import check_profile, run_buses
from swarm.security import make, pki
from swarm.security.profile import Profile, ProfileError


@pytest.fixture(scope="module")
def profile(tmp_path_factory: pytest.TempPathFactory) -> Profile:
    root = tmp_path_factory.mktemp("p") / "profile"
    ids = make.default_identities(followers=2, actors=1)
    return make.init(root, ids, hosts=["robots.lab", "10.1.0.1"], days=30)


def test_init_writes_a_ca_and_one_certificate_per_identity(profile: Profile) -> None:
    ca = pki.read_cert(profile.ca)
    for identity in profile.identities:
        cert = pki.read_cert(profile.cert(identity))
        info = pki.info(cert)
        assert info.common_name == identity and info.issuer == pki.info(ca).common_name
        assert 29 < info.days_left() <= 30
        cert.verify_directly_issued_by(ca)  # raises unless the CA signed it
        mode = stat.S_IMODE(profile.key(identity).stat().st_mode)
        assert mode == 0o600, f"{identity}'s key is readable by others"
    assert stat.S_IMODE(profile.ca_key.stat().st_mode) == 0o600
    router = pki.info(pki.read_cert(profile.cert("router")))
    assert set(router.hosts) == {"localhost", "127.0.0.1", "::1", "robots.lab", "10.1.0.1"}
    assert pki.info(pki.read_cert(profile.cert("follower/f1"))).hosts == ()


def test_each_zenoh_config_is_the_identitys_own(profile: Profile) -> None:
    f1 = json.loads(profile.zenoh_file("follower/f1").read_text())
    tls = f1["transport"]["link"]["tls"]
    assert f1["mode"] == "client" and f1["transport"]["link"]["protocols"] == ["tls"]
    assert tls["connect_certificate"] == str(profile.cert("follower/f1"))
    assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True
    assert "access_control" not in f1
    router = json.loads(profile.zenoh_file("router").read_text())
    assert router["mode"] == "router" and router["transport"]["link"]["tls"]["enable_mtls"]
    acl = router["access_control"]
    assert acl["default_permission"] == "deny"
    assert sorted(s["id"] for s in acl["subjects"]) == sorted(profile.identities)


def test_a_second_init_needs_force(profile: Profile) -> None:
    with pytest.raises(ProfileError, match="already holds a profile"):
        make.init(profile.root, ["router"])


def test_issue_adds_an_identity_to_the_certificates_and_the_acl(tmp_path: Path) -> None:
    root = tmp_path / "p"
    make.init(root, make.default_identities(followers=1, actors=0))
    before = pki.read_cert(Profile.load(root).cert("follower/f1")).serial_number
    grown = make.issue(root, ["follower/f2", "follower/f1"], days=10)
    assert "follower/f2" in grown.identities
    assert pki.read_cert(grown.cert("follower/f1")).serial_number != before  # renewed
    acl = json.loads(grown.zenoh_file("router").read_text())["access_control"]
    assert "follower/f2" in {s["id"] for s in acl["subjects"]}
    assert sorted(Profile.load(root).identities) == sorted(grown.identities)
    hosts = make.issue(root, [], hosts=["lab-router"])
    assert "lab-router" in pki.info(pki.read_cert(hosts.cert("router"))).hosts


def test_export_copies_one_hosts_files_without_the_ca_key(profile: Profile, tmp_path: Path) -> None:
    part = make.export(profile.root, ["follower/f1", "follower/f2"], tmp_path / "host")
    assert part.identities == ("follower/f1", "follower/f2")
    assert not part.ca_key.exists() and part.ca.read_bytes() == profile.ca.read_bytes()
    assert part.files_of("follower/f1")[0].read_bytes() == profile.cert("follower/f1").read_bytes()
    doc = json.loads(part.zenoh_file("follower/f2").read_text())
    assert doc["transport"]["link"]["tls"]["connect_private_key"] == str(part.key("follower/f2"))
    with pytest.raises(ProfileError, match="no certificate for tracker"):
        part.files_of("tracker")
    with pytest.raises(ProfileError, match="no certificate for follower/f9"):
        make.export(profile.root, ["follower/f9"], tmp_path / "other")


def test_settings_resolve_paths_under_the_directory_as_it_is_now(
    profile: Profile, tmp_path: Path
) -> None:
    moved = tmp_path / "moved"
    make.export(profile.root, ["follower/f1"], moved)
    settings = Profile.load(moved).settings("follower/f1", router=False)
    assert settings["transport/link/tls/connect_certificate"].startswith(str(moved.resolve()))


@pytest.mark.parametrize(
    ("change", "error"),
    [
        ({"version": 2}, "version must be 1"),
        ({"identities": ["follower"]}, "malformed"),
        ({"fleet": "a/b"}, "malformed"),
    ],
)
def test_a_malformed_profile_is_one_line(
    profile: Profile, tmp_path: Path, change: dict[str, object], error: str
) -> None:
    root = tmp_path / "bad"
    root.mkdir()
    (root / "profile.json").write_text(json.dumps({**profile.manifest(), **change}))
    with pytest.raises(ProfileError, match=error):
        Profile.load(root)
    with pytest.raises(ProfileError, match=r"no profile\.json"):
        Profile.load(tmp_path / "nothing")


@pytest.mark.parametrize(
    ("fields", "error"),
    [
        ({"connect": ("tcp/127.0.0.1:7447",)}, "--connect must be a tls/ endpoint"),
        ({"mode": "peer"}, "--mode peer cannot be used with --secure"),
        ({"zenoh_config": "z.json5"}, "--zenoh-config cannot be combined"),
        ({"multicast": True}, "--multicast cannot be used"),
    ],
)
def test_bus_options_that_would_bypass_the_profile_are_refused(
    fields: dict[str, object], error: str
) -> None:
    with pytest.raises(ConfigError, match=error):
        BusConfig(secure="p", **fields)  # type: ignore[arg-type]


def test_a_bus_of_another_fleet_or_without_its_certificate_does_not_open(
    profile: Profile,
) -> None:
    cfg = BusConfig(connect=("tls/127.0.0.1:1",), secure=str(profile.root), fleet="other")
    with pytest.raises(BusError, match="is for fleet 'default'"):
        Bus(cfg, "follower", "f1").open()
    cfg = BusConfig(connect=("tls/127.0.0.1:1",), secure=str(profile.root))
    with pytest.raises(BusError, match="no certificate for follower/f7"):
        Bus(cfg, "follower", "f7").open()


def test_a_local_run_on_the_profile_is_tls_and_checked_before_it_starts(profile: Profile) -> None:
    router, client = run_buses("tcp/0.0.0.0:7447", "default", str(profile.root))
    assert router.listen == ("tls/0.0.0.0:7447",) and client.connect == ("tls/127.0.0.1:7447",)
    assert client.secure == router.secure == str(profile.root)
    with pytest.raises(ConfigError, match="tcp/ or tls/"):
        run_buses("udp/127.0.0.1:7447", "default", str(profile.root))
    check_profile(str(profile.root), "default", ["router/router", "follower/f1", "learner/r1"])
    with pytest.raises(ConfigError, match="no certificate for follower/f3, follower/f4"):
        check_profile(str(profile.root), "default", ["follower/f3", "follower/f4"])


def test_the_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "cli"
    assert main(["secure", "init", str(root), "--followers", "1", "--actors", "0"]) == 0
    assert "keep" in capsys.readouterr().out
    assert main(["secure", "show", str(root)]) == 0
    shown = capsys.readouterr().out
    assert "follower/f1" in shown and "router" in shown and "hosts localhost" in shown
    assert main(["secure", "issue", str(root), "follower/f2"]) == 0
    assert main(["secure", "issue", str(root), "--all", "--days", "7"]) == 0
    capsys.readouterr()
    assert main(["secure", "issue", str(root), "robot/x"]) == 2
    assert "robot/x" in capsys.readouterr().err
    assert main(["secure", "init", str(tmp_path / "h"), "--host", "bad host!"]) == 2
    assert "--host" in capsys.readouterr().err
    assert main(["secure", "export", str(root), str(tmp_path / "x"), "follower/f2"]) == 0


def test_revoke_removes_the_identity_from_the_files_and_the_acl(tmp_path: Path) -> None:
    root = tmp_path / "p"
    make.init(root, make.default_identities(followers=2, actors=0))
    profile = make.revoke(root, ["follower/f2"])
    assert "follower/f2" not in Profile.load(root).identities
    assert not profile.cert("follower/f2").exists() and not profile.key("follower/f2").exists()
    acl = json.loads(profile.zenoh_file("router").read_text())["access_control"]
    assert "follower/f2" not in {s["id"] for s in acl["subjects"]}
    assert not any(r["id"].startswith("follower/f2:") for r in acl["rules"])
    with pytest.raises(ProfileError, match="cannot be revoked"):
        make.revoke(root, ["router"])
    with pytest.raises(ProfileError, match="no certificate for follower/f2"):
        make.revoke(root, ["follower/f2"])
    assert main(["secure", "revoke", str(root), "follower/f1"]) == 0
