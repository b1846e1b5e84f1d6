"""The ``adjoint`` gradient storage across events (issue 24, item 2), on the FMI 3.0 twins of our event
FMUs built here from source: FMU-state snapshots at the events, one ``fmi3GetAdjointDerivative`` per
continuous stage, the jumps by the probes. The same discrete gradient as the stored stage Jacobians,
the derivative of the real simulation, no per-stage Jacobian kept; without FMU state the stage
Jacobians as before, saying why."""

from __future__ import annotations

import gc
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_run import cli

from fmu_falsifier.errors import FmuError
from fmu_falsifier.fmu import FmuSystem
from fmu_falsifier.fmu.linear import adjoint_storage
from fmu_falsifier.gradients.adjoint import gradient
from fmu_falsifier.gradients.check import check_gradient
from fmu_falsifier.problem import Candidate, Problem, Requirement, SimulationOptions
from fmu_falsifier.signals import InitialSpace, InputRange, InputSpace
from fmu_falsifier.stl import robustness

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = ["BouncingBall", "Thermostat", "Quantizer", "StepEvents", "DiscreteController", "Terminator",
           "SteamCondenser"]

# FMU: (requirement, (input, lo, hi, mid, amplitude), (searched start value, lo, hi, nominal), horizon,
#       the kinds of event the candidate meets, at least how many)
CASES = {
    "BouncingBall": ("always[2.5,3] (h <= 0.5)", ("F", -5, 5, 0.0, 2.0), ("h", 0.5, 1.5, 1.0), 3.0, {"state"}, 4),
    "Thermostat": ("always[8,10] (T <= 20.5)", ("T_amb", 5, 15, 10.0, 3.0), ("T", 17.0, 18.5, 18.0), 10.0,
                   {"state"}, 4),
    "Quantizer": ("always[8,10] (y <= 0.5)", ("u", -2, 2, 0.0, 1.5), ("y", -0.5, 0.5, 0.0), 10.0, {"state"}, 10),
    "StepEvents": ("always[8,10] (x <= 0.5)", ("u", -0.5, 0.5, 0.0, 0.3), ("x", -0.5, 0.5, 0.0), 10.0, {"step"}, 4),
    # sampled every 0.1 s: time events (the samples' dependence on x is the sampled mode's, not checked here)
    "DiscreteController": ("always[4,5] (x <= 0.5)", ("d", -1, 1, 0.0, 0.3), ("x", -0.5, 0.5, 0.0), 5.0,
                           {"time"}, 40),
    "SteamCondenser": ("always[2,3] (p <= 90)", ("Fs", 3.9, 4.1, 4.0, 0.05), ("P", 89.0, 91.0, 90.0), 3.0,
                       {"time"}, 1),
    # overflows and terminates (a state event) at t ≈ 2.8
    "Terminator": ("always[0,2.5] (L <= 1.5)", ("q_in", 0, 2, 1.0, 0.2), ("L", 0.0, 0.5, 0.1), 20.0, {"state"}, 1),
}
# where the discrete gradient is the derivative of the simulation (DiscreteController: see above)
DIFFERENTIABLE = ["BouncingBall", "Thermostat", "Quantizer", "StepEvents", "Terminator"]


NEEDED = [*FOLDERS, "BouncingBallNoState", "SteamCondenserNoState"]
SHIPPED = ROOT / "fmus" / "build" / "fmi3"


@pytest.fixture(scope="module")
def twins(tmp_path_factory) -> dict[str, Path]:
    """name -> FMI 3.0 .fmu (ME + CS, fmi3GetAdjointDerivative): fmus/build.py's fmus/build/fmi3 when it
    holds them all, else built here from source with real gcc."""
    if all((SHIPPED / f"{n}.fmu").exists() for n in NEEDED):
        return {n: SHIPPED / f"{n}.fmu" for n in NEEDED}
    spec = importlib.util.spec_from_file_location("fmus_build_adjoint_events", ROOT / "fmus" / "build.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["fmus_build_adjoint_events"] = mod
    spec.loader.exec_module(mod)
    paths = mod.build_all(tmp_path_factory.mktemp("adjoint_events"), FOLDERS, versions=("3",))
    return {p.stem: p for p in paths}


def problem_and_candidate(path: Path, name: str, storage: str = "adjoint") -> tuple[Problem, Candidate]:
    req, (u, lo, hi, mid, amp), (x, xl, xh, xn), horizon, _, _ = CASES[name]
    t = np.round(np.arange(int(round(horizon / 0.01)) + 1) * 0.01, 10)
    problem = Problem(FmuSystem(path), Requirement.parse(req), InputSpace((InputRange(u, lo, hi, mid),), t),
                      initial=InitialSpace((InputRange(x, xl, xh, xn),)),
                      options=SimulationOptions(gradient_storage=storage))
    return problem, Candidate(problem.initial.nominal(), mid + amp * np.sin(0.9 * t[None, :] + 1.0))


def discrete_gradient(problem: Problem, tr):
    return gradient(tr, robustness(problem.requirement.formula, tr), mode="discrete", cost="distance",
                    initial_states=problem.initial.names)


def relative(a, b) -> float:
    """The largest difference of the input and start-value gradients, relative to the largest entry."""
    scale = max(np.max(np.abs(b.dw)), np.max(np.abs(b.dx0)))
    return max(np.max(np.abs(a.dw - b.dw)), np.max(np.abs(a.dx0 - b.dx0))) / scale


@pytest.mark.parametrize("name", list(CASES))
def test_the_adjoint_storage_across_events_gives_the_stage_jacobians_gradient(twins, name):
    problem, cand = problem_and_candidate(twins[name], name)
    dense_problem, _ = problem_and_candidate(twins[name], name, "dense")
    adj = problem.simulate(cand, linearize="stages")
    dense = dense_problem.simulate(cand, linearize="stages")
    kinds, at_least = CASES[name][4], CASES[name][5]
    assert len(adj.events) >= at_least and kinds <= {e.kind for e in adj.info["events"]}, adj.info["events"]
    assert adj.events == dense.events
    assert adj.info["gradient_storage"] == "adjoint" and dense.info["gradient_storage"] == "dense"
    ga, gd = discrete_gradient(problem, adj), discrete_gradient(dense_problem, dense)
    assert ga.storage == "adjoint" and gd.storage == "dense"
    err = relative(ga, gd)
    print(f"\n{name}: {len(adj.events)} events, adjoint vs dense max relative difference {err:.2e}")
    assert err <= 1e-10, err
    st = adj.stages.adjoint
    assert st.calls > 0 and st.restores > 0
    # one snapshot before the first event and one after each (none after a terminating one)
    assert len(st.snapshots.states) == len(adj.events) + (0 if adj.termination else 1)


@pytest.mark.parametrize("name,inputs,formula", [
    ("BouncingBall", {"F": lambda t: 2 * np.sin(0.9 * t + 1)}, "always[2.5,3] (h <= 0.5)"),
    # a discrete-variability set point r that steps at 1.5 s: an input event (set in event mode)
    ("DiscreteController", {"d": lambda t: 0.3 * np.sin(t), "r": lambda t: 1 + 0.5 * (t > 1.5)},
     "always[2.5,3] (x <= 0.5)")])
def test_the_adjoint_storage_across_events_with_substeps_and_input_events(twins, name, inputs, formula):
    times = np.round(np.arange(301) * 0.01, 10)
    u = {k: f(times) for k, f in inputs.items()}
    req = Requirement.parse(formula).formula
    with FmuSystem(twins[name]) as s:
        for substeps in (1, 3):
            runs = [s.simulate(u, times, record_stages=True, gradient_storage=g, substeps=substeps)
                    for g in ("dense", "adjoint")]
            assert runs[1].info["gradient_storage"] == "adjoint" and len(runs[1].events) >= 5
            if name == "DiscreteController":
                assert "input" in {e.kind for e in runs[1].info["events"]}
            gd, ga = (gradient(tr, robustness(req, tr), mode="discrete", initial_states=s.state_names)
                      for tr in runs)
            assert relative(ga, gd) <= 1e-10, (substeps, relative(ga, gd))


@pytest.mark.parametrize("name", DIFFERENTIABLE)
def test_the_adjoint_storage_across_events_agrees_with_central_differences(twins, name):
    problem, cand = problem_and_candidate(twins[name], name)
    assert problem.simulate(cand, linearize="stages").info["gradient_storage"] == "adjoint"
    r = check_gradient(problem, cand, mode="discrete", cost="distance", samples=12)
    a, f = r.adjoint[-1], r.finite_differences[-1]      # the searched start value (last)
    print(f"\n{name}: cosine {r.cosine:.10f}, largest relative error {r.max_relative_error:.2e}, "
          f"start value {a:.9g} vs {f:.9g}")
    assert r.cosine >= 0.999, (name, r.cosine, r.max_relative_error)
    assert abs(a - f) <= 1e-4 * max(abs(f), 1e-3 * np.max(np.abs(r.finite_differences))), (name, a, f)
    assert r.max_relative_error < 1e-3, (name, r.max_relative_error)


def test_a_run_with_events_keeps_stage_points_and_snapshots_not_jacobians(twins):
    problem, cand = problem_and_candidate(twins["BouncingBall"], "BouncingBall")
    tr = problem.simulate(cand, linearize="stages")
    s = problem.system
    nx, nu, ny = len(s.state_names), len(s.input_names), len(s.output_names)
    st = tr.stages
    n = len(tr.times)
    # a stage's time, states, inputs and its snapshot's index: 2 + nx + nu numbers, not (nx + ny) x (nx + nu)
    assert st.storage == "adjoint" and st.jac.shape == (n - 1, 1, 4, 2 + nx + nu)
    assert st.jac.size < 4 * (n - 1) * (nx + ny) * (nx + nu) / 2   # the dense stage Jacobians' size
    assert not tr.info["jacobians"]
    steps = [p for pieces in st.event_pieces.values() for p in pieces if hasattr(p, "K")]
    assert st.event_pieces and steps and all(p.J.shape == (4, 2 + nx + nu) for p in steps)
    snaps = st.adjoint.snapshots
    assert len(snaps.states) == len(tr.events) + 1 < 4 * (n - 1)
    # each stage records the snapshot in force: 0 before the first bounce, the last one at the end
    index = st.jac[..., -1]
    assert index[0, 0, 0] == 0 and index[-1, 0, -1] == len(tr.events)
    assert np.all(np.diff(index.ravel()) >= 0)
    # two backward passes: the same gradient (nothing kept between them)
    g1, g2 = discrete_gradient(problem, tr), discrete_gradient(problem, tr)
    assert np.array_equal(g1.dw, g2.dw) and np.array_equal(g1.dx0, g2.dx0)


def test_traces_with_events_of_one_instance_keep_their_own_discrete_states(twins):
    """Two traces of one FMU with other bounces, and one without events (no snapshot: re-initialized),
    their gradients taken in turns with plain runs in between: each restores its own snapshots on the
    shared instance, and each gives its dense gradient."""
    problem, cand = problem_and_candidate(twins["BouncingBall"], "BouncingBall")
    dense_problem, _ = problem_and_candidate(twins["BouncingBall"], "BouncingBall", "dense")
    other = Candidate(np.array([1.4]), cand.w * 0.5)
    a, b = problem.simulate(cand, linearize="stages"), problem.simulate(other, linearize="stages")
    assert a.events != b.events and a.stages.adjoint.snapshots.states and b.stages.adjoint.snapshots.states
    s, short = problem.system, problem.times[:31]     # 0.3 s: before the first bounce
    quiet = s.simulate({"F": cand.w[0, :31]}, short, {"h": 1.2}, record_stages=True, gradient_storage="adjoint")
    assert not quiet.events and not quiet.stages.adjoint.snapshots.states
    quiet_dense = s.simulate({"F": cand.w[0, :31]}, short, {"h": 1.2}, record_stages=True, gradient_storage="dense")
    formula = Requirement.parse("always[0.2,0.3] (h <= 2)").formula

    def quiet_gradient(tr):
        return gradient(tr, robustness(formula, tr), mode="discrete", cost="distance", initial_states=("h",))

    ref_a = discrete_gradient(dense_problem, dense_problem.simulate(cand, linearize="stages"))
    ref_b = discrete_gradient(dense_problem, dense_problem.simulate(other, linearize="stages"))
    ref_q = quiet_gradient(quiet_dense)
    for _ in range(2):
        assert relative(discrete_gradient(problem, b), ref_b) <= 1e-10
        assert relative(quiet_gradient(quiet), ref_q) <= 1e-10
        problem.simulate(cand)                                  # a plain run in between
        assert relative(discrete_gradient(problem, a), ref_a) <= 1e-10


def test_the_snapshots_are_freed_with_the_trace(twins):
    problem, cand = problem_and_candidate(twins["Thermostat"], "Thermostat")
    tr = problem.simulate(cand, linearize="stages")
    snaps = tr.stages.adjoint.snapshots
    taken, finalizer = len(snaps.states), snaps.finalizer
    assert taken == len(tr.events) + 1 and finalizer.alive
    del tr, snaps
    gc.collect()
    assert not finalizer.alive
    problem.simulate(cand, linearize="stages")    # the instance goes on (nothing freed twice)


@pytest.mark.filterwarnings("ignore:.*re-simulating up to each event:RuntimeWarning")
def test_without_fmu_state_the_stage_jacobians_are_kept_and_the_reason_said(twins):
    """BouncingBallNoState (event indicators, no FMU state): refused up front, so ``auto`` keeps stage
    Jacobians and the gradient is still the simulation's; SteamCondenserNoState (a time event, no
    indicators): the run falls back after the event, with the reason in ``adjoint_failure``."""
    blind, cand = problem_and_candidate(twins["BouncingBallNoState"], "BouncingBall", "auto")
    s = blind.system
    assert s.capabilities.adjoint_derivatives and not s.capabilities.fmu_state
    why = adjoint_storage.unavailable(s)
    assert "2 event indicator(s)" in why and "cannot get and set its FMU state" in why
    tr = blind.simulate(cand, linearize="stages")
    assert tr.events and tr.info["gradient_storage"] == "dense" and tr.stages.adjoint is None
    with pytest.raises(FmuError, match="gradient storage 'adjoint' is not possible: the FMU has 2 event"):
        s.simulate({"F": cand.w[0]}, blind.times, record_stages=True, gradient_storage="adjoint")
    r = check_gradient(blind, cand, mode="discrete", cost="distance", samples=12)
    assert r.cosine >= 0.999, r.cosine

    sighted, cand = problem_and_candidate(twins["SteamCondenser"], "SteamCondenser")
    blind, _ = problem_and_candidate(twins["SteamCondenserNoState"], "SteamCondenser", "auto")
    tr = blind.simulate(cand, linearize="stages")
    assert tr.events and tr.info["gradient_storage"] == "dense"
    assert "cannot get and set its FMU state" in blind.system.adjoint_failure
    assert adjoint_storage.unavailable(blind.system) == blind.system.adjoint_failure
    ref = sighted.simulate(cand, linearize="stages")
    assert ref.info["gradient_storage"] == "adjoint"
    assert relative(discrete_gradient(blind, tr), discrete_gradient(sighted, ref)) <= 1e-10
    explicit, _ = problem_and_candidate(twins["SteamCondenserNoState"], "SteamCondenser")
    with pytest.raises(FmuError, match="not possible: a run with events on an FMU that cannot get and set"):
        explicit.simulate(cand, linearize="stages")


def test_gradcheck_names_the_adjoint_storage_on_an_fmu_with_events(twins, tmp_path):
    """``fmu-falsify gradcheck`` on the shipped bouncing-ball spec pointed at the FMI 3.0 twin: the
    bounces are state events, and the check runs on the adjoint derivatives' stage points."""
    spec = tmp_path / "bb3.toml"
    text = (ROOT / "specs" / "bouncing_ball.toml").read_text(encoding="utf-8")
    spec.write_text(text.replace('fmu = "../fmus/build/BouncingBall.fmu"', f'fmu = "{twins["BouncingBall"]}"'),
                    encoding="utf-8")
    proc = cli("gradcheck", spec, "--json")
    assert proc.returncode == 0, proc.stderr
    check = json.loads(proc.stdout)["checks"][0]
    assert check["ok"] and check["options"]["linearization"] == {"jacobians": "adjoint", "storage": "adjoint"}
    assert check["cosine"] >= 0.999
    text = cli("gradcheck", spec)
    assert "Jacobians adjoint (storage adjoint)" in text.stdout
