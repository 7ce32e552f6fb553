"""Renders docs/configuration.md from the configuration models, so the doc cannot drift.

    python -m rtmba.config_doc > docs/configuration.md
"""

from __future__ import annotations

import json
from typing import Any

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from rtmba.agents_cli import agents_markdown
from shared.config import Config

INTRO = """# Configuration

Every service reads one TOML file with a section per part of the system; `rtmba run`
writes the fully resolved one to `<run-dir>/config.toml`. Flags override the file.
Unknown keys, wrong types and out-of-range values stop the program at start with a
message naming the key (for example `actor.rate_hz: Input should be greater than 0`).
`deploy/single-host.toml` and `deploy/two-host/` are complete examples.

This page is generated from `shared/config.py` and the agents' option classes
(`python -m rtmba.config_doc`); `rtmba agents` prints the same options in a terminal.
"""


def _default(field: Any) -> str:
    if field.default_factory is not None:
        value = field.default_factory()
    elif field.default is PydanticUndefined:
        return "(required)"
    else:
        value = field.default
    if isinstance(value, BaseModel):
        return "(section)"
    return f"`{json.dumps(value)}`"


def _type(field: Any) -> str:
    text = str(field.annotation).replace("typing.", "").replace("<class '", "")
    return text.replace("'>", "").replace("|", "\\|")


def _limits(field: Any) -> str:
    parts = []
    for meta in field.metadata:
        for name, sign in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
            value = getattr(meta, name, None)
            if value is not None:
                parts.append(f"{sign} {value}")
    return ", ".join(parts)


def render() -> str:
    lines = [INTRO]
    for section, field in Config.model_fields.items():
        model = field.annotation
        assert isinstance(model, type) and issubclass(model, BaseModel)
        doc = (model.__doc__ or "").strip().splitlines()
        lines.append(f"\n## [{section}]\n")
        if doc and not doc[0].startswith("Usage docs"):
            lines.append(doc[0] + "\n")
        lines.append("| key | type | default | limits | meaning |")
        lines.append("|---|---|---|---|---|")
        for key, sub in model.model_fields.items():
            lines.append(f"| `{section}.{key}` | {_type(sub)} | {_default(sub)} | "
                         f"{_limits(sub)} | {sub.description or ''} |")
    lines.append("\n" + agents_markdown())
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(render(), end="")
