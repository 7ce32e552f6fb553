"""Kernels compiled ahead of time (shared/kernels.py, built by `make`): the same results as
numba's JIT without loading numba, a call of other argument types handed to the JIT, and no
use of a build whose sources changed."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from shared import kernels

REPO = Path(__file__).resolve().parents[2]
BUILT = kernels.MANIFEST.is_file() and any(kernels.MANIFEST.parent.glob("compiled_kernels*.so"))
needs_build = pytest.mark.skipif(not BUILT, reason="no compiled kernels: `make kernels`")

RUN = """
import json, sys
from rtmba.cli import main
code = main(["run", "--local", "--env", "taxi", "--agent", "texplore", "--steps", "300",
             "--seed", "4", "--quiet", "--run-dir", sys.argv[1]])
peak = [int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM")][0]
print(json.dumps({"code": code, "numba": "numba" in sys.modules, "peak_kb": peak}))
"""


def _local_taxi(run_dir: Path, mode: str) -> tuple[dict, list[list[str]]]:
    env = {**os.environ, "RTMBA_KERNELS": mode}
    out = subprocess.run([sys.executable, "-c", RUN, str(run_dir)], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    with (run_dir / "episodes.csv").open() as fh:
        # Everything but the wall time of each episode.
        rows = [[r["episode"], r["reward"], r["steps"], r["terminal"]]
                for r in csv.DictReader(fh)]
    return json.loads(out.stdout.strip().splitlines()[-1]), rows


@needs_build
def test_a_texplore_taxi_run_is_the_jits_run_without_numba(tmp_path: Path) -> None:
    compiled, rows = _local_taxi(tmp_path / "compiled", "auto")
    jitted, rows_jit = _local_taxi(tmp_path / "jit", "jit")
    assert compiled["code"] == jitted["code"] == 0
    assert rows and rows == rows_jit  # episode for episode
    assert compiled["numba"] is False and jitted["numba"] is True
    # numba's import and target context are most of a learner's or planner's memory.
    assert compiled["peak_kb"] < jitted["peak_kb"] - 50 * 1024, (compiled, jitted)


def test_argument_checks_match_exact_types_only() -> None:
    check = kernels.args_check([
        {"t": "array", "dtype": "<f8", "ndim": 1, "layout": "C", "mutable": True},
        {"t": "int"},
        {"t": "tuple", "items": [{"t": "float"}, {"t": "bool"}]},
    ])
    a = np.zeros(4)
    assert check((a, 3, (1.0, True)))
    assert check((a, np.int64(3), (np.float64(1.0), np.bool_(False))))
    assert not check((a.astype(np.float32), 3, (1.0, True)))  # dtype
    assert not check((np.zeros((2, 2)), 3, (1.0, True)))  # dimensions
    assert not check((np.zeros(8)[::2], 3, (1.0, True)))  # not C-contiguous
    frozen = np.zeros(4)
    frozen.setflags(write=False)
    assert not check((frozen, 3, (1.0, True)))  # a compiled kernel may write to it
    assert not check((a, True, (1.0, True)))  # a bool is not an int here
    assert not check((a, 3.0, (1.0, True)))
    assert not check((a, 3, (1.0,)))
    assert not check((a, 3))
    assert not check((a.tolist(), 3, (1.0, True)))


def test_a_changed_source_or_numpy_disqualifies_a_build() -> None:
    sources = {"shared.forest.inference": kernels.source_hash("shared.forest.inference")}
    good = {"numpy": np.__version__, "python": list(sys.version_info[:2]),
            "sources": sources, "kernels": {}}
    assert kernels.manifest_problem(good) is None
    changed = {**good, "sources": {"shared.forest.inference": "0" * 64}}
    assert "shared.forest.inference changed" in kernels.manifest_problem(changed)
    assert "numpy" in kernels.manifest_problem({**good, "numpy": "0.1"})
    gone = {**good, "sources": {"shared.no_such_module": "0" * 64}}
    assert kernels.manifest_problem(gone) is not None


WRONG_TYPES = """
import json, sys
import numpy as np
from shared.forest.inference import encode_input
state = np.array([1.0, 2.0, 0.0, 3.0], dtype=np.float32)  # compiled for float64 only
x = encode_input(state, 2, np.zeros(0, dtype=np.int64), 6, 0, np.zeros(0))
print(json.dumps({"x": x.tolist(), "numba": "numba" in sys.modules}))
"""


@needs_build
def test_a_call_of_other_types_runs_under_the_jit_with_the_jits_answer() -> None:
    manifest = json.loads(kernels.MANIFEST.read_text())
    entries = manifest["kernels"]["shared.forest.inference:encode_input"]
    assert all(e["args"][0]["dtype"] == "<f8" for e in entries)
    out = subprocess.run([sys.executable, "-c", WRONG_TYPES], cwd=REPO, capture_output=True,
                         text=True, timeout=300, check=True)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["numba"] is True  # not the compiled kernel, which would misread float32
    want = [1.0, 2.0, 0.0, 3.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    assert got["x"] == want


@needs_build
def test_no_compiled_kernel_draws_from_numbas_generator() -> None:
    # The compiled module's generator is its own: the JIT's seed_sampler would not seed it.
    manifest = json.loads(kernels.MANIFEST.read_text())
    import importlib

    for key in manifest["kernels"]:
        module, name = key.split(":")
        fn = getattr(importlib.import_module(module), name)
        code = getattr(fn, "py_func", fn).__code__
        assert "random" not in code.co_names, key


def test_a_signature_for_one_value_is_not_compiled() -> None:
    # numba types a jitted caller's constant argument as a literal; compiled for that one
    # value, the kernel would be wrong for any other, which the argument check cannot see.
    from numba.core import types

    from rtmba.build_kernels import argument_spec

    assert argument_spec(types.IntegerLiteral(0)) is None
    assert argument_spec(types.BooleanLiteral(True)) is None
    assert argument_spec(types.Tuple([types.int64, types.IntegerLiteral(2)])) is None
    assert argument_spec(types.int64) == {"t": "int"}
    assert argument_spec(types.float64[:, ::1]) == {"t": "array", "dtype": "<f8", "ndim": 2,
                                                    "layout": "C", "mutable": True}
