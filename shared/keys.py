"""Key expressions. Every key starts with ``rtmba/<run>/`` so runs on one bus never cross."""

from __future__ import annotations

import re

_NAME = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")


def valid_name(name: str) -> bool:
    return bool(_NAME.match(name))


def check_name(what: str, name: str) -> str:
    """Run names and service ids become key chunks: no '/', '*', '$', '?' or '#'."""
    if not _NAME.match(name):
        raise ValueError(
            f"{what} {name!r} must be 1-64 characters of letters, digits, '_', '-' or '.'"
        )
    return name


class Keys:
    """All key expressions of one run."""

    def __init__(self, run: str) -> None:
        self.run = check_name("run name", run)
        self.root = f"rtmba/{run}"

    def env_description(self, env_id: str) -> str:
        return f"{self.root}/env/{env_id}/description"

    def env_observation(self, env_id: str) -> str:
        return f"{self.root}/env/{env_id}/observation"

    def env_action(self, env_id: str) -> str:
        return f"{self.root}/env/{env_id}/action"

    def env_seeds(self, env_id: str) -> str:
        return f"{self.root}/env/{env_id}/seeds"

    def experience(self, actor_id: str) -> str:
        return f"{self.root}/experience/{actor_id}"

    def experience_log(self, actor_id: str) -> str:
        """Queryable: ``<key>?from=A;to=B`` answers the actor's experiences A..B inclusive."""
        return f"{self.root}/experience_log/{actor_id}"

    def model(self, learner_id: str) -> str:
        return f"{self.root}/model/{learner_id}"

    def policy(self, planner_id: str) -> str:
        return f"{self.root}/policy/{planner_id}"

    def metrics(self, service: str, service_id: str) -> str:
        return f"{self.root}/metrics/{service}/{service_id}"

    def health(self, service: str, service_id: str) -> str:
        return f"{self.root}/health/{service}/{service_id}"

    def any(self, prefix: str) -> str:
        return f"{self.root}/{prefix}/**"
