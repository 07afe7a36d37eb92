"""``reflexviz bench``: timings for the project's speed targets, printed as figures."""

from __future__ import annotations

import json
import time
from collections.abc import Callable

import numpy as np


def _table1() -> dict[str, float]:
    from reflexviz.studies.table1 import convergence_table

    runs = [convergence_table(100, seed)["seconds"] for seed in range(3)]
    return {"median_s": float(np.median(runs)), "max_s": float(np.max(runs)), "target_s": 5.0}


ROWS: dict[str, tuple[str, Callable[[], dict[str, float]]]] = {
    "table1_s": ("Table I, 3 shapes × 100 trials × 2 methods (3 runs)", _table1),
}


def run_bench(only: list[str], as_json: bool) -> int:
    unknown = sorted(set(only) - set(ROWS))
    if unknown:
        raise SystemExit(f"unknown bench rows {unknown}; known: {sorted(ROWS)}")
    results: dict[str, dict[str, float]] = {}
    for name, (label, fn) in ROWS.items():
        if only and name not in only:
            continue
        t0 = time.perf_counter()
        results[name] = fn()
        if not as_json:
            figures = ", ".join(f"{k} {v:.4g}" for k, v in results[name].items())
            print(f"{label:60s} {figures}  ({time.perf_counter() - t0:.1f} s)", flush=True)
    if as_json:
        print(json.dumps(results))
    return 0
