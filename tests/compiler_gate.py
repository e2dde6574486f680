"""The gate of the compiled-kernel tests: they need a working C compiler.

Without one the production code runs its kernels interpreted (never wrong, only slower), so on a
developer's machine the kernel tests skip and say why. Under CI (``CI`` set, as every CI service
sets it) the compiler is part of the environment the tests are promised: a missing one must fail
the run, or the kernels would go untested without anyone noticing.
"""
from __future__ import annotations

import functools
import os
import tempfile

import pytest

from quadsitl.compiled_kernel import compile_function, compiler


def on_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


@functools.lru_cache(maxsize=None)
def _compiler_works(cc: str | None) -> bool:
    """Build a one-line casadi function with ``cc`` into a scratch directory (no cache: a
    library cached by an earlier run says nothing about the compiler here)."""
    if cc is None:
        return False
    import casadi as ca
    x = ca.SX.sym("x")
    with tempfile.TemporaryDirectory() as d:
        return compile_function(ca.Function("gate_probe", [x], [2 * x]), d) is not None


def require_c_compiler() -> None:
    """Return if a C compiler works here; else skip (no CI) or fail (CI) with the reason."""
    cc = compiler()
    if _compiler_works(cc):
        return
    why = (f"no working C compiler (CC={os.environ.get('CC')!r}, found {cc!r}): "
           "the compiled kernel cannot be built, so it is not tested")
    if on_ci():
        pytest.fail(f"{why}; CI={os.environ.get('CI')!r} promises a C compiler", pytrace=False)
    pytest.skip(why)
