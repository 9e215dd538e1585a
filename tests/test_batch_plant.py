"""The batched plant (``vehicle/fastplant.py``): the parallel path over the batch axis gives the
serial path's numbers, and both the single vehicle's; every entry point compiles one
specialisation per kernel, whatever arrays it is given (docs/performance.md, "The batched plant").
Its speed is measured by `mmftc bench` (``plant_us_per_vehicle_by_batch``), not here."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from mmftc._jit import AVAILABLE, num_threads
from mmftc.params import vehicle_preset
from mmftc.vehicle.plant import Plant, PlantConfig

pytestmark = pytest.mark.skipif(not AVAILABLE, reason="numba not installed")


@pytest.fixture(scope="module")
def plant():
    return Plant(vehicle_preset(), PlantConfig(compiled=True))


def _batch(plant, n, seed=0):
    """n different vehicles: speeds 3-30 m/s, yaw, roll and wheel spin perturbed, each its own
    command and per-wheel friction (some low)."""
    rng = np.random.default_rng(seed)
    S = np.stack([plant.initial_state(v) for v in rng.uniform(3.0, 30.0, n)])
    S[:, 4] = rng.normal(0, 0.3, n)          # vy
    S[:, 5] = rng.normal(0, 0.2, n)          # yaw rate
    S[:, 6] = rng.normal(0, 0.01, n)         # roll
    S[:, 8:12] *= rng.uniform(0.95, 1.05, (n, 4))
    U = rng.normal(0, 1, (n, 6)) * np.r_[0.05, 0.02, 300, 300, 300, 300]
    MU = rng.uniform(0.2, 1.2, (n, 4))
    return S, U, MU


@pytest.mark.parametrize("n", [1, 2, 3, 7, 64, 257])
def test_parallel_batch_is_the_serial_batch_and_the_single_vehicle(plant, n):
    from mmftc.vehicle import fastplant as F
    S, U, MU = _batch(plant, n, seed=n)
    p = plant._packed
    steps = plant.substeps_for(S, MU, 0.05)
    ser = F.rk4_batch_serial(S, U, MU, p, 0.05, steps)
    par = F.rk4_batch_parallel(S, U, MU, p, 0.05, steps)
    one = np.stack([F.rk4(S[b], U[b], MU[b], p, 0.05, steps) for b in range(n)])
    np.testing.assert_allclose(par, ser, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(ser, one, rtol=1e-9, atol=1e-9)
    assert np.array_equal(par, ser) and np.array_equal(ser, one)      # in fact the same bits
    assert np.all(np.isfinite(par)) and not np.array_equal(par, S)


def test_plant_step_on_a_batch_is_the_numpy_reference(plant):
    """``Plant.step`` on (B, 14): the dispatcher (parallel from PARALLEL_MIN_BATCH rows), against the
    numpy reference over the whole batch, several periods, mixed friction."""
    ref = Plant(vehicle_preset(), PlantConfig(compiled=False))
    S, U, MU = _batch(plant, 9, seed=5)
    a = b = S
    for _ in range(5):
        a, b = plant.step(a, U, MU, 0.05), ref.step(b, U, MU, 0.05)
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
    # one friction for all, one command for all (broadcast, read-only views): the same numbers
    c = plant.step(S, U[0], 0.8, 0.05)
    np.testing.assert_allclose(c, ref.step(S, U[0], 0.8, 0.05), rtol=1e-9, atol=1e-9)


def test_the_dispatcher_takes_either_path_with_the_same_numbers(plant, monkeypatch):
    import numba

    from mmftc.vehicle import fastplant as F
    from mmftc.vehicle.fastplant import PARALLEL_MIN_BATCH
    S, U, MU = _batch(plant, PARALLEL_MIN_BATCH + 4, seed=2)
    p = plant._packed
    calls = []
    for name in ("rk4_batch_serial", "rk4_batch_parallel"):
        kernel = getattr(F, name)
        monkeypatch.setattr(F, name, lambda *a, _k=kernel, _n=name: calls.append(_n) or _k(*a))
    out = F.rk4_batch(S, U, MU, p, 0.05, 20)
    expected = "rk4_batch_parallel" if num_threads() > 1 else "rk4_batch_serial"
    assert calls == [expected]
    small = PARALLEL_MIN_BATCH - 1
    assert np.array_equal(F.rk4_batch(S[:small], U[:small], MU[:small], p, 0.05, 20), out[:small])
    assert calls[-1] == "rk4_batch_serial"                  # a small batch: serial
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        assert np.array_equal(F.rk4_batch(S, U, MU, p, 0.05, 20), out)
        assert calls[-1] == "rk4_batch_serial"              # one thread: serial
    finally:
        numba.set_num_threads(before)


def test_the_batched_plant_from_two_python_threads_at_once(plant):
    """Launches are serialised (numba's workqueue layer must not be entered twice at once)."""
    from mmftc.vehicle import fastplant as F
    S, U, MU = _batch(plant, 32, seed=9)
    p = plant._packed
    expected = F.rk4_batch_serial(S, U, MU, p, 0.05, 20)
    results, errors = [], []

    def work():
        try:
            for _ in range(5):
                results.append(F.rk4_batch(S, U, MU, p, 0.05, 20))
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=work) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(results) == 15
    assert all(np.array_equal(r, expected) for r in results)


def test_one_specialisation_per_kernel_whatever_the_arrays(plant):
    """Read-only views (``np.broadcast_to``), lists, non-contiguous rows and float32 all reach the
    kernels as writeable C float64 arrays: one compiled specialisation each (a second one is
    seconds of compiling in a first run)."""
    from mmftc.vehicle import fastplant as F
    s = plant.initial_state(20.0)
    u = np.zeros(6)
    ro = np.broadcast_to(np.ones(4), (4,))
    p = plant._packed
    plant.step(s, u, 1.0, 0.05)
    plant.step(s, [0.01, 0, 10, 10, 10, 10], ro, 0.05)
    plant.accelerations(s, u, 1.0)
    F.rk4(s.astype(np.float32), u, ro, p, 0.05, 3)
    F.derivatives(np.asfortranarray(np.tile(s, (2, 1)))[0], u, ro, p, np.empty(14))
    S = np.tile(s, (16, 1))
    plant.step(S, u, 1.0, 0.05)                                           # parallel
    plant.step(S[::2], np.broadcast_to(u, (8, 6)), np.ones((8, 4)), 0.05)  # parallel, strided
    plant.step(S[:3], u, 1.0, 0.05)                                       # serial
    for name in ("derivatives_kernel", "rk4_into", "rk4_batch_serial", "rk4_batch_parallel"):
        d = getattr(F, name)
        if name == "rk4_batch_parallel" and num_threads() < 2:
            continue
        assert len(d.signatures) == 1, (name, d.signatures)
