"""Two hosts on one Linux machine: network namespaces, a shaped link, the secure deployment.

Used by tests/integration/test_two_hosts.py and benchmarks/two_hosts.py (needs root, or
CAP_NET_ADMIN and CAP_SYS_ADMIN). ``Lab`` builds

    netns rtmba-robot-<pid>  10.231.0.1/30 --veth-- 10.231.0.2/30  netns rtmba-brain-<pid>

and nothing else: the namespaces have no route anywhere but their own /30 and their own
loopback, so no packet of a test can leave the machine. ``Deployment`` runs the secure
two-host deployment of deploy/secure/ in it (test secrets made at start): on the robot,
its router (TLS on loopback for env and actor, QUIC on loopback behind the proxy), a
``deploy.netproxy`` UDP proxy on 10.231.0.1:7448 that delays, jitters and drops the
QUIC datagrams, env and actor; on the brain, its router (linked to the robot's through
the proxy), learner and planner. Bandwidth is tbf on both ends of the veth; a cut is
``ip link set ... down``. A probe (an ``observer`` session on the robot) records the
size and one-way transfer time of every policy that crosses the link (the clocks are the
same machine's) and, every 2 s, the size and round trip of a model snapshot fetched
across it.

    python -m deploy.netlab probe --config OBSERVER.toml --run RUN --out FILE
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

REPO = Path(__file__).resolve().parents[1]
ROBOT_IP, BRAIN_IP, PREFIX = "10.231.0.1", "10.231.0.2", 30
ROUTER_PORT, PROXY_PORT = 7447, 7448


class LabUnavailable(RuntimeError):
    """This machine cannot build the namespaces (no privilege, no ip command)."""


def _run(*cmd: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(cmd), check=check, capture_output=True, text=True, timeout=20)


class Lab:
    """Two network namespaces joined by a veth pair; removed by :meth:`destroy`."""

    def __init__(self, tag: str | None = None) -> None:
        tag = tag or str(os.getpid())
        self.robot = f"rtmba-robot-{tag}"
        self.brain = f"rtmba-brain-{tag}"
        self.robot_if = f"rtmbaR{tag}"[:15]
        self.brain_if = f"rtmbaB{tag}"[:15]
        self.created = False

    def create(self) -> None:
        if shutil.which("ip") is None or shutil.which("tc") is None:
            raise LabUnavailable("the ip and tc commands (iproute2) are not installed")
        if os.geteuid() != 0:
            raise LabUnavailable("creating network namespaces needs root (CAP_NET_ADMIN)")
        probe = _run("ip", "netns", "add", self.robot, check=False)
        if probe.returncode != 0:
            raise LabUnavailable(f"ip netns add failed: {probe.stderr.strip()}")
        self.created = True
        try:
            _run("ip", "netns", "add", self.brain)
            _run("ip", "link", "add", self.robot_if, "type", "veth", "peer", "name",
                 self.brain_if)
            _run("ip", "link", "set", self.robot_if, "netns", self.robot)
            _run("ip", "link", "set", self.brain_if, "netns", self.brain)
            for ns, dev, ip in ((self.robot, self.robot_if, ROBOT_IP),
                                (self.brain, self.brain_if, BRAIN_IP)):
                _run("ip", "-n", ns, "addr", "add", f"{ip}/{PREFIX}", "dev", dev)
                _run("ip", "-n", ns, "link", "set", "lo", "up")
                _run("ip", "-n", ns, "link", "set", dev, "up")
        except subprocess.CalledProcessError as exc:
            self.destroy()
            raise LabUnavailable(f"{' '.join(exc.cmd)}: {exc.stderr.strip()}") from None

    def destroy(self) -> None:
        for ns in (self.robot, self.brain):
            _run("ip", "netns", "del", ns, check=False)  # takes its end of the veth along
        self.created = False

    def exec(self, ns: str, cmd: list[str]) -> list[str]:
        return ["ip", "netns", "exec", ns, *cmd]

    def shape_bandwidth(self, mbit: float | None) -> None:
        """tbf on both ends of the veth (``None`` removes it)."""
        for ns, dev in ((self.robot, self.robot_if), (self.brain, self.brain_if)):
            _run("ip", "netns", "exec", ns, "tc", "qdisc", "del", "dev", dev, "root",
                 check=False)
            if mbit is not None:
                _run("ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", dev, "root",
                     "tbf", "rate", f"{mbit:g}mbit", "burst", "32kb", "latency", "200ms")

    def qdisc(self) -> str:
        return _run("ip", "netns", "exec", self.robot, "tc", "-s", "qdisc", "show", "dev",
                    self.robot_if).stdout

    def cut(self) -> None:
        _run("ip", "-n", self.robot, "link", "set", self.robot_if, "down")

    def restore(self) -> None:
        _run("ip", "-n", self.robot, "link", "set", self.robot_if, "up")


class Starter(Protocol):
    def start(self, cmd: list[str], log: Path | None = None,
              **kwargs: Any) -> subprocess.Popen[bytes]: ...


class ProcGroup:
    """Starts processes in their own sessions; :meth:`reap` kills each whole group."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[bytes]] = []

    def start(self, cmd: list[str], log: Path | None = None,
              **kwargs: Any) -> subprocess.Popen[bytes]:
        out = log.open("ab") if log is not None else subprocess.DEVNULL
        env = {**os.environ, "PYTHONUNBUFFERED": "1",
               "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env,
                                start_new_session=True, cwd=REPO, **kwargs)
        self.procs.append(proc)
        return proc

    def reap(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        give_up = time.monotonic() + 8
        for proc in self.procs:
            try:
                proc.wait(timeout=max(0.1, give_up - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            if proc.poll() is None:
                proc.wait(timeout=5)


def rtmba(*args: str) -> list[str]:
    return [sys.executable, "-m", "rtmba", *args]


def read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def wait_for(predicate: Callable[[], bool], timeout_s: float, interval_s: float = 0.1) -> bool:
    give_up = time.monotonic() + timeout_s
    while time.monotonic() < give_up:
        if predicate():
            return True
        time.sleep(interval_s)
    return False


class Deployment:
    """The secure two-host deployment on a :class:`Lab`, link shaped as asked."""

    def __init__(self, lab: Lab, starter: Starter, root: Path, delay_ms: float = 20.0,
                 jitter_ms: float = 5.0, loss: float = 0.0, mbit: float | None = 10.0,
                 compression: bool = True, seed: int = 0) -> None:
        from deploy.secure.testbed import make_secrets, materialise

        self.lab, self.starter, self.root = lab, starter, root
        self.logs = root / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)
        etc = root / "etc"
        self.passwords = make_secrets(etc, [ROBOT_IP])
        # Shared memory off: both "hosts" are one machine, and zenoh would otherwise hand
        # every payload over 3 KiB from router to router through /dev/shm, around the link.
        link = {"transport/unicast/compression/enabled": compression,
                "transport/shared_memory/enabled": False}
        self.paths = materialise(etc, {
            "robot/router": {"router.listen": [f"tls/127.0.0.1:{ROUTER_PORT}",
                                               f"quic/127.0.0.1:{ROUTER_PORT}"],
                             "router.zenoh": link},
            "brain/router": {"router.connect": [f"quic/{ROBOT_IP}:{PROXY_PORT}"],
                             "router.zenoh": link},
        })
        self.proxy_stats = root / "proxy.json"
        self.probe_out = root / "probe.json"
        self.probe_proc: subprocess.Popen[bytes] | None = None
        self.shape = {"delay_ms": delay_ms, "jitter_ms": jitter_ms, "loss": loss,
                      "bandwidth_mbit": mbit, "compression": compression}
        self.seed = seed
        self.services: dict[str, subprocess.Popen[bytes]] = {}

    def log_tail(self, chars: int = 1500) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-chars:]}"
                         for p in sorted(self.logs.iterdir()))

    def start_network(self) -> None:
        lab, s = self.lab, self.starter
        self.lab.shape_bandwidth(self.shape["bandwidth_mbit"])
        s.start(lab.exec(lab.robot, rtmba("router", "--config", str(self.paths["robot/router"]))),
                log=self.logs / "robot-router.log")
        s.start(lab.exec(lab.robot, [
            sys.executable, "-m", "deploy.netproxy", "--listen", f"{ROBOT_IP}:{PROXY_PORT}",
            "--upstream", f"127.0.0.1:{ROUTER_PORT}",
            "--delay-ms", str(self.shape["delay_ms"]), "--jitter-ms", str(self.shape["jitter_ms"]),
            "--loss", str(self.shape["loss"]), "--seed", str(self.seed),
            "--stats", str(self.proxy_stats)]), log=self.logs / "netproxy.log")
        s.start(lab.exec(lab.brain, rtmba("router", "--config", str(self.paths["brain/router"]))),
                log=self.logs / "brain-router.log")

    def start_probe(self, run: str) -> None:
        """(Re)start the probe for run ``run``; its figures go to ``probe-<run>.json``."""
        self._stop(self.probe_proc)
        self.probe_out = self.root / f"probe-{run}.json"
        observer = self.root / "etc" / "robot" / "observer.toml"
        observer.write_text(
            f'[bus]\nconnect = ["tls/127.0.0.1:{ROUTER_PORT}"]\n'
            f'tls_root_ca = "{self.root / "etc" / "tls" / "ca.pem"}"\n'
            f'user = "observer"\n'
            f'password_file = "{self.root / "etc" / "secrets" / "observer.password"}"\n')
        self.probe_proc = self.starter.start(self.lab.exec(self.lab.robot, [
            sys.executable, "-m", "deploy.netlab", "probe", "--config", str(observer),
            "--run", run, "--out", str(self.probe_out)]), log=self.logs / f"probe-{run}.log")

    def probe(self) -> dict[str, Any]:
        return read_json(self.probe_out)

    def start_services(self, run: str, run_dir: Path, *, budgeted: bool, episodes: int | None,
                       max_steps: int | None, seed: int,
                       actor_after: Callable[[], bool] | None = None,
                       wait_s: float = 60.0) -> None:
        """env on the robot, learner and planner on the brain; the actor once
        ``actor_after()`` holds (e.g. the first policy crossed the link)."""
        lab = self.lab
        if budgeted:
            text = self.paths["brain/planner"].read_text()
            if "rollouts" not in text:
                self.paths["brain/planner"].write_text(
                    text.replace("[actor]\n", "[actor]\nrollouts = 1\n"))
        else:
            text = self.paths["brain/planner"].read_text()
            self.paths["brain/planner"].write_text(text.replace("rollouts = 1\n", ""))
        common = ["--run", run, "--seed", str(seed)]
        env_args = [*common]
        if episodes is not None:
            env_args += ["--episodes", str(episodes)]
        if max_steps is not None:
            env_args += ["--max-steps", str(max_steps)]
        plan = [("env", lab.robot, "robot/env", env_args),
                ("learner", lab.brain, "brain/learner", common),
                ("planner", lab.brain, "brain/planner", common)]
        for name, ns, key, extra in plan:
            self.services[name] = self.starter.start(lab.exec(ns, rtmba(
                name, "--config", str(self.paths[key]), *extra,
                "--run-dir", str(run_dir / name))), log=self.logs / f"{run}-{name}.log")
        if actor_after is not None and not wait_for(actor_after, wait_s, 0.2):
            raise RuntimeError("the first policy did not cross the link within "
                               f"{wait_s:g} s\n{self.log_tail()}")
        actor = ["--rollouts", "1"] if budgeted else []
        self.services["actor"] = self.starter.start(lab.exec(lab.robot, rtmba(
            "actor", "--config", str(self.paths["robot/actor"]), *common, *actor,
            "--run-dir", str(run_dir / "actor"))), log=self.logs / f"{run}-actor.log")

    @staticmethod
    def _stop(*procs: subprocess.Popen[bytes] | None) -> None:
        for proc in procs:
            if proc is not None and proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for proc in procs:
            if proc is None:
                continue
            try:
                proc.wait(timeout=8)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()

    def stop_services(self) -> None:
        """Actor first, then the others, then the probe (its figures stay on disk)."""
        self._stop(self.services.get("actor"))
        self._stop(*(self.services.get(n) for n in ("planner", "learner", "env")))
        self._stop(self.probe_proc)
        self.probe_proc = None
        self.services.clear()


def service_metrics(run_dir: Path, name: str) -> dict[str, Any]:
    data = read_json(run_dir / name / "metrics" / f"{name}.json")
    data.pop("_state", None)
    return data


# -- the probe ---------------------------------------------------------------------------

def _percentiles(values: list[float]) -> dict[str, float]:
    if not values:
        return {"n": 0}
    v = sorted(values)

    def at(p: float) -> float:
        return round(v[min(len(v) - 1, int(p / 100 * len(v)))], 2)

    return {"n": len(v), "p50": at(50), "p90": at(90), "p99": at(99), "max": round(v[-1], 2)}


def probe(config: str, run: str, out: Path) -> int:
    """Policies crossing the link (size, one-way ms); a model fetched across every 2 s."""
    from shared.bus import open_bus
    from shared.codec import decode
    from shared.config import load
    from shared.service import StopFlag

    stop = StopFlag()
    stop.install()
    bus = open_bus(load(config).bus, run, "probe")
    lock = threading.Lock()
    policy_bytes: list[int] = []
    policy_ms: list[float] = []
    model_bytes: list[int] = []
    model_ms: list[float] = []
    last_policy: dict[str, Any] = {}

    def on_policy(data: bytes) -> None:
        now = time.time()
        try:
            msg = decode(data)
        except Exception:  # noqa: BLE001 - a probe never dies of a payload
            return
        with lock:
            policy_bytes.append(len(data))
            policy_ms.append((now - float(msg.get("t", now))) * 1e3)
            last_policy.update(version=msg.get("version"), model_version=msg.get("model_version"),
                               full=msg.get("full"), received=now)

    bus.subscribe_bytes(f"{bus.keys.root}/policy/**", on_policy)

    def write() -> None:
        with lock:
            summary = {
                "policies": len(policy_bytes),
                "policy_bytes": _percentiles([float(b) for b in policy_bytes]),
                "policy_transfer_ms": _percentiles(policy_ms),
                "models_fetched": len(model_bytes),
                "model_bytes": _percentiles([float(b) for b in model_bytes]),
                "model_fetch_rtt_ms": _percentiles(model_ms),
                "last_policy": dict(last_policy), "t": time.time(),
            }
        tmp = out.with_suffix(".tmp")
        tmp.write_text(json.dumps(summary, indent=1))
        os.replace(tmp, out)

    next_model = time.monotonic() + 2.0
    while not stop.wait(0.5):
        if time.monotonic() >= next_model:
            next_model = time.monotonic() + 2.0
            started = time.perf_counter()
            for payload in bus.get_bytes(f"{bus.keys.root}/model/*", timeout_s=5.0):
                with lock:
                    model_bytes.append(len(payload))
                    model_ms.append((time.perf_counter() - started) * 1e3)
        write()
    write()
    bus.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("probe", help="record policies and models crossing the link")
    p.add_argument("--config", required=True)
    p.add_argument("--run", required=True)
    p.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    return probe(args.config, args.run, args.out)


if __name__ == "__main__":
    raise SystemExit(main())
