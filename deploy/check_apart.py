"""A run's config checked in a child process (``python -m deploy.check_apart``), for the
supervisor of a run on the bus.

Checking builds the env, resolves the agent's options against it and builds the learner
once, which loads the learner's and planner's modules (numba, scipy: about 60 MB resident).
The supervisor stays up for the whole run and needs none of them, so it asks a child: the
config goes in on stdin as JSON with the planner the user chose, the checked config and
why the env's description chose what it did come back on stdout; a config the agent
cannot run, or an env or option value that is refused, exits 2 with the message on stderr.
"""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

from deploy.config_check import checked
from shared.config import Config, ConfigError, build

REFUSED = 2


def checked_apart(config: Config, planner_chosen: str | None) -> tuple[Config, str]:
    """:func:`deploy.config_check.checked` of ``config``, run in a child process."""
    request = json.dumps({"config": config.model_dump(mode="json", exclude_none=True),
                          "planner": planner_chosen})
    proc = subprocess.run([sys.executable, "-m", "deploy.check_apart"], input=request,
                          capture_output=True, text=True, check=False)
    if proc.returncode == REFUSED:
        raise ConfigError(proc.stderr.strip())
    if proc.returncode != 0:
        raise RuntimeError(f"checking the config failed (exit {proc.returncode}): "
                           f"{proc.stderr.strip()[-2000:]}")
    reply: dict[str, Any] = json.loads(proc.stdout)
    return build(reply["config"], "rtmba run"), str(reply["why"])


def main() -> int:
    request = json.loads(sys.stdin.read())
    try:
        config, why = checked(build(request["config"], "rtmba run"), request["planner"])
    except (ConfigError, ValueError) as exc:  # what `rtmba run` reports as a bad setting
        print(str(exc), file=sys.stderr)
        return REFUSED
    print(json.dumps({"config": config.model_dump(mode="json", exclude_none=True),
                      "why": why}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
