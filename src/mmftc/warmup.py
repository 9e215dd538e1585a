"""``mmftc warmup``: compile every compiled path once, ahead of the first run.

numba compiles each compiled function the first time it runs and keeps the result in its cache
(``mmftc._jit.cache_dir()``: the user's cache folder, or ``NUMBA_CACHE_DIR``), so only a machine's
first run pays for it.  ``warmup`` runs short versions of what the commands run — the plant
alone and batched, the MMFTCS on both QP methods with a fault and its supervisor, the fuzzy
recognizer, the production sensors' state estimator — so that the first real run starts at
once.  Each part reports the CPU seconds it took (a part whose functions are in the cache already
takes a fraction of a second).
"""

from __future__ import annotations

import time
from collections.abc import Callable


def _scenario(**more):
    from mmftc.sim.scenario import parse_scenario, read_toml, shipped_dir
    d = read_toml(shipped_dir() / "step-steer-20.toml")
    d["duration"] = 1.0
    d["modes"] = [{"start": 0.0, "mode": 8}, {"start": 0.6, "mode": 2}]
    d.update(more)
    return parse_scenario(d)


def _plant() -> None:
    import numpy as np

    from mmftc.params import vehicle_preset
    from mmftc.vehicle.fastplant import PARALLEL_MIN_BATCH
    from mmftc.vehicle.plant import Plant
    p = Plant(vehicle_preset())
    s = p.initial_state(20.0)
    p.step(s, np.zeros(6), 1.0, 0.05)
    p.accelerations(s, np.zeros(6), 1.0)
    p.step(np.tile(s, (2, 1)), np.zeros(6), 1.0, 0.05)                       # a small batch: serial
    p.step(np.tile(s, (PARALLEL_MIN_BATCH, 1)), np.zeros(6), 1.0, 0.05)      # the parallel kernel


def _run(controller: str, **params) -> Callable[..., None]:
    def go(**scenario):
        from mmftc.sim.build import controller_for
        from mmftc.sim.loop import simulate
        sc = _scenario(**scenario)
        simulate(sc, controller_for(controller, sc, **params))
    return go


PARTS: tuple[tuple[str, Callable[[], None]], ...] = (
    ("plant", _plant),
    ("mmftcs, condensed QP", _run("mmftcs")),
    ("mmftcs, Riccati QP", _run("mmftcs", horizon=5, qp_method="riccati")),
    ("mmftcs-fuzzy", _run("mmftcs-fuzzy")),
    ("production sensors", lambda: _run("mpc")(sensors={"set": "production"})),
)
"""What warmup runs, in order (a name and a function)."""


def warmup(progress: Callable[[str, int, int], None] | None = None) -> dict[str, float]:
    """Run :data:`PARTS`; returns the CPU seconds of each (and ``total``)."""
    out: dict[str, float] = {}
    for i, (name, part) in enumerate(PARTS):
        if progress is not None:
            progress(name, i, len(PARTS))
        t0 = time.process_time()
        part()
        out[name] = time.process_time() - t0
    if progress is not None:
        progress("done", len(PARTS), len(PARTS))
    out["total"] = sum(out.values())
    return out
