"""The shipped deploy files: zenoh parses every json5 config, systemd units are complete."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
JSON5 = sorted(DEPLOY.glob("*/*.json5"))
UNITS = sorted((DEPLOY / "systemd").glob("*.service"))
PLACEHOLDER = re.compile(r"@[A-Z_]+@")


def get(cfg: zenoh.Config, key: str) -> object:
    return json.loads(cfg.get_json(key))


def test_every_expected_file_is_shipped() -> None:
    names = {p.relative_to(DEPLOY).as_posix() for p in DEPLOY.rglob("*") if p.is_file()}
    assert {
        "README.md",
        "zenoh/router.json5",
        "zenoh/slave-client.json5",
        "zenoh/master-client.json5",
        "secure/router.json5",
        "secure/slave.json5",
        "secure/master.json5",
        "secure/make-certs.sh",
        "systemd/teleop-router.service",
        "systemd/teleop-slave.service",
        "systemd/teleop-master.service",
    } <= names


@pytest.mark.parametrize("path", JSON5, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_json5_parses_with_scouting_off(path: Path) -> None:
    cfg = zenoh.Config.from_file(str(path))
    assert get(cfg, "scouting/multicast/enabled") is False
    assert get(cfg, "scouting/gossip/enabled") is False
    expected = "router" if path.stem == "router" else "client"
    assert get(cfg, "mode") == expected
    if expected == "client":
        assert get(cfg, "listen/endpoints") == [], "a client must not listen"
        assert len(get(cfg, "connect/endpoints")) == 1  # type: ignore[arg-type]
    else:
        assert get(cfg, "connect/endpoints") == []


def test_secure_router_closes_every_door() -> None:
    cfg = zenoh.Config.from_file(str(DEPLOY / "secure" / "router.json5"))
    assert get(cfg, "transport/link/protocols") == ["tls"]
    assert get(cfg, "transport/link/tls/enable_mtls") is True
    assert all(str(e).startswith("tls/") for e in get(cfg, "listen/endpoints"))  # type: ignore[attr-defined]
    assert get(cfg, "transport/auth/usrpwd/dictionary_file") == "@PKI_DIR@/users.txt"
    acl = get(cfg, "access_control")
    assert isinstance(acl, dict)
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    assert all(r["permission"] == "allow" for r in rules.values())
    policies = {p["id"]: p for p in acl["policies"]}
    assert set(policies) == {"master", "slave", "observer"}
    for policy in policies.values():
        assert set(policy["rules"]) <= set(rules), "a policy names an undefined rule"

    def puts(who: str) -> set[str]:
        return {
            k
            for r in policies[who]["rules"]
            if "put" in rules[r]["messages"] and rules[r]["flows"] == ["ingress"]
            for k in rules[r]["key_exprs"]
        }

    assert puts("master") == {"teleop/*/cmd"}
    assert puts("slave") == {"teleop/*/feedback", "teleop/*/state", "teleop/*/scan"}
    assert puts("observer") == set()
    # an identity is the certificate's common name AND the user name
    for s in acl["subjects"]:
        assert s["cert_common_names"] == [s["id"]] and s["usernames"] == [s["id"]]


@pytest.mark.parametrize("who", ["master", "slave"])
def test_secure_client_templates(who: str) -> None:
    text = (DEPLOY / "secure" / f"{who}.json5").read_text()
    assert set(PLACEHOLDER.findall(text)) == {"@PKI_DIR@", "@ROUTER_HOST@", "@PASSWORD@"}
    cfg = zenoh.Config.from_file(str(DEPLOY / "secure" / f"{who}.json5"))
    assert get(cfg, "transport/link/tls/connect_certificate") == f"@PKI_DIR@/{who}.pem"
    assert get(cfg, "transport/link/tls/enable_mtls") is True
    assert get(cfg, "transport/auth/usrpwd/user") == who


def test_make_certs_script_is_executable_bash() -> None:
    script = DEPLOY / "secure" / "make-certs.sh"
    assert script.stat().st_mode & 0o111, "make-certs.sh must be executable"
    assert script.read_text().startswith("#!/usr/bin/env bash\n")
    if shutil.which("bash"):
        subprocess.run(["bash", "-n", str(script)], check=True)


def parse_unit(path: Path) -> dict[str, dict[str, list[str]]]:
    """A systemd unit as section -> key -> values (keys may repeat)."""
    sections: dict[str, dict[str, list[str]]] = {}
    current: dict[str, list[str]] | None = None
    # a trailing backslash continues a line
    text = re.sub(r"\\\n\s*", " ", path.read_text())
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], {})
            continue
        assert current is not None, f"{path.name}:{n}: key outside a section"
        key, sep, value = line.partition("=")
        assert sep, f"{path.name}:{n}: not KEY=VALUE: {line!r}"
        current.setdefault(key, []).append(value)
    return sections


@pytest.mark.parametrize("path", UNITS, ids=lambda p: p.name)
def test_systemd_unit_has_required_keys(path: Path) -> None:
    unit = parse_unit(path)
    assert set(unit) == {"Unit", "Service", "Install"}
    service = unit["Service"]
    assert unit["Unit"]["Description"]
    assert service["User"] and service["User"] != ["root"]
    assert service["Restart"] == ["on-failure"]
    assert service["KillSignal"] == ["SIGTERM"]
    assert service["TimeoutStopSec"] == ["5"]
    assert unit["Install"]["WantedBy"] == ["multi-user.target"]
    (exec_start,) = service["ExecStart"]
    sub = path.stem.removeprefix("teleop-")
    assert re.fullmatch(rf"/\S+/\.venv/bin/teleop {sub}( .*)?", exec_start), exec_start
    if sub != "router":
        assert "--mode client" in exec_start and "--robot ${TELEOP_ROBOT}" in exec_start


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="needs systemd-analyze")
def test_systemd_units_verify(tmp_path: Path) -> None:
    # verify needs an existing executable; the venv path is the install's, not this machine's
    for path in UNITS:
        text = re.sub(r"/\S+/\.venv/bin/teleop", sys.executable, path.read_text())
        (tmp_path / path.name).write_text(text)
    result = subprocess.run(
        ["systemd-analyze", "verify", *(str(tmp_path / p.name) for p in UNITS)],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert result.returncode == 0 and not result.stderr.strip(), result.stderr


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl")
def test_make_certs_grows_a_site_and_rejects_bad_names(tmp_path: Path) -> None:
    script = str(DEPLOY / "secure" / "make-certs.sh")
    out = tmp_path / "pki"

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [script, "-o", str(out), *args], capture_output=True, text=True, timeout=30
        )

    assert run().returncode == 0  # default identities: master, slave
    ca = (out / "ca.pem").read_bytes()
    master = (out / "master.pem").read_bytes()
    second = run("-s", "teleop-router", "master", "slave", "robot2")
    assert second.returncode == 0, second.stderr
    assert (out / "ca.pem").read_bytes() == ca, "an existing CA must be reused"
    assert (out / "master.pem").read_bytes() == master, "existing certificates must be kept"
    users = dict(line.split(":") for line in (out / "users.txt").read_text().split())
    assert set(users) == {"master", "slave", "robot2"} and all(len(p) == 32 for p in users.values())
    for name in ("ca.key", "router.key", "master.key", "robot2.key", "users.txt"):
        assert (out / name).stat().st_mode & 0o077 == 0, f"{name} must be private"
    text = subprocess.run(
        ["openssl", "x509", "-in", str(out / "router.pem"), "-noout", "-ext", "subjectAltName"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "DNS:localhost" in text and "IP Address:127.0.0.1" in text
    assert "DNS:teleop-router" in text, "a new router name needs a new router certificate"
    subject = subprocess.run(
        ["openssl", "x509", "-in", str(out / "robot2.pem"), "-noout", "-subject"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "CN = robot2" in subject or "CN=robot2" in subject
    verify = subprocess.run(
        [
            "openssl",
            "verify",
            "-CAfile",
            str(out / "ca.pem"),
            str(out / "router.pem"),
            str(out / "robot2.pem"),
        ],
        capture_output=True,
        text=True,
    )
    assert verify.returncode == 0, verify.stdout + verify.stderr
    bad = run("no/slash")
    assert bad.returncode == 2 and "client name 'no/slash'" in bad.stderr
    assert run("router").returncode == 2, "'router' would overwrite the router's key"
