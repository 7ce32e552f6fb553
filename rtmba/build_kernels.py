"""Compile the kernels a run calls ahead of time: ``python -m rtmba.build_kernels``.

Runs a short workload under numba's JIT (``--workload``: TEXPLORE on Taxi, its learner's
C4.5 forest and value iteration on it, through ``rtmba run --local``), then compiles every
kernel it called, for each argument types it was called with, into one extension module
beside :mod:`shared.kernels` (numba's ``pycc``; needs a C compiler), and writes
``compiled_kernels.json``: which compiled function serves which kernel for which argument
types, and the hashes of the sources they were compiled from (:mod:`shared.kernels` uses
none of them once a source changed). ``make`` runs this whenever a source under shared/,
services/ or rtmba/ changed. Kernels that draw from numba's generator stay with the JIT.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, cast

os.environ["RTMBA_KERNELS"] = "jit"  # before any kernel is looked up

import numpy as np  # noqa: E402

from shared import kernels  # noqa: E402

WORKLOADS = {
    "texplore": [
        ["--env", "taxi", "--agent", "texplore", "--steps", "400"],
    ],
}


def argument_spec(t: Any) -> dict[str, Any] | None:
    """A numba type as :func:`shared.kernels.args_check` reads it (None: not checkable)."""
    from numba.core import types
    from numba.np.numpy_support import as_dtype

    if isinstance(t, types.Literal):
        # Compiled for one value (numba types a jitted caller's constant argument so): the
        # check sees only the kind, so another value would run the wrong code.
        return None
    if isinstance(t, types.Array):
        return {"t": "array", "dtype": as_dtype(t.dtype).str, "ndim": t.ndim,
                "layout": t.layout, "mutable": bool(t.mutable)}
    if isinstance(t, types.Boolean):
        return {"t": "bool"}
    if isinstance(t, types.Integer):
        return {"t": "int"}
    if isinstance(t, types.Float):
        return {"t": "float"}
    if isinstance(t, types.BaseTuple):
        items = [argument_spec(x) for x in cast(Any, t).types]
        return None if any(i is None for i in items) else {"t": "tuple", "items": items}
    return None


def draws_random(k: kernels.Kernel, seen: set[str] | None = None) -> bool:
    """Whether a kernel or a kernel it calls uses numba's generator (``np.random``): a
    compiled module has its own, which the JIT's seeding would not reach, so such kernels
    stay with the JIT."""
    seen = set() if seen is None else seen
    if k.key in seen:
        return False
    seen.add(k.key)
    code = k.py_func.__code__
    if "random" in code.co_names:
        return True
    by_func = {c.py_func: c for c in kernels.registered()}
    # A callee is a global the kernel names: a kernel, or the dispatcher standing in for one.
    callees = (by_func.get(getattr(k.py_func.__globals__.get(n), "py_func", None))
               for n in code.co_names)
    return any(c is not None and draws_random(c, seen) for c in callees)


def _repo_imports(module: str) -> set[str]:
    """The project's modules ``module`` imports at its top level."""
    path = kernels.REPO / Path(*module.split("."))
    path = path.with_suffix(".py") if path.with_suffix(".py").is_file() else path / "__init__.py"
    out = set()
    for node in ast.parse(path.read_text()).body:
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        out |= {n for n in names if n.split(".")[0] in kernels.PACKAGES
                and kernels.source_hash(n) is not None}
    return out


def sources_of(modules: set[str]) -> dict[str, str]:
    """Hashes of ``modules`` and of every project module they import, transitively: a
    compiled kernel holds the constants and callees it read from them."""
    seen: set[str] = set()
    todo = list(modules)
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        todo.extend(_repo_imports(m) - seen)
    hashes = {m: kernels.source_hash(m) for m in sorted(seen)}
    return {m: h for m, h in hashes.items() if h is not None}


def run_workload(name: str) -> None:
    from rtmba.cli import main as rtmba_main  # the product's own command
    with tempfile.TemporaryDirectory() as tmp:
        for i, args in enumerate(WORKLOADS[name]):
            code = rtmba_main(["run", "--local", *args, "--seed", "1", "--quiet",
                               "--run-dir", str(Path(tmp) / f"run{i}")])
            if code != 0:
                raise SystemExit(f"the workload `rtmba run --local {' '.join(args)}` "
                                 f"failed ({code})")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--workload", choices=sorted(WORKLOADS), default="texplore")
    p.add_argument("--out", type=Path, default=Path(kernels.__file__).parent,
                   help="directory of the extension module and its manifest")
    args = p.parse_args(argv)
    started = time.monotonic()
    run_workload(args.workload)
    from numba.pycc import CC

    cc = CC(kernels.COMPILED_MODULE.rsplit(".", 1)[1])
    cc.output_dir = str(args.out)
    cc.verbose = False
    entries: dict[str, list[dict[str, Any]]] = {}
    modules: set[str] = set()
    count = 0
    for k in kernels.registered():
        if k.dispatcher is None or draws_random(k):
            continue
        for sig in k.dispatcher.nopython_signatures:
            specs = [argument_spec(t) for t in sig.args]
            if any(s is None for s in specs):
                continue
            name = f"k{count}_{k.py_func.__name__.lstrip('_')}"
            count += 1
            cc.export(name, sig)(k.py_func)
            entries.setdefault(k.key, []).append({"name": name, "args": specs})
            modules.add(k.py_func.__module__)
    if not entries:
        print("no kernel ran in the workload: nothing compiled", file=sys.stderr)
        return 1
    manifest_path = args.out / kernels.MANIFEST.name
    manifest_path.unlink(missing_ok=True)  # no manifest of an older build beside a new one
    cc.compile()
    manifest = {"numpy": np.__version__, "python": list(sys.version_info[:2]),
                "sources": sources_of(modules), "kernels": entries}
    manifest_path.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    print(f"compiled {count} kernel signatures of {len(entries)} kernels into "
          f"{cc.output_dir} in {time.monotonic() - started:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
