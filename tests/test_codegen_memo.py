"""The codegen memo (`plant.codegen.compile_memoised`): an unchanged function is loaded without being built."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from plant.codegen import NativeFunction, compile_memoised, compiler


def _counting_build(calls: list):
    def build():
        calls.append(1)
        x = ca.SX.sym("x", 3)
        y = ca.SX.sym("y")
        return ca.Function("memo_probe", [x, y], [ca.vertcat(ca.sin(x) * y, ca.sum1(x)), ca.jacobian(x * y, x)])

    return build


@pytest.mark.skipif(compiler() is None, reason="no C compiler")
def test_a_known_function_is_loaded_without_building_it(tmp_path):
    calls: list = []
    first = compile_memoised("memo_probe", "key-1", _counting_build(calls), cache_dir=tmp_path)
    again = compile_memoised("memo_probe", "key-1", _counting_build(calls), cache_dir=tmp_path)
    assert isinstance(first, NativeFunction) and isinstance(again, NativeFunction)
    assert len(calls) == 1 and again.library == first.library
    args = (np.array([0.1, -0.2, 0.3]), 2.0)
    for a, b in zip(first(*args), again(*args), strict=True):
        assert a.shape == b.shape and np.array_equal(a, b)
    # another key (another vehicle), or a memo whose library is gone: built again
    compile_memoised("memo_probe", "key-2", _counting_build(calls), cache_dir=tmp_path)
    assert len(calls) == 2
    first.library.unlink()
    rebuilt = compile_memoised("memo_probe", "key-1", _counting_build(calls), cache_dir=tmp_path)
    assert len(calls) == 3 and rebuilt.library.exists()


@pytest.mark.skipif(compiler() is None, reason="no C compiler")
def test_a_changed_source_gives_a_new_memo(tmp_path):
    calls: list = []
    source = tmp_path / "builder.py"
    source.write_text("# version 1\n")
    cache = tmp_path / "cache"
    compile_memoised("memo_probe", "k", _counting_build(calls), [source], cache_dir=cache)
    compile_memoised("memo_probe", "k", _counting_build(calls), [source], cache_dir=cache)
    source.write_text("# version 2\n")
    compile_memoised("memo_probe", "k", _counting_build(calls), [source], cache_dir=cache)
    assert len(calls) == 2
