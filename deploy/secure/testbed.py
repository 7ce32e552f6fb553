"""Materialise the secure two-host deployment of ``deploy/secure/`` with test secrets.

    python -m deploy.secure.testbed OUT [--robot-address 192.0.2.10]

writes under OUT a test CA and the routers' certificates (``make-test-certs.sh``), one
random password per user (``secrets/<user>.password``), the routers' ``user:password``
files, and a copy of every ``deploy/secure/{robot,brain}/*.toml`` with ``/etc/rtmba``
replaced by OUT (and any endpoint overrides given). Tests use it with loopback or
network-namespace addresses; everything it writes is throw-away test material.
"""

from __future__ import annotations

import argparse
import os
import secrets
import subprocess
import tomllib
from pathlib import Path
from typing import Any

import tomli_w

HERE = Path(__file__).resolve().parent
CERT_SCRIPT = HERE / "make-test-certs.sh"
USERS = {"robot": ["env", "actor", "brain-router", "observer"], "brain": ["learner", "planner"]}
FILES = {"robot": ["router", "env", "actor"], "brain": ["router", "learner", "planner"]}


def _write_secret(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(text)


def make_secrets(out: Path, robot_addresses: list[str]) -> dict[str, str]:
    """Certificates, passwords and users files; returns user -> password."""
    sans = ",".join(robot_addresses)
    subprocess.run(["sh", str(CERT_SCRIPT), str(out / "tls"),
                    f"robot-router={sans}" if sans else "robot-router", "brain-router"],
                   check=True, capture_output=True)
    passwords: dict[str, str] = {}
    for host, users in USERS.items():
        lines = []
        for user in users:
            passwords[user] = secrets.token_urlsafe(18)
            _write_secret(out / "secrets" / f"{user}.password", passwords[user] + "\n")
            lines.append(f"{user}:{passwords[user]}")
        _write_secret(out / f"{host}-users.txt", "\n".join(lines) + "\n")
    return passwords


def _relocate(value: Any, out: Path) -> Any:
    if isinstance(value, str) and value.startswith("/etc/rtmba/"):
        return str(out / value.removeprefix("/etc/rtmba/"))
    if isinstance(value, dict):
        return {k: _relocate(v, out) for k, v in value.items()}
    if isinstance(value, list):
        return [_relocate(v, out) for v in value]
    return value


def materialise(out: Path, overrides: dict[str, dict[str, Any]] | None = None) -> dict[str, Path]:
    """Copies of the committed configs pointing at OUT; ``overrides`` maps
    ``"robot/router"`` to dotted keys (``{"router.listen": [...]}``). Returns name -> path."""
    paths: dict[str, Path] = {}
    for host, names in FILES.items():
        for name in names:
            key = f"{host}/{name}"
            data = _relocate(tomllib.loads((HERE / host / f"{name}.toml").read_text()), out)
            for dotted, value in (overrides or {}).get(key, {}).items():
                node = data
                *parents, leaf = dotted.split(".")
                for part in parents:
                    node = node.setdefault(part, {})
                node[leaf] = value
            path = out / host / f"{name}.toml"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(tomli_w.dumps(data))
            paths[key] = path
    return paths


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--robot-address", default="192.0.2.10")
    args = parser.parse_args()
    make_secrets(args.out, [args.robot_address])
    for key, path in materialise(args.out).items():
        print(f"{key}: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
