"""What a service process weighs before it does any work: the resident set of the stack
every actor and env process runs on, one layer at a time.

Each layer is measured in a fresh Python process that also loads every layer before it,
and reports its peak resident set (VmHWM) after exercising what it loaded:

- ``python``: the interpreter, nothing imported;
- ``zenoh_session``: zenoh imported, a session open on a loopback port (multicast scouting
  off), a publisher and a subscriber on one key, 2,000 messages of 200 bytes through it;
- ``numpy``: numpy imported, a small array computed;
- ``numpy_random``: a numpy generator drawn from (``numpy.random`` loads on first use; the
  actor breaks ties and explores with one, the env steps its dynamics with one);
- ``msgpack``: msgpack imported, a message packed and unpacked;
- ``pydantic``: pydantic imported, one model declared and 1,000 dicts validated by it
  (pydantic builds its schema machinery on the first model declared);
- ``message_schemas``: the project's message, description and config models imported and an
  observation validated;
- ``actor_modules``, ``env_modules``: everything the actor's (the env's) service module
  imports.

Prints one JSON object: per layer the peak (``peak_mb``) and what it adds to the layer
before (``adds_mb``); and ``without_pydantic_mb``, the ``msgpack`` layer: the least an
actor or env process could weigh on this interpreter, zenoh and numpy without pydantic.

    python benchmarks/process_floor.py
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import REPO, child_env  # noqa: E402

PEAK = """
import re
status = open('/proc/self/status').read()
print(int(re.search(r'VmHWM:\\s+(\\d+)', status).group(1)))
"""

LAYERS: list[tuple[str, str]] = [
    ("python", ""),
    ("zenoh_session", """
import json, threading, zenoh
conf = zenoh.Config()
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:{port}"]))
session = zenoh.open(conf)
got = threading.Semaphore(0)
sub = session.declare_subscriber("floor/key", lambda sample: got.release())
pub = session.declare_publisher("floor/key")
for _ in range(2000):
    pub.put(b"x" * 200)
for _ in range(2000):
    got.acquire(timeout=10)
"""),
    ("numpy", """
import numpy as np
values = np.arange(3000.0).reshape(500, 6).max(axis=1).sum()
"""),
    ("numpy_random", """
rng = np.random.default_rng(1)
values = rng.random((500, 6)).max(axis=1).sum()
"""),
    ("msgpack", """
import msgpack
msgpack.unpackb(msgpack.packb({"state": [1.0] * 7, "seq": 1}))
"""),
    ("pydantic", """
from pydantic import BaseModel, Field
class Probe(BaseModel):
    seq: int = Field(ge=0)
    state: list[float]
    name: str = Field(min_length=1)
for i in range(1000):
    Probe.model_validate({"seq": i, "state": [1.0] * 7, "name": "a"})
"""),
    ("message_schemas", """
import shared.config, shared.description, shared.messages
shared.messages.Observation(run="r", env_id="e", seq=0, episode=0, step=0, state=[1.0] * 7)
"""),
]
BRANCHES: list[tuple[str, str]] = [
    ("actor_modules", "import services.actor.service\n"),
    ("env_modules", "import services.env.service\nimport services.env.registry\n"),
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _peak_mb(code: str) -> float:
    # os._exit: a zenoh session left open can hold the interpreter's exit.
    script = code.replace("{port}", str(_free_port())) + PEAK + "import os; os._exit(0)\n"
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         env=child_env(), cwd=REPO, timeout=120)
    if out.returncode != 0:
        raise SystemExit(f"a layer failed:\n{out.stderr}")
    return round(int(out.stdout.split()[-1]) / 1024, 1)


def main() -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    layers: dict[str, dict[str, float]] = {}
    code, before = "", 0.0
    for name, layer in LAYERS:
        code += layer
        peak = _peak_mb(code)
        layers[name] = {"peak_mb": peak, "adds_mb": round(peak - before, 1)}
        before = peak
    for name, branch in BRANCHES:
        peak = _peak_mb(code + branch)
        layers[name] = {"peak_mb": peak, "adds_mb": round(peak - before, 1)}
    print(json.dumps({"layers": layers, "without_pydantic_mb": layers["msgpack"]["peak_mb"],
                      "python": sys.version.split()[0]}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
