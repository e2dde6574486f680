"""casadi kernels compiled once, cached by source, and interpreted where no compiler exists."""
from __future__ import annotations

import os

import casadi as ca
import numpy as np

from quadsitl import compiled_kernel
from tests.compiler_gate import require_c_compiler


def small_function() -> ca.Function:
    x = ca.SX.sym("x", 3)
    return ca.Function("cube_sum", [x], [ca.sum1(x ** 3), ca.sin(x)])


def test_compiled_function_gives_the_same_outputs(tmp_path):
    require_c_compiler()          # skip on a developer's machine without one, fail under CI
    f = small_function()
    g = compiled_kernel.compile_function(f, str(tmp_path))
    assert g is not None
    x = np.array([0.5, -1.25, 2.0])
    for a, b in zip(f(x), g(x)):
        np.testing.assert_allclose(np.array(a), np.array(b), rtol=0, atol=1e-15)


def test_second_build_of_the_same_source_reuses_the_library(tmp_path):
    require_c_compiler()
    compiled_kernel.compile_function(small_function(), str(tmp_path))
    libs = sorted(p for p in os.listdir(tmp_path) if p.endswith(".so"))
    assert len(libs) == 1
    mtime = os.path.getmtime(tmp_path / libs[0])
    compiled_kernel.compile_function(small_function(), str(tmp_path))
    assert sorted(p for p in os.listdir(tmp_path) if p.endswith(".so")) == libs
    assert os.path.getmtime(tmp_path / libs[0]) == mtime
    assert [p for p in os.listdir(tmp_path) if not p.endswith(".so")] == []  # no temp left


def test_without_a_compiler_the_caller_is_told_to_interpret(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    assert compiled_kernel.compile_function(small_function(), str(tmp_path / "c")) is None
    assert "interpreted" in capsys.readouterr().err


def test_cache_directory_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(compiled_kernel.CACHE_ENV, str(tmp_path))
    assert compiled_kernel.cache_dir() == str(tmp_path)
    monkeypatch.delenv(compiled_kernel.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compiled_kernel.cache_dir() == str(tmp_path / "xdg" / "quadsitl")
