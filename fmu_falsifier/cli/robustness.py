"""``robustness FORMULA --trace CSV``: an STL formula on a recorded trace."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..argtypes import positive_float
from ..jsonio import json_float
from .output import EXIT_OK, UsageError, print_json, stdout


def robustness_line(rob: Any) -> str:
    """``robustness -0.2 (critical time 32.5 s, predicate p <= 87.5)``: one result as text."""
    t = json_float(rob.critical_time, "null")
    s = f"robustness {float(rob.value):.6g}"
    if t is not None:
        s += f" (critical time {t:g} s"
        s += f", predicate {rob.critical_predicate_text})" if rob.critical_predicate_text else ")"
    return s


def cmd_robustness(args: argparse.Namespace) -> int:
    """Robustness of an STL formula on a CSV trace (``time`` column, then one column per signal)."""
    from .. import stl
    from ..report import robustness_document

    if not Path(args.trace).is_file():
        raise UsageError(f"--trace {args.trace}: no such file")
    rob = stl.robustness_from_csv(args.formula, args.trace, grid=args.grid)
    if args.json:
        print_json(robustness_document(rob))
    else:
        stdout().write(robustness_line(rob) + "\n")
    return EXIT_OK


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser("robustness", parents=[common], help="robustness of a formula on a CSV trace")
    p.add_argument("formula", metavar="FORMULA", help="an STL formula (docs/stl.md), quoted")
    p.add_argument("--trace", required=True, metavar="CSV",
                   help="the trace: a time column, then one column per signal")
    p.add_argument("--grid", type=positive_float, metavar="STEP",
                   help="read the trace onto a uniform grid of STEP seconds (linear between rows, a repeated "
                        "time as a step): for variable-step logs such as Simulink's")
    p.add_argument("--json", action="store_true",
                   help="print a JSON document (robustness, critical time, predicate and point) on standard output")
    p.set_defaults(func=cmd_robustness)
