"""The ARCH-COMP protocol command (``benchmarks/arch_comp.py``), as a real subprocess on cheap rows.

The full figures come from ``python benchmarks/arch_comp.py`` (10 runs a row, budget 1500, see
docs/arch-comp.md); here the smoke subset: SC/i1 (falsified within a few simulations) for the
table, the JSON, the counterexample CSVs and the validator CSV; NNx/i2 (cheap, 3 s horizon) for an
interrupted campaign that resumes; the row selection and the one-line usage errors.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "benchmarks" / "arch_comp.py"
VALIDATE = ROOT / "benchmarks" / "arch_validate.py"
sys.path.insert(0, str(ROOT / "benchmarks"))

import arch_suite  # noqa: E402

OURS = ("sc_i1", "sc_i2", "nn_i1", "nn_i2", "nnx_i1", "nnx_i2")


def script(*args: str, path: Path = SCRIPT, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, str(path), *args], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=timeout)


def results(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines() if line.strip()]


def table_line(stdout: str, row: str) -> list[str]:
    (line,) = [ln for ln in stdout.splitlines() if ln.startswith(f"| {row} |")]
    return [c.strip() for c in line.strip("|").split("|")]


@pytest.mark.parametrize("stem", OURS)
def test_the_specs_of_our_models_are_rows_with_the_instance_classes(stem, shipped_fmus):
    from fmu_falsifier.spec import load_spec
    from fmu_falsifier.verify import input_class

    spec = load_spec(ROOT / "specs" / "arch" / f"{stem}.toml")
    expected = {"sc": ("SC",), "nn": ("NN", "NNb"), "nnx": ("NNx",)}[stem.split("_")[0]]
    assert spec.requirement_names == expected
    assert spec.horizon == {"sc": 35.0, "nn": 40.0, "nnx": 3.0}[stem.split("_")[0]]
    problem = spec.problem(expected[0])
    (name,) = problem.inputs.names
    lo, hi = float(problem.inputs.lower[0]), float(problem.inputs.upper[0])
    assert (lo, hi) == {"sc": (3.99, 4.01), "nn": (1.0, 3.0), "nnx": (1.95, 2.05)}[stem.split("_")[0]]
    cls = input_class(spec, problem)[1]
    assert cls == {"sc_i1": "free-form input on the grid", "sc_i2": "Fs: 20 pieces of 1.75 s",
                   "nn_i1": "Ref: hold, 13 control points at searched times at least 3 s apart",
                   "nn_i2": "Ref: 3 pieces of 13.3333 s",
                   "nnx_i1": "Ref: hold, 3 control points at searched times at least 1 s apart",
                   "nnx_i2": "Ref: 3 pieces of 1 s"}[stem]
    if stem.startswith("nn_"):   # NNb is NN with beta = 0.04
        assert "0.04*abs(Ref)" in spec.requirement("NNb").formula and "0.03" not in spec.requirement("NNb").formula


def test_the_rows_file_lists_the_suite_with_the_issues_anchors():
    rows = {r.name: r for r in arch_suite.arch_rows()}
    for req in ("AT1", "AT2", "AT6a", "AT6b", "AT6c", "AT6abc", "CC1", "CC4", "CCx", "NN", "NNb", "NNx", "SC"):
        assert {f"{req}/i1", f"{req}/i2"} <= set(rows), req
    assert {"AFC27/i2", "AFC29/i2", "AFC33/i2", "AT54/i1", "AT54/i2"} <= set(rows)
    assert rows["NN/i1"].best_anchor.text() == "MoonLight 2024: 10/10, 26.8"
    assert rows["NN/i2"].best_anchor.mean_simulations == 48.0
    assert rows["NNx/i1"].best_anchor.text().startswith("MoonLight 2024: 9/10, 142.7 (")
    assert rows["NNx/i2"].best_anchor.falsified == 0
    assert rows["SC/i1"].best_anchor.text() == "zlscheck 2020: 50/50, 2.1"
    assert rows["SC/i2"].best_anchor.runs is None               # no tool has falsified it
    assert rows["AT6c/i1"].best_anchor.tool == "FalCAuN"         # 10/10 beats zlscheck's 32/50
    assert (rows["NNb/i1"].property_name, rows["SC/i1"].property_name) == ("(NN 0.005 0.04)", "SCa")
    # zlscheck's CC anchors, also on the model it measured them on (its Zelus port), under another system
    assert rows["CC5/zelus_i2"].best_anchor.text() == ("zlscheck 2020: 50/50, 2.02 "
                                                       "(on this port; the issue gives no instance)")
    assert {rows[f"CC{k}/zelus_i{i}"].system for k in range(1, 6) for i in (1, 2)} == {"CCzelus"}
    for r in rows.values():
        assert r.spec.name.endswith(f"_{r.instance}.toml"), r.name
        if r.spec.stem in OURS:
            assert r.missing is None, (r.name, r.missing)


def test_expected_verdicts_are_read_from_the_requirement_tables():
    text = ('# expected: verified\nname = "x"\n[simulation]\n# expected: falsified\n'
            '[requirements.a]\nformula = "x"\n[requirements."b c"]\n  # Expected: FALSIFIED\nformula = "y"\n')
    # before any table: every requirement's; in another table: not a requirement's; case does not matter
    assert arch_suite.expected_verdicts(text) == {"": "verified", "b c": "falsified"}


def test_the_protocol_on_one_row_writes_the_table_json_counterexamples_and_validator_csv(shipped_fmus, tmp_path):
    out, doc_path = tmp_path / "out", tmp_path / "rows.json"
    done = script("--rows", "SC/i1", "--runs", "2", "--budget", "10", "--workers", "2", "--out", str(out),
                  "--json", str(doc_path))
    assert done.returncode == 0, done.stderr
    runs = results(out)
    assert sorted(r["seed"] for r in runs) == [0, 1] and all(r["status"] == "ok" for r in runs)
    assert all(r["budget"]["max_simulations"] == 10 and r["simulations"] <= 10 for r in runs)
    hit = [r for r in runs if r["falsified"]]
    cells = table_line(done.stdout, "SC/i1")
    assert cells[1] == f"{len(hit)}/2" and cells[-1] == "zlscheck 2020: 50/50, 2.1"
    doc = json.loads(doc_path.read_text())
    assert doc == json.loads((out / "suite_rows.json").read_text())
    (row,) = doc["rows"]
    assert (row["requirement"], row["instance"], row["runs"], row["falsified"]) == ("SC", "i1", 2, len(hit))
    assert row["anchor"]["mean_simulations"] == 2.1 and doc["budget"] == 10 and doc["seeds"] == [0, 1]
    if hit:
        sims = sorted(r["simulations"] for r in hit)
        assert row["mean_simulations"] == pytest.approx(sum(sims) / len(sims))
        assert cells[2] == f"{sum(sims) / len(sims):.1f}"
    held = [r["robustness"] for r in runs if not r["falsified"]]
    assert row["best_robustness"] == (min(held) if held else None)
    assert row["mean_wall_seconds"] == pytest.approx(sum(r["wall_seconds"] for r in runs) / 2)
    with (out / "validation.csv").open(newline="") as f:
        lines = list(csv.reader(f))
    assert lines[0] == ["system", "property", "instance", "simulations", "time", "falsified", "robustness",
                        "stop time", "input"]
    assert len(lines) == 3 and '"SC","SCa","1",' in (out / "validation.csv").read_text()
    assert sorted(ln[5] for ln in lines[1:]) == sorted("yes" if r["falsified"] else "no" for r in runs)
    assert len(row["counterexamples"]) == len(hit)
    for r, line in zip(sorted(runs, key=lambda r: r["seed"]), lines[1:], strict=True):
        assert line[3] == str(r["simulations"]) and line[7] == "35"
        if not r["falsified"]:
            assert line[8] == ""
            continue
        cex = out / "counterexamples" / f"SC_i1_seed{r['seed']}.csv"
        assert str(cex) in row["counterexamples"] and cex.with_name(cex.stem + ".start.json").is_file()
        # the validator's input is the CSV's rows, time first, a step as two rows at one time
        csv_rows = [[float(x) for x in ln.split(",")] for ln in cex.read_text().splitlines()[1:]]
        matrix = [[float(x) for x in part.split()] for part in line[8].strip("[]").split(";")]
        assert len(matrix) == len(csv_rows)
        assert all(m == pytest.approx(c, abs=1e-11) for m, c in zip(matrix, csv_rows, strict=True))
        assert matrix[0][0] == 0.0 and matrix[-1][0] == 35.0
        assert all(3.99 <= m[1] <= 4.01 for m in matrix)
        assert float(line[6]) == pytest.approx(r["confirmed_robustness"]) and float(line[6]) < 0
        replay = subprocess.run([sys.executable, "-m", "fmu_falsifier.cli", "replay", "specs/arch/sc_i1.toml",
                                 str(cex), "--json"], cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert replay.returncode == 0, replay.stderr
        back = json.loads(replay.stdout)
        assert back["falsified"] and back["robustness"] == pytest.approx(r["confirmed_robustness"], abs=1e-9)
    # the validator CSV read back as another tool's would be: every claimed counterexample confirmed
    checked = script(str(out / "validation.csv"), "--out", str(tmp_path / "validated"),
                     "--json", str(tmp_path / "validated.json"), path=VALIDATE)
    assert checked.returncode == 0, checked.stdout + checked.stderr
    entries = json.loads((tmp_path / "validated.json").read_text())
    assert [e["verdict"] for e in entries] == ["confirmed" if r["falsified"] else "no input"
                                               for r in sorted(runs, key=lambda r: r["seed"])]
    for e in entries:
        if e["claimed"]:
            assert e["robustness"] == pytest.approx(e["claimed_robustness"], abs=1e-9) and e["in_class"]


def test_an_interrupted_campaign_resumes_where_it_stopped(shipped_fmus, tmp_path):
    out = tmp_path / "out"
    args = ["--rows", "NNx/i2", "--runs", "3", "--budget", "30", "--workers", "1", "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, str(SCRIPT), *args], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not ((out / "results.jsonl").is_file() and results(out)):
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    first = results(out)
    assert proc.returncode == 130, stderr
    assert "interrupted by SIGTERM; run the same command again to continue" in stderr
    assert 1 <= len(first) < 3 and "(partial)" in table_line(stdout, "NNx/i2")[1]
    again = script(*args)
    assert again.returncode == 0, again.stderr
    assert f"{len(first)} runs were already recorded" in again.stderr
    final = results(out)
    assert sorted(r["seed"] for r in final) == [0, 1, 2] and final[:len(first)] == first   # none redone or lost
    assert table_line(again.stdout, "NNx/i2")[1] in {f"{k}/3" for k in range(4)}
    other = script("--rows", "NNx/i2", "--runs", "3", "--budget", "31", "--out", str(out))   # another protocol
    assert other.returncode == 2 and other.stderr.count("\n") == 1
    assert "holds runs with a budget of 30 simulations, not 31" in other.stderr


def test_rows_are_selected_by_globs_and_missing_rows_are_listed(shipped_fmus, tmp_path):
    listed = script("--list", "--rows", "NN*,SC/i2")
    assert listed.returncode == 0, listed.stderr
    assert [ln.split("\t")[0] for ln in listed.stdout.splitlines()] == [
        "NN/i1", "NN/i2", "NNb/i1", "NNb/i2", "NNx/i1", "NNx/i2", "SC/i2"]
    empty = tmp_path / "specs"        # a spec folder without the AT specs: AT1/i1 is missing, not an error
    empty.mkdir()
    done = script("--specs", str(empty), "--rows", "AT1/i1,NN/i1", "--runs", "1", "--out", str(tmp_path / "o"))
    assert done.returncode == 0, done.stderr
    cells = table_line(done.stdout, "AT1/i1")
    assert cells[1] == f"missing: no spec {empty / 'autotrans_i1.toml'}" and cells[-1] == "zlscheck 2020: 50/50, 3.38"
    assert table_line(done.stdout, "NN/i1")[1].startswith("missing: no spec")
    assert "0 of 2 rows can run" in done.stderr


@pytest.mark.parametrize("args, message", [
    (["--rows", "ZZ9/i1"], "--rows: no row matches 'ZZ9/i1'"),
    (["--rows", ","], "--rows: expected row names or patterns"),
    (["--budget", "0"], "argument --budget: expected a positive whole number"),
    (["--runs", "2", "--seeds", "1,2,3"], "--runs 2 but --seeds lists 3 seeds"),
    (["--seeds", "a,b"], "argument --seeds: expected seeds such as 0,1,2 or 0-9"),
    (["--suite", "f16"], "argument --suite: invalid choice: 'f16'"),
    (["--summarize", "--rows", "SC/i1", "--out", "/nonexistent/arch"], "--summarize: /nonexistent/arch has no"),
])
def test_bad_options_are_one_clear_line(args, message):
    done = script(*args)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and done.stderr.startswith("arch_comp.py: error: "), done.stderr
    assert message in done.stderr and "Traceback" not in done.stderr


def test_the_ainncs_entry_point_runs_the_same_code_on_its_rows(shipped_fmus, tmp_path):
    specs = tmp_path / "ainncs"
    specs.mkdir()
    text = (ROOT / "specs" / "arch" / "sc_i1.toml").read_text()
    text = text.replace('fmu = "../../fmus/build/SteamCondenser.fmu"', f'fmu = "{shipped_fmus / "SteamCondenser.fmu"}"')
    text = text.replace("[requirements.SC]", "[requirements.condenser]\n# expected: falsified")
    (specs / "steam_2023.toml").write_text(text)
    ainncs = ROOT / "benchmarks" / "ainncs.py"
    listed = script("--specs", str(specs), "--list", path=ainncs)
    assert listed.returncode == 0, listed.stderr
    assert listed.stdout.split("\t")[0] == "condenser/2023" and listed.stdout.rstrip().endswith("expected: falsified")
    (tmp_path / "empty").mkdir()
    none = script("--specs", str(tmp_path / "empty"), path=ainncs)
    assert none.returncode == 0 and none.stderr.startswith("ainncs.py: no rows: ")
    bad = script("--specs", str(specs), "--rows", "x/1999", path=ainncs)
    assert bad.returncode == 2 and bad.stderr.startswith("ainncs.py: error: --rows: no row matches 'x/1999'")


def test_ainncs_rows_that_share_a_requirement_name_are_named_by_their_benchmark(tmp_path):
    for stem, req in (("pend_2023", "safe"), ("cart_2023", "safe"), ("cart_2024", "safe"), ("acc_2024", "gap")):
        (tmp_path / f"{stem}.toml").write_text(f'name = "{stem}"\n[requirements.{req}]\nformula = "always x < 1"\n')
    names = sorted(r.name for r in arch_suite.ainncs_rows(tmp_path))
    assert names == ["cart.safe/2023", "gap/2024", "pend.safe/2023", "safe/2024"]


def test_the_doc_block_is_found_only_between_marker_lines(tmp_path) -> None:
    """docs/arch-comp.md quotes its own markers in the option table: the table goes between the marker
    lines, and the quote stays (it once swallowed the option table)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
    try:
        from _common import write_block
    finally:
        sys.path.pop(0)
    page = tmp_path / "page.md"
    quoted = "| `--doc FILE` | between `<!-- t:start -->` and `<!-- t:end -->` lines |\n"
    page.write_text(f"{quoted}\n<!-- t:start -->\nold table\n<!-- t:end -->\nafter\n")
    write_block(page, "t", "new table", "cmd", 0)
    text = page.read_text()
    assert text.startswith(quoted) and "new table" in text and "old table" not in text and text.endswith("after\n")
    write_block(tmp_path / "fresh.md", "t", "first", "cmd", 0)            # no block yet: appended
    assert "<!-- t:start -->" in (tmp_path / "fresh.md").read_text()


FOREIGN = """"system","property","instance","falsified","robustness","input"
"NN","NNx","2","yes","-0.0105","[0 2.05; 1 2.05; 1 1.95; 2 1.95; 2 2.05; 3 2.05]"
"NN","NNx","2","yes","-0.01","[0 2.0; 3 2.0]"
"NN","NNx","2","yes","-0.05","[0 2.05; 1 2.05; 1 1.95; 2 1.95; 2 2.08; 3 2.08]"
"NN","NNx","1","no","",""
"AT","AT9","1","no","",""
"""


def test_other_tools_counterexamples_are_replayed_on_our_fmus(shipped_fmus, tmp_path):
    """A validator CSV as another tool hands it in: a square wave that violates NNx (confirmed), a constant
    reference claimed as a counterexample (it satisfies NNx: NOT CONFIRMED), an input outside the range,
    a line without input, a row we do not have; then a malformed matrix, refused naming line and column."""
    foreign = tmp_path / "tool.csv"
    foreign.write_text(FOREIGN)
    done = script(str(foreign), "--out", str(tmp_path / "o"), "--json", str(tmp_path / "e.json"), "--fmpy",
                  path=VALIDATE)
    assert done.returncode == 1, done.stdout + done.stderr           # a claim is not confirmed
    entries = json.loads((tmp_path / "e.json").read_text())
    assert [e["verdict"] for e in entries] == ["confirmed", "NOT CONFIRMED", "outside the box", "no input",
                                               "no such row"]
    assert entries[0]["robustness"] < 0 and entries[0]["in_class"]
    assert entries[0]["fmpy"] == pytest.approx(entries[0]["robustness"], abs=1e-5)   # plain fmpy agrees
    assert entries[1]["robustness"] >= 0.0397                        # a constant Ref satisfies NNx
    assert entries[2]["outside"] == ["Ref"] and not entries[2]["in_class"]
    replayed = subprocess.run([sys.executable, "-m", "fmu_falsifier.cli", "replay", "specs/arch/nnx_i2.toml",
                               entries[0]["csv"], "--json"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert json.loads(replayed.stdout)["robustness"] == pytest.approx(entries[0]["robustness"], abs=1e-12)
    assert "1 of 3 claimed counterexamples confirmed" in done.stdout
    foreign.write_text(FOREIGN.replace("[0 2.0; 3 2.0]", "[0 2.0; 3 x]"))
    bad = script(str(foreign), "--out", str(tmp_path / "o"), path=VALIDATE)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert f"{foreign}: line 3, column input: matrix row 2 ('3 x') is not a row of numbers" in bad.stderr


def test_the_validator_csv_reader_takes_long_and_multi_line_matrices(tmp_path):
    """A free-form input is one value per grid step: a field far above csv's default limit of 131072
    characters; a tool may also break a quoted matrix over lines."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        from arch_validate import ValidationError, parse_matrix, read_lines
    finally:
        sys.path.pop(0)
    big = "[" + "; ".join(f"{k * 0.01!r} {4.0 + 1e-3 * math.sin(k):.17g}" for k in range(7001)) + "]"
    assert len(big) > 131072
    p = tmp_path / "r.csv"
    p.write_text(f'"system","property","falsified","input"\n"SC","SCa","yes","{big}"\n'
                 '"NN","NNx","yes","[0 2.05; 1 2.05\n1 1.95; 3 1.95]"\n')
    (n1, first), (n2, second) = read_lines(p)
    assert parse_matrix(first["input"], "x").shape == (7001, 2)
    assert parse_matrix(second["input"], "x").tolist() == [[0, 2.05], [1, 2.05], [1, 1.95], [3, 1.95]]
    assert (n1, n2) == (2, 4)
    p.write_text('"system","property","input"\n"SC","SCa","[0 1]"\n')
    with pytest.raises(ValidationError, match="line 1: missing column.*falsified"):
        read_lines(p)


def test_runs_of_a_spec_edited_since_are_left_out_of_the_table(shipped_fmus, tmp_path):
    """A recorded run measured the spec as it was: after an edit the table leaves it out (and says so)
    until a resumed campaign runs it again."""
    specs = tmp_path / "specs"
    specs.mkdir()
    text = (ROOT / "specs" / "arch" / "sc_i1.toml").read_text()
    spec = specs / "sc_i1.toml"
    spec.write_text(text.replace('fmu = "../../fmus/build/', f'fmu = "{(ROOT / "fmus" / "build").as_posix()}/'))
    out = tmp_path / "out"
    args = ["--rows", "SC/i1", "--runs", "1", "--budget", "4", "--workers", "1", "--out", str(out),
            "--specs", str(specs)]
    assert script(*args).returncode == 0
    spec.write_text(spec.read_text() + "\n# edited\n")
    summary = script("--summarize", *args)
    assert summary.returncode == 0, summary.stderr
    assert "1 recorded run(s) of a spec that has changed since are left out" in summary.stderr
    assert table_line(summary.stdout, "SC/i1")[1] == "not run"
    again = script(*args)
    assert again.returncode == 0 and table_line(again.stdout, "SC/i1")[1] in {"0/1", "1/1"}
    assert "left out" not in script("--summarize", *args).stderr


def test_the_validator_instance_column_round_trips_numbers_and_names():
    """``i2`` is written ``2`` (the validator's numbers) and a row named otherwise (``zelus_i2``, zlscheck's
    port) as its name; reading a line back finds the same row either way."""
    import arch_tables
    from arch_validate import find_row

    rows = arch_suite.arch_rows()
    by_name = {r.name: r for r in rows}
    assert arch_tables.validator_instance(by_name["CC4/i2"]) == "2"
    assert arch_tables.validator_instance(by_name["CC4/zelus_i2"]) == "zelus_i2"
    for name in ("CC4/i2", "CC4/zelus_i2", "AT1/i1"):
        row = by_name[name]
        line = {"system": row.system, "property": row.property_name, "instance": arch_tables.validator_instance(row)}
        assert find_row(rows, line) is row
    assert find_row(rows, {"system": "CC", "property": "CC4", "instance": ""}) is by_name["CC4/i1"]
