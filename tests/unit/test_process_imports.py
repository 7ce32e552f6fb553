"""Each process loads only what it uses: numba (about 120 MB resident) only in a learner or
planner that runs a kernel not compiled ahead of time, and the router not even numpy.
Checked in a fresh interpreter each, since this test run has long since imported everything."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
HEAVY = ("numba", "llvmlite", "scipy", "numpy", "pydantic", "zenoh")


def loaded_after(code: str) -> set[str]:
    """The heavy packages in sys.modules after running ``code`` in a new interpreter."""
    probe = (f"{code}\nimport json, sys\n"
             f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO, capture_output=True,
                         text=True, check=True, timeout=120)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


@pytest.mark.parametrize("module", ["services.actor.service", "services.env.service",
                                    "shared.messages", "shared.bus", "shared.validation"])
def test_actor_env_and_messages_load_no_numba(module: str) -> None:
    loaded = loaded_after(f"import {module}")
    assert "numba" not in loaded and "llvmlite" not in loaded, f"{module} loads {loaded}"
    assert "numpy" in loaded  # the probe sees what the module really imports


def test_router_loads_neither_numba_nor_numpy() -> None:
    loaded = loaded_after("import services.router")
    assert loaded & {"numba", "numpy", "scipy"} == set(), loaded
    assert "zenoh" in loaded


def test_a_grid_loads_numba_only_when_it_interpolates() -> None:
    as_data = ("from shared.grid import Grid\n"
               "g = Grid.from_dict({'lows': [0.0], 'highs': [1.0], 'counts': [3]})\n"
               "assert Grid.from_dict(g.to_dict()) == g")
    assert "numba" not in loaded_after(as_data)
    interpolating = as_data + ("\nv = g.interpolate([0.0, 1.0, 2.0], [0.25])\n"
                               "assert abs(float(v[0]) - 0.5) < 1e-12")
    assert "numba" in loaded_after(interpolating)


def test_the_learner_and_planner_load_numba_only_for_a_kernel_the_jit_runs() -> None:
    # Importing the jitted modules costs no numba (shared/kernels.py); the first kernel run
    # by numba's JIT loads it.
    assert "numba" not in loaded_after("import services.learner.texplore.c45")
    assert "numba" not in loaded_after("import services.planner.vi_core\n"
                                       "import services.planner.uct")
    jitted = ("import os\nos.environ['RTMBA_KERNELS'] = 'jit'\n"
              "import numpy as np\n"
              "from services.learner.texplore.c45 import gain_ratio\n"
              "assert gain_ratio(np.array([2, 0]), np.array([0, 2])) == 1.0")
    assert "numba" in loaded_after(jitted)


def modules_after(code: str, names: tuple[str, ...]) -> set[str]:
    """Which of the modules ``names`` are in sys.modules after ``code``, in a new interpreter."""
    probe = (f"{code}\nimport json, sys\n"
             f"print(json.dumps([m for m in {names!r} if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO, capture_output=True,
                         text=True, check=True, timeout=120)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


PARTS = ("services.learner.rmax", "services.learner.texplore_agent",
         "services.learner.gp_learner", "services.planner.vi_core", "services.planner.uct_core",
         "services.planner.gridvi_core", "numba")


def test_the_registry_imports_only_the_parts_a_process_builds() -> None:
    assert modules_after("import services.agents", PARTS) == set()
    build_rmax = ("from services.agents import make_learner, resolve\n"
                  "from services.env.registry import make_env\n"
                  "from shared.config import LearnerConfig\n"
                  "make_learner(make_env('taxi', None, 1).spec, LearnerConfig(agent='rmax'))")
    assert modules_after(build_rmax, PARTS) == {"services.learner.rmax"}


def test_a_misplaced_option_still_names_the_part_it_belongs_to() -> None:
    # The hints import every part, but only once a key is not the part's own.
    from services.agents import agent, learner_options
    from shared.options import OptionError

    with pytest.raises(OptionError, match="n_trees: not an option of rmax; it is an option "
                                          "of the texplore learner"):
        learner_options(agent("rmax"), {"n_trees": 3})


def test_every_registry_path_names_the_part_of_its_key() -> None:
    from services.agents import AGENTS, LEARNERS, PLANNERS, load_part

    for key, path in {**LEARNERS, **PLANNERS}.items():
        assert load_part(path).name == key, path
    for entry in AGENTS.values():
        assert entry.learner.name == entry.learner_name
        assert entry.planner is None or entry.planner.name == entry.planner_name
