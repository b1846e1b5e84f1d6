"""What a suite run writes: the category's table, its rows as JSON, the counterexample CSVs, the validator CSV.

The table is the one the ARCH-COMP falsification reports print per row: falsified runs of the
runs, the mean and median simulations over the falsified runs, the mean wall time, and for the
runs that did not falsify their best (lowest) robustness, next to the best published figure.
A run counts as falsified when its counterexample is confirmed: violated under the spec's first
``[confirmation]`` setting, a tight-tolerance re-simulation (the package's rule). Simulations are
the search's; the confirmations' re-simulations are counted apart (``confirmation_simulations``).

Counterexamples: every falsifying run's input as a replayable CSV (fmpy's input format, a step as
two rows at the same time) with its start values beside it (``X.start.json``), under
``OUT/counterexamples/ROW_seedS.csv``: ``fmu-falsify replay SPEC X.csv --requirement REQ``
re-simulates it at the spec's tight tolerance.

The validator CSV is the form the competition's validator reads. Its format, as found: FalCAuN's
``utils/gen_validation_csv.sh`` (MasWag/FalCAuN-ARCH-COMP; it points to
gitlab.com/gernst/ARCH-COMP, FALS/2021/FALS/Validation.md, for the specification) writes one
row per run with the quoted columns ``"system","property","simulations","time","falsified","input"``
(2023: ``simulation_time`` added), ``falsified`` ``yes``/``no`` and ``input`` a MATLAB matrix
``[t u1 u2; t u1 u2; ...]``, time first. FalStar's validator (``falstar.falsification.Validation``)
reads those columns by name and, when present, ``instance``, ``robustness`` (the sign it checks
against its own simulation), ``parameters`` and ``stop time`` (the horizon it simulates to; without
it, the formula's). We write ``system, property, instance, simulations, time, falsified,
robustness, stop time, input``; a non-falsifying run has an empty input.
"""

from __future__ import annotations

import csv
import re
import statistics
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from arch_suite import SuiteRow

VALIDATOR_COLUMNS = ("system", "property", "instance", "simulations", "time", "falsified", "robustness",
                     "stop time", "input")


def _mean(v: Sequence[float]) -> float | None:
    return statistics.fmean(v) if v else None


def _median(v: Sequence[float]) -> float | None:
    return statistics.median(v) if v else None


def by_row(rows: Sequence[SuiteRow], results: Iterable[Mapping[str, Any]]) -> dict[str, list[Mapping[str, Any]]]:
    """The result rows of each suite row (by its spec reference), in seed order."""
    refs = {r.ref: r.name for r in rows}
    out: dict[str, list[Mapping[str, Any]]] = {r.name: [] for r in rows}
    for res in results:
        name = refs.get(str(res.get("spec")))
        if name is not None:
            out[name].append(res)
    for name in out:
        out[name].sort(key=lambda r: int(r.get("seed") or 0))
    return out


def summarize(rows: Sequence[SuiteRow], results: Iterable[Mapping[str, Any]], planned: int) -> list[dict[str, Any]]:
    """One entry per suite row: the category's figures (see the module docstring)."""
    from fmu_falsifier.campaign.store import holds_everywhere

    grouped = by_row(rows, results)
    out = []
    for row in rows:
        rs = grouped[row.name]
        ok = [r for r in rs if r.get("status") == "ok"]
        hit = [r for r in ok if r.get("falsified")]
        held = [r for r in ok if not r.get("falsified")]
        sims = [float(r["simulations"]) for r in hit if r.get("simulations") is not None]
        wall = [float(r["wall_seconds"]) for r in ok if r.get("wall_seconds") is not None]
        rob = [float(r["robustness"]) for r in held if r.get("robustness") is not None]
        best = row.best_anchor
        status = "missing" if row.missing else ("not run" if not rs else
                                                "complete" if len(rs) >= planned else "partial")
        out.append({
            "row": row.name, "requirement": row.requirement, "instance": row.instance,
            "status": status, "missing": row.missing, "spec": str(row.spec), "method": row.method,
            "runs": len(rs), "finished": len(ok), "errors": len(rs) - len(ok), "falsified": len(hit),
            "held": len(held),
            "robust": sum(1 for r in hit if holds_everywhere(r)),
            "mean_simulations": _mean(sims), "median_simulations": _median(sims),
            "mean_wall_seconds": _mean(wall),
            "best_robustness": min(rob) if rob else None,
            "time_limited": sum(1 for r in held if str(r.get("stop_reason") or "").startswith("time budget")),
            "confirmation_simulations": sum(int(r.get("confirmation_simulations") or 0) for r in ok),
            "budget": sorted({(r.get("budget") or {}).get("max_simulations") for r in rs} - {None}),
            "seeds": [r.get("seed") for r in rs],
            "expected": row.expected,
            "anchor": None if best is None else best.as_dict(),
            "anchors": [a.as_dict() for a in row.anchors],
        })
    return out


def _f(v: Any, fmt: str) -> str:
    return "–" if v is None else format(v, fmt)


def arch_markdown(summary: Sequence[Mapping[str, Any]]) -> str:
    """The ARCH table as Markdown, one line per row (a missing row says why)."""
    lines = ["| row | falsified | mean sims | median sims | mean wall (s) | best robustness (not falsified) "
             "| best published |",
             "|---|---:|---:|---:|---:|---:|---|"]
    for s in summary:
        anchors = "; ".join(a["text"] for a in s["anchors"]) or "–"
        if s["status"] == "missing":
            lines.append(f"| {s['row']} | missing: {s['missing']} | | | | | {anchors} |")
            continue
        if s["status"] == "not run":
            lines.append(f"| {s['row']} | not run | | | | | {anchors} |")
            continue
        cell = f"{s['falsified']}/{s['finished']}"
        notes = []
        if s["errors"]:
            notes.append(f"{s['errors']} errors")
        if s["time_limited"]:
            notes.append(f"{s['time_limited']} stopped by the time limit")
        if s["status"] == "partial":
            notes.append("partial")
        if notes:
            cell += f" ({', '.join(notes)})"
        lines.append(f"| {s['row']} | {cell} | {_f(s['mean_simulations'], '.1f')} "
                     f"| {_f(s['median_simulations'], 'g')} | {_f(s['mean_wall_seconds'], '.1f')} "
                     f"| {_f(s['best_robustness'], '+.4g')} | {anchors} |")
    return "\n".join(lines) + "\n"


def verdict(s: Mapping[str, Any]) -> str:
    """How the runs compare with the verdict the AINNCS category expects."""
    exp, n, k = s.get("expected"), s["finished"], s["falsified"]
    if not n:
        return "–"
    if exp == "falsified":
        return "agrees" if k == n else ("partly" if k else "missed")
    if exp == "verified":
        return "CONTRADICTS (a counterexample of a verified requirement)" if k else "agrees"
    return "–"


def ainncs_markdown(summary: Sequence[Mapping[str, Any]]) -> str:
    """The AINNCS table: expected verdict, falsified and held runs, mean simulations and wall time."""
    lines = ["| row | expected | falsified | held | errors | mean sims (falsified) | mean wall (s) "
             "| best robustness (held) | verdict |",
             "|---|---|---:|---:|---:|---:|---:|---:|---|"]
    for s in summary:
        exp = s.get("expected") or "–"
        if s["status"] in ("missing", "not run"):
            why = f"missing: {s['missing']}" if s["status"] == "missing" else "not run"
            lines.append(f"| {s['row']} | {exp} | {why} | | | | | | |")
            continue
        lines.append(f"| {s['row']} | {exp} | {s['falsified']}/{s['finished']} | {s['held']}/{s['finished']} "
                     f"| {s['errors']} | {_f(s['mean_simulations'], '.1f')} | {_f(s['mean_wall_seconds'], '.1f')} "
                     f"| {_f(s['best_robustness'], '+.4g')} | {verdict(s)} |")
    return "\n".join(lines) + "\n"


# -- counterexamples ----------------------------------------------------------------------------------

def counterexample_path(out: Path, row: SuiteRow, seed: int) -> Path:
    return out / "counterexamples" / f"{row.file_stem}_seed{seed}.csv"


def write_counterexamples(out: Path, rows: Sequence[SuiteRow], results: Iterable[Mapping[str, Any]],
                          times_of: Any) -> dict[tuple[str, int], Path]:
    """Every falsifying run's input CSV and start values; ``(row name, seed) -> CSV path``.

    ``times_of(row)`` is the row's simulation grid (the spec's), onto which the run's input was searched.
    """
    import numpy as np

    from fmu_falsifier.report import start_file, write_counterexample, write_start_values

    paths: dict[tuple[str, int], Path] = {}
    grouped = by_row(rows, results)
    for row in rows:
        for r in grouped[row.name]:
            cand = r.get("candidate")
            if r.get("status") != "ok" or not r.get("falsified") or not cand:
                continue
            path = counterexample_path(out, row, int(r["seed"]))
            path.parent.mkdir(parents=True, exist_ok=True)
            names = list(cand["w"])
            times = times_of(row)
            # a loop without inputs (the AINNCS instances: the initial state is the only freedom) has
            # an empty input; its counterexample is its start values
            w = (np.array([cand["w"][n] for n in names], dtype=float).reshape(len(names), -1) if names
                 else np.zeros((0, len(times))))
            write_counterexample(path, times, names, w)
            write_start_values(start_file(path), {**cand.get("fixed_start", {}), **cand.get("x0", {})})
            paths[(row.name, int(r["seed"]))] = path
    return paths


def matlab_matrix(path: Path) -> str:
    """A counterexample CSV as the validator's input: ``[t u1 ...; t u1 ...]`` (its rows, time first;
    a step is two rows at the same time, as in the CSV; times to 12 digits, values exact)."""
    from fmu_falsifier.trace import read_csv

    table = read_csv(path, steps=True)
    rows = [" ".join([format(float(t), ".12g"), *(repr(float(x)) for x in vals)])
            for t, vals in zip(table.times, table.values.T, strict=True)]
    return "[" + "; ".join(rows) + "]"


def validator_instance(row: SuiteRow) -> str:
    """The ``instance`` column of a row: ``1`` for ``i1`` (the validator's numbers), another name as it is."""
    return row.instance[1:] if re.fullmatch(r"i\d+", row.instance) else row.instance


def write_validator_csv(path: Path, rows: Sequence[SuiteRow], results: Iterable[Mapping[str, Any]],
                        counterexamples: Mapping[tuple[str, int], Path], horizon_of: Any) -> Path:
    """One line per run, in the columns of :data:`VALIDATOR_COLUMNS` (all quoted, as FalCAuN writes them)."""
    grouped = by_row(rows, results)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, quoting=csv.QUOTE_ALL)
        w.writerow(VALIDATOR_COLUMNS)
        for row in rows:
            for r in grouped[row.name]:
                if r.get("status") != "ok":
                    continue
                falsified = bool(r.get("falsified"))
                rob = r.get("confirmed_robustness") if falsified else r.get("robustness")
                cex = counterexamples.get((row.name, int(r["seed"])))
                w.writerow([row.system, row.property_name, validator_instance(row), r.get("simulations"),
                            f"{float(r.get('wall_seconds') or 0.0):.3f}", "yes" if falsified else "no",
                            "" if rob is None else repr(float(rob)), f"{horizon_of(row):g}",
                            matlab_matrix(cex) if falsified and cex is not None else ""])
    return path
