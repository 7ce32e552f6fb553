"""The env flags ``rtmba run`` and ``rtmba env`` share, turned into env options. Kept apart
and light: every service process reads its flags through the CLI."""

from __future__ import annotations

import argparse


def user_env_options(args: argparse.Namespace) -> dict[str, str]:
    """``--env-opt`` plus the gymnasium-adapter flags, as env options."""
    options = dict(args.env_opt)
    for key, value in args.range:
        options[f"range.{key}"] = value
    if args.bins is not None:
        options["bins"] = str(args.bins)
    if args.decode:
        options["decode"] = args.decode
    return options
