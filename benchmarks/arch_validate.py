"""Other tools' counterexamples on our FMUs: a competition validator CSV, every falsifying line replayed.

    python benchmarks/arch_validate.py RESULTS.csv [--out DIR] [--json FILE] [--specs DIR]

The ARCH-COMP falsification category checks every tool's claimed counterexamples with one validator
(FalStar's ``falsification/Validation.scala``): each tool hands in a CSV with one line per run, the
quoted columns ``system``, ``property``, ``falsified`` (``yes``/``no``), ``input`` (a MATLAB matrix
``[t u1 u2; t u1 u2; ...]``, time first, interpolated linearly, a step as two rows at one time) and,
optionally, ``instance``, ``robustness`` and ``stop time`` (``benchmarks/arch_tables.py`` writes ours in
the same form). This script is that check on our FMUs: for each line it finds our row (the spec of
``specs/arch/`` for the system, property and instance, as ``benchmarks/arch_comp_rows.toml`` names
them for the validator), writes the line's input as a replayable CSV (``OUT/LINE_ROW.csv``, what
``fmu-falsify replay`` reads), samples it on the spec's grid as ``replay`` does, and simulates it under
every setting of the spec's confirmation ensemble. It prints one line per CSV line:

``confirmed``
    claimed falsified and violated under our primary confirmation setting;
``NOT CONFIRMED``
    claimed falsified, but our re-simulation satisfies the requirement;
``outside the box``
    the input leaves the spec's input ranges: it proves nothing about the benchmark;
``held`` / ``violated``
    a line that claims no falsification but gives an input anyway: our verdict on it.

It also says whether the input lies in the row's declared class (instance 2: the pieces, at least 5 s
apart). An input that ends before the horizon is held at its last row (and one that starts after 0 at
its first), with a note. Exit status: 0 when every claim is confirmed, 1 when one is not (or lies
outside the box), 2 for a file that cannot be read (the message names the file, line and column).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import arch_suite  # noqa: E402
from arch_suite import ROOT, SuiteRow  # noqa: E402

from fmu_falsifier.errors import FalsifierError  # noqa: E402

PROG = "arch_validate.py"
REQUIRED = ("system", "property", "falsified", "input")
YES = ("yes", "true", "1")
NO = ("no", "false", "0", "")


class ValidationError(Exception):
    """A CSV that cannot be read: the message names the file, the line and the column."""


def parse_matrix(text: str, where: str) -> np.ndarray:
    """``[t u1 u2; t u1 u2; ...]`` (entries split by spaces or commas, rows by ``;`` or line breaks) as
    an array of rows; an error names ``where`` and the first row that is not numbers of one length."""
    body = text.strip()
    if not (body.startswith("[") and body.endswith("]")):
        raise ValidationError(f"{where}: expected a MATLAB matrix [t u1 ...; t u1 ...], found {text[:40]!r}")
    rows = [r for r in re.split(r"[;\n]", body[1:-1]) if r.strip()]
    if not rows:
        raise ValidationError(f"{where}: the input matrix has no rows")
    out: list[list[float]] = []
    for i, r in enumerate(rows, start=1):
        cells = [c for c in re.split(r"[\s,]+", r.strip()) if c]
        try:
            values = [float(c) for c in cells]
        except ValueError:
            raise ValidationError(f"{where}: matrix row {i} ({r.strip()!r}) is not a row of numbers") from None
        if not all(math.isfinite(v) for v in values):
            raise ValidationError(f"{where}: matrix row {i} has a value that is not finite")
        if out and len(values) != len(out[0]):
            raise ValidationError(f"{where}: matrix row {i} has {len(values)} entries, row 1 has {len(out[0])}")
        out.append(values)
    m = np.array(out, dtype=float)
    if m.shape[1] < 2:
        raise ValidationError(f"{where}: a matrix row needs a time and at least one input value")
    if np.any(np.diff(m[:, 0]) < 0):
        k = int(np.nonzero(np.diff(m[:, 0]) < 0)[0][0]) + 2
        raise ValidationError(f"{where}: matrix row {k}: time {m[k - 1, 0]:g} decreases (row {k - 1}: {m[k - 2, 0]:g})")
    return m


def read_lines(path: Path) -> list[tuple[int, dict[str, str]]]:
    """The CSV's lines with their line numbers; the columns checked by name (any order, any extra)."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ValidationError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    csv.field_size_limit(min(sys.maxsize, 2**31 - 1))   # a free-form input (a value per grid step) is one long field
    reader = csv.DictReader(io.StringIO(text, newline=""))   # a quoted matrix may span lines
    try:
        header = [h.strip() for h in (reader.fieldnames or [])]
        lines = [(reader.line_num, {k.strip(): (v or "").strip() for k, v in r.items() if k is not None})
                 for r in reader]
    except csv.Error as exc:
        raise ValidationError(f"{path}: line {reader.line_num}: not a CSV line ({exc})") from None
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise ValidationError(f"{path}: line 1: missing column(s) {', '.join(missing)}; the validator's CSV has "
                              f"the columns {', '.join(REQUIRED)} (and optionally instance, robustness, stop time)")
    return lines


def find_row(rows: Sequence[SuiteRow], line: dict[str, str]) -> SuiteRow | None:
    """Our row for a line's system, property and instance (instance 1 when the line names none; a number
    ``N`` is our ``iN``, another name is taken as it is, as ``arch_tables.validator_instance`` writes it)."""
    given = line.get("instance") or "1"
    instance = f"i{given}" if given.isdigit() else given
    for r in rows:
        if r.system == line["system"] and r.property_name == line["property"] and r.instance == instance:
            return r
    return None


def fmpy_robustness(spec: Any, requirement: str, csv_path: Path) -> float:
    """The requirement's robustness on plain ``fmpy.simulate_fmu`` of the input CSV (model exchange under
    CVode at rtol 1e-10 where the FMU offers it, else its co-simulation), its log read onto the spec's
    grid (linear between rows, the value after an event row)."""
    import fmpy

    from fmu_falsifier.stl import robustness
    from fmu_falsifier.trace import read_csv, sample_table

    problem = spec.problem(requirement)
    table = read_csv(csv_path, steps=True)
    rows = np.array(list(zip(table.times, *table.values, strict=True)),
                    dtype=[("time", float)] + [(n, float) for n in table.names])
    outputs = list(problem.system.structure.outputs)
    me = problem.system.capabilities.model_exchange
    result = fmpy.simulate_fmu(str(spec.fmu_path), stop_time=float(problem.times[-1]), output_interval=spec.grid,
                               input=rows, output=outputs, relative_tolerance=1e-10,
                               fmi_type="ModelExchange" if me else "CoSimulation")
    grid = problem.times
    values = sample_table(result["time"], np.array([result[n] for n in outputs]), grid)
    signals = {n: values[i] for i, n in enumerate(outputs)}
    signals.update(dict(zip(table.names, table.sample(grid), strict=True)))
    return float(robustness(spec.requirement(requirement).requirement().formula, signals, times=grid).value)


def replay_line(row: SuiteRow, matrix: np.ndarray, csv_path: Path, where: str,
                with_fmpy: bool = False) -> dict[str, Any]:
    """Simulate one line's input on our FMU under the spec's confirmation ensemble (and plain fmpy)."""
    from fmu_falsifier.report import read_counterexample
    from fmu_falsifier.signals import Candidate

    spec = arch_suite.spec_of(row)
    problem = spec.problem(row.requirement)
    names = problem.inputs.names
    if matrix.shape[1] != 1 + len(names):
        raise ValidationError(f"{where}: the input matrix has {matrix.shape[1] - 1} input column(s); "
                              f"{row.name} has {len(names)} ({', '.join(names)}, in this order)")
    if problem.initial.ranges:
        raise ValidationError(f"{where}: {row.name} searches start values "
                              f"({', '.join(problem.initial.names)}), which the validator's CSV does not carry")
    t0, t1 = float(problem.times[0]), float(problem.times[-1])
    notes = []
    m = matrix
    if m[0, 0] > t0:
        m = np.vstack([np.r_[t0, m[0, 1:]], m])
        notes.append(f"starts at t={matrix[0, 0]:g}: held back to {t0:g}")
    if m[-1, 0] < t1:
        m = np.vstack([m, np.r_[t1, m[-1, 1:]]])
        notes.append(f"ends at t={matrix[-1, 0]:g}: its last row held to the horizon {t1:g}")
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    with csv_path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["time", *names])
        w.writerows([[repr(float(x)) for x in r] for r in m])
    signals = read_counterexample(csv_path, names, problem.times)
    lo, hi = problem.inputs.lower[:, None], problem.inputs.upper[:, None]
    tol = 1e-9 * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
    outside = [n for n, bad in zip(names, np.any((signals < lo - tol) | (signals > hi + tol), axis=1), strict=True)
               if bad]
    if outside:
        notes.append(f"{', '.join(outside)} outside the spec's range")
    candidate = Candidate(np.zeros(0), signals, origin="validation")
    settings = problem.confirmation_settings()
    values = []
    for s in settings:
        ev = problem.evaluate(candidate, options=s, record=False)
        values.append(math.nan if ev.failed else float(ev.value))
        if ev.failed:
            notes.append(f"the simulation under {problem.setting_document(s)['solver']} failed: {ev.error}")
    plain = fmpy_robustness(spec, row.requirement, csv_path) if with_fmpy else None
    return {"robustness": values[0], "fmpy": plain,
            "settings": [{**problem.setting_document(s), "robustness": v}
                         for s, v in zip(settings, values, strict=True)],
            "in_class": bool(problem.in_class(candidate)), "outside": outside, "notes": notes,
            "csv": str(csv_path)}


def verdict_of(claimed: bool, result: dict[str, Any]) -> str:
    if result["outside"]:
        return "outside the box"
    rob = result["robustness"]
    if math.isnan(rob):
        return "simulation failed"
    if claimed:
        return "confirmed" if rob < 0 else "NOT CONFIRMED"
    return "violated" if rob < 0 else "held"


def validate(path: Path, rows: Sequence[SuiteRow], out: Path, with_fmpy: bool = False) -> list[dict[str, Any]]:
    """One entry per line of ``path`` (see the module docstring)."""
    entries = []
    for n, line in read_lines(path):
        where = f"{path}: line {n}"
        flag = line["falsified"].lower()
        if flag not in YES + NO:
            raise ValidationError(f"{where}, column falsified: expected yes or no, found {line['falsified']!r}")
        claimed = flag in YES
        entry: dict[str, Any] = {"line": n, "system": line["system"], "property": line["property"],
                                 "instance": line.get("instance") or "1", "claimed": claimed,
                                 "claimed_robustness": _number(line.get("robustness"), f"{where}, column robustness")}
        row = find_row(rows, line)
        if row is None:
            entry.update(row=None, verdict="no such row",
                         notes=[f"no row of ours is system {line['system']!r}, property {line['property']!r}, "
                                f"instance {entry['instance']}"])
        elif row.missing:
            entry.update(row=row.name, verdict="not run", notes=[row.missing])
        elif not line["input"]:
            if claimed:
                raise ValidationError(f"{where}, column input: a falsifying line needs its input matrix")
            entry.update(row=row.name, verdict="no input", notes=[])
        else:
            matrix = parse_matrix(line["input"], f"{where}, column input")
            try:
                result = replay_line(row, matrix, out / f"line{n}_{row.file_stem}.csv", where, with_fmpy)
            except FalsifierError as exc:   # an input the harness cannot read onto the spec's grid
                raise ValidationError(f"{where}: {str(exc).splitlines()[0]}") from None
            entry.update(row=row.name, **result, verdict=verdict_of(claimed, result))
        entries.append(entry)
    return entries


def _number(text: str | None, where: str) -> float | None:
    if text is None or text == "":
        return None
    try:
        return float(text)
    except ValueError:
        raise ValidationError(f"{where}: expected a number, found {text!r}") from None


def markdown(entries: Sequence[dict[str, Any]]) -> str:
    head = ("| line | row | claimed | claimed robustness | our robustness (primary) | other settings | plain fmpy | "
            "in class | verdict | notes |\n|---:|---|---|---:|---:|---|---:|---|---|---|")
    lines = [head]
    for e in entries:
        rob = e.get("robustness")
        others = ", ".join(f"{s['solver']}: {s['robustness']:+.6g}" for s in e.get("settings", [])[1:])
        claimed_rob = "" if e.get("claimed_robustness") is None else f"{e['claimed_robustness']:+.6g}"
        inst = e["instance"]
        name = e.get("row") or f"{e['system']} {e['property']} {'i' * inst.isdigit()}{inst}"
        plain = "" if e.get("fmpy") is None else f"{e['fmpy']:+.6g}"
        lines.append(f"| {e['line']} | {name} | "
                     f"{'yes' if e['claimed'] else 'no'} | {claimed_rob} | "
                     f"{'' if rob is None else f'{rob:+.6g}'} | {others} | "
                     f"{plain} | "
                     f"{'' if 'in_class' not in e else ('yes' if e['in_class'] else 'no')} | {e['verdict']} | "
                     f"{'; '.join(e.get('notes') or [])} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog=PROG, description="Replay a competition validator CSV (other tools' "
                                "counterexamples) on our FMUs under each row's confirmation ensemble.")
    p.add_argument("csv", type=Path, metavar="RESULTS.csv", help="the validator CSV (one line per run)")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="where each line's input goes as a replayable CSV (default: out/arch_validate/NAME)")
    p.add_argument("--json", type=Path, metavar="FILE", help="also write the entries as JSON to FILE")
    p.add_argument("--specs", type=Path, metavar="DIR", help="the spec folder (default: specs/arch)")
    p.add_argument("--fmpy", action="store_true",
                   help="also simulate each input with plain fmpy (CVode at rtol 1e-10) and give its robustness")
    args = p.parse_args(argv)
    rows = arch_suite.arch_rows(args.specs)
    arch_suite.prepare(rows)
    out = (args.out or ROOT / "out" / "arch_validate" / args.csv.stem).resolve()
    try:
        entries = validate(args.csv, rows, out, with_fmpy=args.fmpy)
    except ValidationError as exc:
        sys.stderr.write(f"{PROG}: {exc}\n")
        return 2
    sys.stdout.write(markdown(entries))
    claims = [e for e in entries if e["claimed"]]
    bad = [e for e in entries if e["verdict"] in ("NOT CONFIRMED", "outside the box", "simulation failed")]
    sys.stdout.write(f"\n{sum(e['verdict'] == 'confirmed' for e in claims)} of {len(claims)} claimed "
                     f"counterexamples confirmed on our FMUs; inputs written to {out}\n")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(entries, indent=1, default=str) + "\n", encoding="utf-8")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
