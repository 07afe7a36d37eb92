"""A sweep's figures: per value × method × shape, the success rate with its 95 % Wilson
interval, the median angle ½(φ₁+φ₂) at lift and the median adjustment time; ``curves.png``
(one panel per shape, the parameter on x, one line per method in its interval band).

Success is the study's protocol passed: lifted and held 2 s, on the stable decision for PGD and
CFGD (vanilla has no stable decision: it lifts on two contacts). Trials that could not run (a
worker died twice) are counted apart, not as failures of the method.

The angle is the simulator's true one (``true_angle_at_lift_deg``) when the records carry it,
else the controller's sensed one; the time is the adjustment (``adjust_time_s``: first contact
to the stable decision) when carried, else the time to stable from the episode's start. Each row
says which it is (``angle_kind``, ``time_kind``).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from reflexviz.backends.objects import SHAPES
from reflexviz.config import METHODS

Z95 = 1.959963984540054
COLOURS = {"vanilla": "#8c8c8c", "pgd": "#e08a2c", "cfgd": "#2b7bba"}
ANGLE = {"true": "true_angle_at_lift_deg", "sensed": "mean_angle_at_lift_deg"}
TIME = {"adjustment": "adjust_time_s", "from start": "time_to_stable_s"}


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95 % by default)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def succeeded(r: dict) -> bool:
    return bool(r["held"] and r["lifted"] and (r["stable"] or r["method"] == "vanilla"))


def failures(records: list[dict]) -> str:
    """How the trials that did not lift ended, most common first: "dropped 2 · closed_on_nothing 1"
    ("" when every trial lifted)."""
    counts: dict[str, int] = {}
    for r in records:
        if r["outcome"] != "lifted":
            counts[r["outcome"]] = counts.get(r["outcome"], 0) + 1
    return " · ".join(f"{name} {k}" for name, k in sorted(counts.items(), key=lambda c: (-c[1], c[0])))


def _kind(records: list[dict], keys: dict[str, str]) -> str:
    """The first kind every record carries (the true metric once the episodes report it)."""
    return next((k for k, name in keys.items() if records and all(name in r for r in records)), list(keys)[-1])


def summarise(records: list[dict]) -> list[dict]:
    """One row per (value, method, decision, shape), in the order of values, then methods, then
    decisions (the averaged one first), then shapes."""
    ran = [r for r in records if "error" not in r]
    angle_kind, time_kind = _kind(ran, ANGLE), _kind(ran, TIME)
    cells: dict[tuple, list[dict]] = {}
    for r in records:
        cells.setdefault((r["value"], r["method"], r.get("decision", "averaged"), r["shape"]), []).append(r)
    order = {m: i for i, m in enumerate(METHODS)} | {s: i for i, s in enumerate(SHAPES)} | {"averaged": 0, "debiased": 1, "paper": 2}
    rows = []
    for (value, method, decision, shape), every in sorted(
            cells.items(), key=lambda c: (c[0][0], order[c[0][1]], order[c[0][2]], order[c[0][3]])):
        rs = [r for r in every if "error" not in r]
        k = sum(map(succeeded, rs))
        low, high = wilson(k, len(rs))
        angles = [r[ANGLE[angle_kind]] for r in rs if r.get(ANGLE[angle_kind]) is not None]
        times = [r[TIME[time_kind]] for r in rs if r["stable"] and r.get(TIME[time_kind]) is not None]
        q25, q50, q75 = (float(v) for v in np.percentile(angles, (25, 50, 75))) if angles else (None,) * 3
        rows.append({
            "value": value, "method": method, "decision": decision, "shape": shape, "trials": len(rs),
            "errors": len(every) - len(rs),
            "successes": k, "success_rate": k / len(rs) if rs else None, "success_low": low, "success_high": high,
            "median_angle_at_lift_deg": q50, "angle_q25_deg": q25, "angle_q75_deg": q75, "angle_kind": angle_kind,
            "median_adjust_time_s": float(np.median(times)) if times else None, "time_kind": time_kind,
            "failures": failures(rs),
        })
    return rows


def format_table(rows: list[dict], param: str) -> str:
    angle = f"angle at lift ({rows[0]['angle_kind']})" if rows else "angle at lift"
    time = "adjust time" if rows and rows[0]["time_kind"] == "adjustment" else "t stable (from start)"
    head = (f"{param:>18s} {'method':8s} {'decision':9s} {'shape':10s} {'n':>3s} {'success':>8s} {'95 % interval':>14s} {angle:>22s} "
            f"{time:>22s}  not lifted")
    lines = [head, "-" * len(head)]
    for r in rows:
        rate = "-" if r["success_rate"] is None else f"{100 * r['success_rate']:.0f}%"
        band = f"{100 * r['success_low']:.0f}–{100 * r['success_high']:.0f}%"
        a = "-" if r["median_angle_at_lift_deg"] is None else f"{r['median_angle_at_lift_deg']:.1f}°"
        t = "-" if r["median_adjust_time_s"] is None else f"{r['median_adjust_time_s']:.2f} s"
        errors = f"  ({r['errors']} could not run)" if r["errors"] else ""
        lines.append(f"{r['value']:>18g} {r['method']:8s} {r['decision']:9s} {r['shape']:10s} {r['trials']:3d} {rate:>8s} {band:>14s} "
                     f"{a:>22s} {t:>22s}  {r['failures']}{errors}".rstrip())
    return "\n".join(lines)


def write_results(out: Path, config: dict, records: list[dict], label: str) -> dict[str, Path]:
    """results.json (config, rows, every trial), results.csv (the rows), curves.png."""
    out.mkdir(parents=True, exist_ok=True)
    rows = summarise(records)
    paths = {"json": out / "results.json", "csv": out / "results.csv", "figure": out / "curves.png",
             "trials": out / "trials.jsonl"}
    paths["json"].write_text(json.dumps({"config": config, "rows": rows, "trials": records}, indent=1))
    with paths["csv"].open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    curves_figure(paths["figure"], rows, label)
    return paths


def curves_figure(path: Path, rows: list[dict], label: str) -> Path:
    """Per shape (a column each): the success rate against the parameter, one line per method
    (and decision: the paper's rule dashed) in its 95 % band; under it, the angle at lift, its
    median with the interquartile range as a band and the threshold's 10° dotted. The values sit
    evenly spaced (sweeps often double), each line a little aside so that equal ones stay visible."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shapes = [s for s in SHAPES if any(r["shape"] == s for r in rows)]
    lines = sorted({(r["method"], r.get("decision", "averaged")) for r in rows},
                   key=lambda md: (METHODS.index(md[0]), ("averaged", "debiased", "paper").index(md[1])))
    values = sorted({r["value"] for r in rows})
    where = {v: i for i, v in enumerate(values)}
    markers = {"vanilla": "s", "pgd": "^", "cfgd": "o"}
    kind = rows[0]["angle_kind"] if rows else "true"
    fig, axes = plt.subplots(2, len(shapes), figsize=(4 * len(shapes), 6.4), sharey="row", sharex="col", squeeze=False)
    for col, shape in enumerate(shapes):
        top, bottom = axes[0][col], axes[1][col]
        for k, (m, d) in enumerate(lines):
            cell = [r for r in rows if r["shape"] == shape and r["method"] == m and r.get("decision", "averaged") == d
                    and r["success_rate"] is not None]
            x = [where[r["value"]] + 0.07 * (k - (len(lines) - 1) / 2) for r in cell]
            style = dict(marker=markers[m], color=COLOURS[m], ms=5, lw=1.5,
                         ls={"paper": "--", "debiased": ":"}.get(d, "-"),
                         label=f"{m}, paper's rule" if d == "paper" else (f"{m}, {d}" if len(lines) > len(
                             {mm for mm, _ in lines}) and m != "vanilla" else m))
            top.fill_between(x, [r["success_low"] for r in cell], [r["success_high"] for r in cell],
                             color=COLOURS[m], alpha=0.12 if d == "averaged" else 0.06, lw=0)
            top.plot(x, [r["success_rate"] for r in cell], **style)
            angled = [(xi, r) for xi, r in zip(x, cell) if r["median_angle_at_lift_deg"] is not None]
            if angled:
                xa = [xi for xi, _ in angled]
                bottom.fill_between(xa, [r["angle_q25_deg"] for _, r in angled], [r["angle_q75_deg"] for _, r in angled],
                                    color=COLOURS[m], alpha=0.12 if d == "averaged" else 0.06, lw=0)
                bottom.plot(xa, [r["median_angle_at_lift_deg"] for _, r in angled], **style)
        n = sorted({r["trials"] for r in rows if r["shape"] == shape})
        top.set_title(f"{shape} (n = {n[0] if n[0] == n[-1] else f'{n[0]}–{n[-1]}'} per point)", fontsize=10)
        top.set_ylim(-0.03, 1.03)
        bottom.axhline(10.0, color="k", lw=0.8, ls=":")
        bottom.set_xticks(range(len(values)), [f"{v:g}" for v in values])
        bottom.set_xlabel(label)
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success (lifted, held 2 s)")
    axes[1][0].set_ylabel(f"½(φ₁+φ₂) at lift, {kind} (°)\nmedian, interquartile band")
    axes[0][0].legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
