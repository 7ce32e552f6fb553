"""Every jitted kernel's decorator: compiled ahead of time where built, numba's JIT otherwise.

numba costs a process about 120 MB: some 64 MB to import (llvmlite's LLVM) and 57 MB more
when its first kernel loads (numba's typing and target context), even from its on-disk
cache. ``make`` compiles the kernels a run calls (``python -m rtmba.build_kernels``) into
one extension module, ``shared/compiled_kernels*.so``, which needs numpy only: a learner or
planner whose kernels are all in it never imports numba.

A :class:`Kernel` is called like the function it wraps. Its first call looks it up in the
compiled module; each call runs the compiled version whose argument types (dtype, dimensions,
layout, writability of every array; the kind of every scalar) match, since a compiled
kernel given other types would read its memory wrongly. Otherwise, and for every kernel if
the compiled module is absent, built from other sources (``compiled_kernels.json`` holds the
hashes of the sources it was built from) or for another numpy, numba's JIT runs it as the
plain decorator did: :func:`_go_jit` imports numba and swaps every kernel in every loaded
module of this project for its numba dispatcher, so that jitted callers call jitted callees.

``RTMBA_KERNELS=jit`` in the environment skips the compiled module.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

COMPILED_MODULE = "shared.compiled_kernels"
MANIFEST = Path(__file__).with_name("compiled_kernels.json")
REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("shared", "services", "deploy", "rtmba")  # whose modules may hold kernels

log = logging.getLogger(__name__)
_lock = threading.RLock()
_kernels: list[Kernel] = []
_jit_live = False
_compiled: tuple[Any, dict[str, Any]] | None = None  # (module, manifest) once looked at
_looked = False

Check = Callable[[Sequence[Any]], bool]


class Kernel:
    """A kernel as Python code sees it; numba's dispatcher stands in once the JIT runs."""

    def __init__(self, fn: Callable[..., Any], options: dict[str, Any]) -> None:
        self.py_func = fn
        self.options = options
        self.key = f"{fn.__module__}:{fn.__qualname__}"
        self.dispatcher: Any = None
        self._variants: list[tuple[Check, Callable[..., Any]]] | None = None
        self.__name__ = fn.__name__
        self.__qualname__ = fn.__qualname__
        self.__doc__ = fn.__doc__
        self.__module__ = fn.__module__
        self.__wrapped__ = fn

    def __call__(self, *args: Any) -> Any:
        variants = self._variants
        if variants is None:
            variants = self._variants = compiled_variants(self.key)
        for check, fn in variants:
            if check(args):
                return fn(*args)
        if self.dispatcher is None:
            _go_jit()
        return self.dispatcher(*args)

    def __repr__(self) -> str:
        return f"<kernel {self.key}>"


def kernel(fn: Callable[..., Any] | None = None, **options: Any) -> Any:
    """``@kernel`` or ``@kernel(inline="always")``: numba ``njit(cache=True, **options)``
    when it runs under the JIT."""
    def wrap(f: Callable[..., Any]) -> Any:
        with _lock:
            k = Kernel(f, options)
            _kernels.append(k)
            if _jit_live:  # numba is loaded: nothing to save by waiting
                import numba

                k.dispatcher = numba.njit(cache=True, **options)(f)
                return k.dispatcher
            return k

    return wrap(fn) if fn is not None else wrap


def registered() -> list[Kernel]:
    return list(_kernels)


def _go_jit() -> None:
    """Import numba, give every kernel its dispatcher, and put the dispatchers in place of
    the kernels in every loaded module of this project (numba compiles a kernel's callees
    from its module's globals)."""
    global _jit_live
    with _lock:
        if _jit_live:
            return
        import numba

        for k in _kernels:
            k.dispatcher = numba.njit(cache=True, **k.options)(k.py_func)
        for name, module in list(sys.modules.items()):
            if module is None or name.split(".")[0] not in PACKAGES:
                continue
            space = getattr(module, "__dict__", {})
            for attr, value in list(space.items()):
                if isinstance(value, Kernel):
                    space[attr] = value.dispatcher
        _jit_live = True


# -- the compiled module ----------------------------------------------------------------------


def source_hash(module: str) -> str | None:
    """sha256 of a module's source file (None: no such module file under the repo)."""
    path = REPO / Path(*module.split("."))
    for candidate in (path.with_suffix(".py"), path / "__init__.py"):
        if candidate.is_file():
            return hashlib.sha256(candidate.read_bytes()).hexdigest()
    return None


def manifest_problem(manifest: dict[str, Any]) -> str | None:
    """Why the compiled module must not be used, or None."""
    if manifest.get("numpy") != np.__version__:
        return f"built for numpy {manifest.get('numpy')}, this is {np.__version__}"
    if manifest.get("python") != list(sys.version_info[:2]):
        return f"built for Python {manifest.get('python')}"
    for module, digest in manifest.get("sources", {}).items():
        if source_hash(module) != digest:
            return f"{module} changed since the kernels were compiled"
    return None


def _load_compiled() -> tuple[Any, dict[str, Any]] | None:
    global _looked, _compiled
    with _lock:
        if _looked:
            return _compiled
        _looked = True
        if os.environ.get("RTMBA_KERNELS", "auto") == "jit" or not MANIFEST.is_file():
            return None
        try:
            manifest = json.loads(MANIFEST.read_text())
        except (OSError, ValueError) as exc:
            log.warning("compiled kernels not used: %s unreadable (%s)", MANIFEST.name, exc)
            return None
        problem = manifest_problem(manifest)
        if problem is not None:
            log.warning("compiled kernels not used (%s): numba's JIT runs them; `make` "
                        "compiles them again", problem)
            return None
        try:
            import importlib

            module = importlib.import_module(COMPILED_MODULE)
        except ImportError as exc:
            log.warning("compiled kernels not used: %s", exc)
            return None
        _compiled = (module, manifest)
        return _compiled


def compiled_variants(key: str) -> list[tuple[Check, Callable[..., Any]]]:
    """The compiled versions of kernel ``key``, each with the check of its argument types."""
    loaded = _load_compiled()
    if loaded is None:
        return []
    module, manifest = loaded
    out = []
    for entry in manifest.get("kernels", {}).get(key, []):
        fn = getattr(module, entry["name"], None)
        if fn is not None:
            out.append((args_check(entry["args"]), fn))
    return out


# -- argument types ---------------------------------------------------------------------------


def _check_one(spec: dict[str, Any]) -> Callable[[Any], bool]:
    kind = spec["t"]
    if kind == "array":
        dtype, ndim, layout = np.dtype(spec["dtype"]), spec["ndim"], spec["layout"]
        mutable = spec["mutable"]

        def array_ok(x: Any) -> bool:
            if type(x) is not np.ndarray or x.dtype != dtype or x.ndim != ndim:
                return False
            flags = x.flags
            if not flags.aligned or (mutable and not flags.writeable):
                return False
            return (layout == "A" or (layout == "C" and flags.c_contiguous)
                    or (layout == "F" and flags.f_contiguous))

        return array_ok
    if kind == "int":
        return lambda x: isinstance(x, (int, np.integer)) and not isinstance(x, bool)
    if kind == "float":
        return lambda x: isinstance(x, (float, np.floating))
    if kind == "bool":
        return lambda x: isinstance(x, (bool, np.bool_))
    if kind == "tuple":
        items = [_check_one(s) for s in spec["items"]]
        n = len(items)

        def tuple_ok(x: Any) -> bool:
            return (isinstance(x, tuple) and len(x) == n
                    and all(ok(v) for ok, v in zip(items, x, strict=True)))

        return tuple_ok
    raise ValueError(f"unknown argument kind {kind!r}")


def args_check(specs: list[dict[str, Any]]) -> Check:
    """A check that a call's arguments have exactly the types ``specs`` describe."""
    checks = [_check_one(s) for s in specs]
    n = len(checks)

    def ok(args: Sequence[Any]) -> bool:
        return len(args) == n and all(c(a) for c, a in zip(checks, args, strict=True))

    return ok
