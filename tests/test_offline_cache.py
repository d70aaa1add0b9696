"""The offline cache: computed once per inputs, read back identical, new inputs give a new entry."""

from __future__ import annotations

import numpy as np

from controllers.offline import cache_key, cached_arrays


def test_cached_arrays_compute_once_per_inputs(tmp_path, rng):
    A = rng.normal(size=(3, 3))
    calls = []

    def compute():
        calls.append(1)
        return {"P": A @ A.T, "n": np.array(3)}

    first = cached_arrays("demo", [A], compute, cache_dir=tmp_path)
    again = cached_arrays("demo", [A], compute, cache_dir=tmp_path)
    assert len(calls) == 1 and np.array_equal(first["P"], again["P"]) and int(again["n"]) == 3
    cached_arrays("demo", [A + 1e-12], compute, cache_dir=tmp_path)
    assert len(calls) == 2
    assert cache_key([A], "x") != cache_key([A], "y") and cache_key([A]) != cache_key([A.astype(np.float32)])


def test_a_damaged_cache_file_is_recomputed(tmp_path, rng):
    A = rng.normal(size=(2, 2))
    cached_arrays("demo", [A], lambda: {"A": A}, cache_dir=tmp_path)
    (path,) = (tmp_path / "offline").glob("demo-*.npz")
    path.write_bytes(b"not a zip")
    assert np.array_equal(cached_arrays("demo", [A], lambda: {"A": 2 * A}, cache_dir=tmp_path)["A"], 2 * A)
