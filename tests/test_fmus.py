"""Tests of our own C test FMUs (fmus/): build, FMI 2.0 conformance, oracle values, exact
directional derivatives, FMU state, co-simulation, and a linear reference."""

from __future__ import annotations

import ctypes
import importlib.util
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import extract, read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import (  # noqa: E402
    FMU2Model,
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2LastSuccessfulTime,
)
from fmpy.validation import validate_fmu  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FMUS = ROOT / "fmus"
OURS = ["SteamCondenser", "LinearTest", "FnnNonlinear", "SampledTest"]
VARIANTS = {
    "SteamCondenserNoDD": ("directional", False),
    "SteamCondenserNoState": ("fmustate", False),
    "SteamCondenserCS": ("me", False),
    "LinearTestNoDD": ("directional", False),
    "LinearTestNoState": ("fmustate", False),
    "LinearTestCS": ("me", False),
}


def _load_build_module():
    spec = importlib.util.spec_from_file_location("fmus_build", FMUS / "build.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("fmus_build", mod)  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return sys.modules["fmus_build"]


@pytest.fixture(scope="session")
def built(tmp_path_factory) -> dict[str, Path]:
    """All FMUs of fmus/, built once into a temporary folder."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")
    out = tmp_path_factory.mktemp("fmus")
    paths = _load_build_module().build_all(out, OURS)
    return {p.stem: p for p in paths}


# ------------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------------


class Logged:
    """fmi2 callbacks that record the log messages."""

    def __init__(self):
        from fmpy import calloc, free

        self.messages: list[tuple[int, str]] = []

        def logger(env, name, status, category, message):
            self.messages.append((status, message.decode()))

        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)


class Instance:
    """An fmpy FMU2Model / FMU2Slave, initialised, with value references by name."""

    def __init__(self, fmu: Path, kind: str = "ME", name: str = "inst", start: dict | None = None):
        self.md = read_model_description(str(fmu))
        self.dir = extract(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log = Logged()
        cls = FMU2Model if kind == "ME" else FMU2Slave
        ident = (self.md.modelExchange or self.md.coSimulation).modelIdentifier
        self.fmu = cls(guid=self.md.guid, unzipDirectory=self.dir, modelIdentifier=ident, instanceName=name)
        self.fmu.instantiate(callbacks=self.log.callbacks)
        self.kind = kind
        self.states = [d.variable.derivative for d in self.md.derivatives]
        self.ders = [d.variable for d in self.md.derivatives]
        self.inputs = [v for v in self.md.modelVariables if v.causality == "input"]
        self.outputs = [o.variable for o in self.md.outputs]
        self.nx = len(self.states)
        self.init(start or {})

    def init(self, start: dict):
        f = self.fmu
        f.setupExperiment(startTime=0.0)
        for k, v in start.items():
            f.setReal([self.vr[k]], [v])
        f.enterInitializationMode()
        f.exitInitializationMode()
        if self.kind == "ME":
            self.event_info = f.newDiscreteStates()
            f.enterContinuousTimeMode()

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def set_point(self, t, x, u):
        self.fmu.setTime(t)
        self.fmu.setContinuousStates((ctypes.c_double * self.nx)(*x), self.nx)
        if self.inputs:
            self.fmu.setReal([v.valueReference for v in self.inputs], list(u))

    def derivatives(self):
        dx = (ctypes.c_double * self.nx)()
        self.fmu.getDerivatives(dx, self.nx)
        return np.array(dx)

    def output_values(self):
        return np.array(self.fmu.getReal([v.valueReference for v in self.outputs]))

    def free(self):
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


def sc_robustness(result) -> float:
    """min over t in [30, 35] of min(p - 87, 87.5 - p)"""
    m = result["time"] >= 30.0 - 1e-9
    p = result["p"][m]
    return float(np.min(np.minimum(p - 87.0, 87.5 - p)))


def square_wave(period=4.3, phase=3.85, lo=3.99, hi=4.01, stop=35.0):
    """Fs(t) = hi if (t + phase) mod period < period/2 else lo, as an fmpy input signal
    (repeated time stamps at the switching instants)."""

    def level(t):
        return hi if ((t + phase) % period) < period / 2 else lo

    switches = []
    k0 = -int(phase // (period / 2)) - 1
    for k in range(k0, int(stop / (period / 2)) + 3):
        t = k * period / 2 - phase
        if 0.0 < t < stop:
            switches.append(t)
    rows = [(0.0, level(0.0))]
    for t in sorted(switches):
        rows.append((t, level(t - 1e-9)))
        rows.append((t, level(t + 1e-9)))
    rows.append((stop, level(stop)))
    return np.array(rows, dtype=[("time", float), ("Fs", float)])


# ------------------------------------------------------------------------------------------------
# build and conformance
# ------------------------------------------------------------------------------------------------


def test_build_produces_models_and_variants(built):
    assert set(OURS) | set(VARIANTS) <= set(built)


def test_build_is_deterministic(built, tmp_path):
    again = _load_build_module().build_all(tmp_path, ["LinearTestCS"])
    assert again[0].read_bytes() == built["LinearTestCS"].read_bytes()


@pytest.mark.parametrize("name", OURS + list(VARIANTS))
def test_validate_fmu(built, name):
    assert validate_fmu(str(built[name])) == []


def _fmi2_function_names() -> list[str]:
    header = (FMUS / "runtime" / "fmi2Functions.h").read_text()
    names = re.findall(r"FMI2_Export\s+fmi2\w+TYPE\s+(fmi2\w+)\s*;", header)
    assert len(names) == 44  # every function of FMI 2.0 (ME and CS)
    return names


@pytest.mark.parametrize("name", OURS + list(VARIANTS))
def test_all_fmi2_symbols_exported(built, name, tmp_path):
    md = read_model_description(str(built[name]))
    ident = (md.modelExchange or md.coSimulation).modelIdentifier
    d = extract(str(built[name]), unzipdir=str(tmp_path))
    so = Path(d) / "binaries" / "linux64" / f"{ident}.so"
    lib = ctypes.CDLL(str(so))
    missing = [f for f in _fmi2_function_names() if not hasattr(lib, f)]
    assert missing == []
    if shutil.which("nm"):
        out = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True).stdout
        exported = {line.split()[-1] for line in out.splitlines() if line.strip()}
        assert set(_fmi2_function_names()) <= exported
        # only the FMI API is exported, the model's and runtime's internals are hidden
        assert not [s for s in exported if s.startswith(("model_", "meta_", "fmu_"))]


@pytest.mark.parametrize("name,flag_value", VARIANTS.items())
def test_variant_flags(built, name, flag_value):
    flag, value = flag_value
    md = read_model_description(str(built[name]))
    kinds = [k for k in (md.modelExchange, md.coSimulation) if k is not None]
    if flag == "me":
        assert md.modelExchange is None and md.coSimulation is not None
    for k in kinds:
        if flag == "directional":
            assert k.providesDirectionalDerivative is value
        if flag == "fmustate":
            assert k.canGetAndSetFMUstate is value and k.canSerializeFMUstate is value


def test_model_structure_conventions(built):
    md = read_model_description(str(built["SteamCondenser"]))
    byname = {v.name: v for v in md.modelVariables}
    # states are variables named as in model.json, derivatives der(<state>)
    assert [d.variable.name for d in md.derivatives] == [
        f"der({n})" for n in ["P", "T", "F", "Pm", "d1", "d2", "d3", "d4", "d5", "d6"]
    ]
    assert float(byname["P"].nominal) == 90.0 and byname["der(P)"].derivative is byname["P"]
    # outputs p, T, F, Q; T and F are the states themselves
    assert sorted(o.variable.name for o in md.outputs) == ["F", "Q", "T", "p"]
    assert byname["T"].causality == "output" and byname["T"].initial == "exact"
    deps = {o.variable.name: sorted(v.name for v in o.dependencies) for o in md.outputs}
    assert deps == {"p": ["Pm"], "T": ["T"], "F": ["F"], "Q": ["F", "P", "T"]}
    assert byname["Fs"].causality == "input" and (byname["Fs"].min, byname["Fs"].max) == ("3.99", "4.01")


def test_no_dd_and_no_state_variants_return_error(built):
    inst = Instance(built["SteamCondenserNoDD"])
    with pytest.raises(FMICallException) as e:
        inst.fmu.getDirectionalDerivative([inst.vr["der(P)"]], [inst.vr["P"]], [1.0])
    assert e.value.status == 3
    assert any("providesDirectionalDerivative=false" in m for _, m in inst.log.messages)
    inst.free()
    inst = Instance(built["SteamCondenserNoState"])
    with pytest.raises(FMICallException) as e:
        inst.fmu.getFMUstate()
    assert e.value.status == 3
    inst.free()
    with pytest.raises(Exception, match="instantiate"):
        md = read_model_description(str(built["SteamCondenserCS"]))
        FMU2Model(guid=md.guid, unzipDirectory=extract(str(built["SteamCondenserCS"])),
                  modelIdentifier="SteamCondenserCS").instantiate()


def test_bad_value_reference_is_an_error_with_a_message(built):
    inst = Instance(built["LinearTest"])
    with pytest.raises(FMICallException) as e:
        inst.fmu.getReal([9999])
    assert e.value.status == 3
    assert any(s == 3 and "unknown value reference 9999" in m for s, m in inst.log.messages)
    # the instance is in the error state now; fmi2Reset brings it back
    inst.fmu.reset()
    inst.init({})
    assert inst.get("x1") == [1.0]
    with pytest.raises(FMICallException):
        inst.fmu.setReal([inst.vr["der(x1)"]], [1.0])  # computed variables cannot be set
    inst.free()


def test_non_finite_derivative_is_discarded(built):
    inst = Instance(built["SteamCondenser"])
    x = [90, 99.0, 107.9, 90, 0, 0, 0, 0, 0, 0]  # T above the condensation temperature: log(<0)
    inst.set_point(1.0, x, [4.0])
    with pytest.raises(FMICallException) as e:
        inst.derivatives()
    assert e.value.status == 2
    inst.free()


# ------------------------------------------------------------------------------------------------
# SteamCondenser oracle
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("fs,expected", [(4.00, 0.20633), (3.99, 0.24131), (4.01, 0.17133)])
def test_steam_condenser_oracle_constant_input(built, fs, expected):
    r = simulate_fmu(str(built["SteamCondenser"]), fmi_type="ModelExchange", solver="CVode",
                     relative_tolerance=1e-8, stop_time=35.0, output_interval=0.01,
                     start_values={"Fs": fs}, output=["p"])
    assert abs(sc_robustness(r) - expected) < 5e-4


def test_steam_condenser_square_wave_falsifies(built):
    r = simulate_fmu(str(built["SteamCondenser"]), fmi_type="ModelExchange", solver="CVode",
                     relative_tolerance=1e-8, stop_time=35.0, output_interval=0.01,
                     input=square_wave(), output=["p"])
    rob = sc_robustness(r)
    assert -0.01 < rob < -0.002  # about -0.0027 at this (best) phase


def test_steam_condenser_time_event_at_2(built):
    inst = Instance(built["SteamCondenser"])
    *_, defined, t_next = inst.event_info
    assert defined and t_next == 2.0
    assert inst.get("Pref") == [90.0]
    inst.fmu.setTime(2.0)
    assert inst.get("Pref") == [90.0]  # left limit until the event is handled
    inst.fmu.enterEventMode()
    *_, defined, _ = inst.fmu.newDiscreteStates()
    assert inst.get("Pref") == [87.0] and not defined
    inst.free()


# ------------------------------------------------------------------------------------------------
# exact directional derivatives
# ------------------------------------------------------------------------------------------------


def _random_point(name, rng):
    """(t, x, u) inside the region where the model is smooth."""
    if name == "SteamCondenser":
        x = [rng.uniform(85, 95), rng.uniform(70, 84), rng.uniform(80, 130), rng.uniform(85, 95),
             *rng.uniform(-0.5, 0.5, 6)]
        return rng.uniform(0, 35), x, [rng.uniform(3.99, 4.01)]
    if name == "FnnNonlinear":
        return rng.uniform(0, 30), [rng.uniform(-1, 1), rng.uniform(-1, 6)], [rng.uniform(-0.1, 0.1)]
    return rng.uniform(0, 10), rng.uniform(-2, 2, 3), rng.uniform(-1, 1, 2)


def _jacobians(inst):
    """AD Jacobian d[der, outputs]/d[states, inputs] column by column."""
    unknowns = [v.valueReference for v in inst.ders + inst.outputs]
    knowns = [v.valueReference for v in inst.states + inst.inputs]
    cols = [inst.fmu.getDirectionalDerivative(unknowns, [k], [1.0]) for k in knowns]
    return np.array(cols).T


def _evaluate(inst, t, x, u):
    inst.set_point(t, x, u)
    return np.concatenate([inst.derivatives(), inst.output_values()])


@pytest.mark.parametrize("name", ["SteamCondenser", "LinearTest", "FnnNonlinear"])
def test_directional_derivatives_match_finite_differences(built, name):
    inst = Instance(built[name])
    rng = np.random.default_rng(12345)
    n_points = 25
    for _ in range(n_points):
        t, x, u = _random_point(name, rng)
        x, u = np.asarray(x, float), np.asarray(u, float)
        inst.set_point(t, x, u)
        J = _jacobians(inst)
        z = np.concatenate([x, u])
        fd = np.empty_like(J)
        for j in range(len(z)):
            h = 1e-6 * max(1.0, abs(z[j]))
            zp, zm = z.copy(), z.copy()
            zp[j] += h
            zm[j] -= h
            fp = _evaluate(inst, t, zp[: inst.nx], zp[inst.nx:])
            fm = _evaluate(inst, t, zm[: inst.nx], zm[inst.nx:])
            fd[:, j] = (fp - fm) / (2 * h)
        scale = 1e-8 * (1.0 + np.abs(fd).max(axis=1, keepdims=True))
        assert np.all(np.abs(J - fd) <= 1e-6 * np.abs(fd) + scale), (name, t, x, u, J - fd)
        # declared dependencies (ModelStructure) cover every nonzero entry
        knowns = inst.states + inst.inputs
        unknowns = [d.variable for d in inst.md.derivatives] + [o.variable for o in inst.md.outputs]
        deps = {d.variable.name: {v.name for v in d.dependencies}
                for d in inst.md.derivatives + inst.md.outputs}
        for i, unk in enumerate(unknowns):
            for j, kn in enumerate(knowns):
                if kn.name not in deps[unk.name]:
                    assert J[i, j] == 0.0, (name, unk.name, kn.name)
    inst.free()


def test_linear_jacobian_is_exactly_abcd(built):
    lin = json.loads((FMUS / "LinearTest" / "model.json").read_text())["data"]["LIN"]
    A, B, C, D = (np.array(lin[k]) for k in "ABCD")
    inst = Instance(built["LinearTest"])
    inst.set_point(0.3, [0.1, 0.2, 0.3], [0.4, 0.5])
    J = _jacobians(inst)
    np.testing.assert_array_equal(J, np.block([[A, B], [C, D]]))
    inst.free()


# ------------------------------------------------------------------------------------------------
# FMU state
# ------------------------------------------------------------------------------------------------


def _run_cs(inst, t0, t1, h=0.01, fs=None):
    out = []
    t = t0
    for k in range(int(round((t1 - t0) / h))):
        if fs is not None:
            inst.fmu.setReal([inst.vr["Fs"]], [fs(t)])
        inst.fmu.doStep(t, h)
        t = t0 + (k + 1) * h
        out.append(inst.get("p", "T", "F", "Q"))
    return np.array(out)


def test_fmu_state_roundtrip_cs(built):
    inst = Instance(built["SteamCondenser"], kind="CS")

    def fs(t):
        return 4.01 if t % 1.0 < 0.5 else 3.99

    _run_cs(inst, 0.0, 1.5, fs=fs)
    state = inst.fmu.getFMUstate()
    first = _run_cs(inst, 1.5, 3.0, fs=fs)  # crosses the time event at t = 2
    inst.fmu.setFMUstate(state)
    again = _run_cs(inst, 1.5, 3.0, fs=fs)
    np.testing.assert_array_equal(first, again)
    # serialised state, restored into a fresh instance
    blob = inst.fmu.serializeFMUstate(state)
    other = Instance(built["SteamCondenser"], kind="CS", name="other")
    restored = other.fmu.deSerializeFMUstate(blob)
    other.fmu.setFMUstate(restored)
    np.testing.assert_array_equal(_run_cs(other, 1.5, 3.0, fs=fs), first)
    other.fmu.freeFMUstate(restored)
    inst.fmu.freeFMUstate(state)
    # a state of another FMU is rejected
    lin = Instance(built["LinearTest"], kind="CS", name="lin")
    with pytest.raises(FMICallException):
        lin.fmu.deSerializeFMUstate(blob)
    for i in (inst, other, lin):
        i.free()


def test_fmu_state_roundtrip_me(built):
    inst = Instance(built["FnnNonlinear"])
    inst.set_point(1.0, [0.3, 2.0], [0.05])
    dx0 = inst.derivatives()
    state = inst.fmu.getFMUstate()
    inst.set_point(5.0, [-0.7, 4.0], [-0.1])
    assert not np.allclose(inst.derivatives(), dx0)
    inst.fmu.setFMUstate(state)
    x = (ctypes.c_double * 2)()
    inst.fmu.getContinuousStates(x, 2)
    assert list(x) == [0.3, 2.0] and inst.get("w") == [0.05]
    np.testing.assert_array_equal(inst.derivatives(), dx0)
    inst.fmu.freeFMUstate(state)
    inst.free()


# ------------------------------------------------------------------------------------------------
# co-simulation
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name,outputs", [("SteamCondenser", ["p", "T", "F", "Q"]),
                                          ("FnnNonlinear", ["x1", "x2", "u"])])
def test_cs_matches_me(built, name, outputs):
    kw = dict(stop_time=10.0, output_interval=0.01, output=outputs)
    me = simulate_fmu(str(built[name]), fmi_type="ModelExchange", relative_tolerance=1e-10, **kw)
    cs = simulate_fmu(str(built[name]), fmi_type="CoSimulation", **kw)
    grid = cs["time"]
    for y in outputs:
        ref = np.interp(grid, me["time"], me[y])
        assert np.max(np.abs(cs[y] - ref)) <= 1e-6 * (1 + np.max(np.abs(ref))), y


def test_cs_small_and_irregular_steps(built):
    reg = Instance(built["FnnNonlinear"], kind="CS", name="regular")
    for k in range(100):
        reg.fmu.doStep(k * 0.01, 0.01)
    odd = Instance(built["FnnNonlinear"], kind="CS", name="odd")
    x_before = odd.get("x1", "x2")
    odd.fmu.doStep(0.0, 0.0004)  # smaller than the internal RK4 step: must still advance
    assert odd.get("x1", "x2") != x_before
    assert odd.fmu.getRealStatus(fmi2LastSuccessfulTime) == 0.0004
    t = 0.0004
    for h in [0.0123, 0.2, 0.0017, 0.33333, 0.1] + [0.05] * 7:
        odd.fmu.doStep(t, h)
        t += h
    odd.fmu.doStep(t, 1.0 - t)
    np.testing.assert_allclose(odd.get("x1", "x2"), reg.get("x1", "x2"), rtol=0, atol=1e-10)
    with pytest.raises(FMICallException):
        odd.fmu.doStep(0.5, 0.01)  # not the current time
    reg.free()
    odd.free()


def test_cs_output_derivatives_are_exact(built):
    inst = Instance(built["SteamCondenser"], kind="CS")
    _run_cs(inst, 0.0, 2.5)
    dp, dT = inst.fmu.getRealOutputDerivatives([inst.vr["p"], inst.vr["T"]], [1, 1])
    assert dp == inst.get("der(Pm)")[0] and dT == inst.get("der(T)")[0]
    inst.free()


# ------------------------------------------------------------------------------------------------
# LinearTest against python-control
# ------------------------------------------------------------------------------------------------


def test_linear_matches_control_forced_response(built):
    control = pytest.importorskip("control")
    lin = json.loads((FMUS / "LinearTest" / "model.json").read_text())
    A, B, C, D = (np.array(lin["data"]["LIN"][k]) for k in "ABCD")
    x0 = [s["start"] for s in lin["states"]]
    dt, stop, piece = 0.01, 8.0, 0.5
    # piecewise-constant inputs, switching on the output grid (fmpy handles the switches as
    # input events, so both ME and CS are exact zero-order-hold responses)
    levels = np.random.default_rng(7).uniform(-1, 1, (2, int(stop / piece) + 1))
    T = np.arange(0, round(stop / dt) + 1) * dt
    U = levels[:, np.minimum((T / piece + 1e-9).astype(int), levels.shape[1] - 1)]
    rows = []
    for k in range(levels.shape[1]):
        t0, t1 = k * piece, min((k + 1) * piece, stop)
        rows += [(t0, *levels[:, k]), (t1, *levels[:, k])]
    signal = np.array(rows, dtype=[("time", float), ("u1", float), ("u2", float)])
    switches = np.arange(1, levels.shape[1]) * piece

    sys_ct = control.ss(A, B, C, D)
    ref = control.forced_response(control.c2d(sys_ct, dt, "zoh"), T, U, x0).outputs
    # continuous-time response on a 100x finer grid (steps smeared over 1e-4 s only)
    Tf = np.arange(0, round(stop / dt * 100) + 1) * (dt / 100)
    Uf = levels[:, np.minimum((Tf / piece + 1e-9).astype(int), levels.shape[1] - 1)]
    ref_ct = control.forced_response(sys_ct, Tf, Uf, x0).outputs[:, ::100]

    for fmi_type in ("ModelExchange", "CoSimulation"):
        r = simulate_fmu(str(built["LinearTest"]), fmi_type=fmi_type, relative_tolerance=1e-10,
                         stop_time=stop, output_interval=dt, input=signal, output=["y1", "y2"])
        t = r["time"]
        keep = np.array([np.min(np.abs(ti - switches)) > 1e-9 for ti in t])  # values at t != switch
        k = np.rint(t[keep] / dt).astype(int)
        assert np.allclose(t[keep], T[k])
        Y = np.vstack([r["y1"], r["y2"]])[:, keep]
        np.testing.assert_allclose(Y, ref[:, k], rtol=0, atol=1e-7, err_msg=fmi_type)
        np.testing.assert_allclose(Y, ref_ct[:, k], rtol=0, atol=2e-4, err_msg=fmi_type)


# ------------------------------------------------------------------------------------------------
# sampled-data model: sample events in ME and CS
# ------------------------------------------------------------------------------------------------

SAMPLED_R = [(0.0, 1.0), (1.0, -0.5), (2.05, 0.7), (3.0, 0.2)]  # r jumps on and off the sample grid


def _sampled_r(t):
    return [v for t0, v in SAMPLED_R if t >= t0 - 1e-12][-1]


def _sampled_reference(stop=4.0):
    """Exact closed loop of SampledTest: returns x(t) as a function, and uh on the sample grid."""
    spec = json.loads((FMUS / "SampledTest" / "model.json").read_text())
    p = {q["name"]: q["value"] for q in spec["parameters"]}
    ts = spec["sample_period"]
    x, integ, xs, uhs = 0.0, 0.0, [], []
    for k in range(int(round(stop / ts)) + 1):
        e = _sampled_r(k * ts) - x
        integ += ts * e
        uh = p["Kp"] * e + p["Ki"] * integ
        xs.append(x)
        uhs.append(uh)
        x = np.exp(-p["a"] * ts) * x + p["b"] / p["a"] * (1 - np.exp(-p["a"] * ts)) * uh

    def x_of(t):
        k = np.minimum(np.floor(np.asarray(t) / ts + 1e-9).astype(int), len(xs) - 1)
        dt = np.asarray(t) - k * ts
        decay = np.exp(-p["a"] * dt)
        return decay * np.array(xs)[k] + p["b"] / p["a"] * (1 - decay) * np.array(uhs)[k]

    return x_of, np.array(uhs), ts


def test_sampled_model_time_events_me(built):
    inst = Instance(built["SampledTest"])
    *_, defined, t_next = inst.event_info
    assert defined and t_next == pytest.approx(0.1, abs=1e-15)
    for k in range(1, 6):
        inst.fmu.setTime(t_next)
        inst.fmu.enterEventMode()
        *_, defined, t_next = inst.fmu.newDiscreteStates()
        inst.fmu.enterContinuousTimeMode()
        assert defined and t_next == pytest.approx((k + 1) * 0.1, abs=1e-14)
    inst.free()


@pytest.mark.parametrize("fmi_type,interval", [("ModelExchange", 0.01), ("CoSimulation", 0.1),
                                               ("CoSimulation", 0.03), ("CoSimulation", 0.07)])
def test_sampled_model_matches_exact_zoh_loop(built, fmi_type, interval):
    x_of, uhs, ts = _sampled_reference()
    rows = []
    for (t0, v), (t1, _) in zip(SAMPLED_R, SAMPLED_R[1:] + [(4.0, None)], strict=True):
        rows += [(t0, v), (t1, v)]
    signal = np.array(rows, dtype=[("time", float), ("r", float)])
    r = simulate_fmu(str(built["SampledTest"]), fmi_type=fmi_type, relative_tolerance=1e-10,
                     stop_time=4.0, output_interval=interval, input=signal, output=["x", "uh"])
    # the plant state: exact everywhere (the controller saw r at each sample, right limit)
    tol = 1e-7 if fmi_type == "ModelExchange" else 1e-10  # CVode at rtol 1e-10 / RK4 at 1 ms
    np.testing.assert_allclose(r["x"], x_of(r["time"]), rtol=0, atol=tol)
    # the held output: compare away from the sample instants (where ME records both limits and
    # CS records the value before the input set at that communication point)
    k = np.floor(r["time"] / ts + 1e-9).astype(int)
    away = np.abs(r["time"] - np.rint(r["time"] / ts) * ts) > 1e-9
    np.testing.assert_allclose(r["uh"][away], uhs[k[away]], rtol=0, atol=tol)


def test_sampled_cs_input_at_a_sample_instant_counts_for_that_sample(built):
    x_of, uhs, ts = _sampled_reference()
    inst = Instance(built["SampledTest"], kind="CS")
    for k in range(10):
        inst.fmu.doStep(k * ts, ts)  # r = 1 up to t = 1.0, where the sample falls
    before = inst.get("uh")[0]
    inst.fmu.setReal([inst.vr["r"]], [-0.5])  # the jump of r at t = 1.0
    after = inst.get("uh")[0]
    assert after != before and after == pytest.approx(uhs[10], abs=1e-10)
    inst.fmu.setReal([inst.vr["r"]], [-0.5])  # same value again: nothing changes
    assert inst.get("uh")[0] == after
    inst.fmu.doStep(1.0, 0.05)
    inst.fmu.setReal([inst.vr["r"]], [0.3])  # between samples: only read at t = 1.1
    assert inst.get("uh")[0] == after
    inst.free()


def test_variant_overrides_and_settable_discrete_states(tmp_path):
    """A variant may override parameter values and opt into settable discrete states."""
    build = _load_build_module()
    folder = tmp_path / "SampledVariant"
    folder.mkdir()
    spec = json.loads((FMUS / "SampledTest" / "model.json").read_text())
    spec["name"] = "SampledVariant"
    spec["variants"] = {"SampledVariantKp2": {"parameters": {"Kp": 2.0}, "settable_discrete_states": True}}
    (folder / "model.json").write_text(json.dumps(spec))
    shutil.copy(FMUS / "SampledTest" / "model.c", folder / "model.c")
    base = build.build_one(folder, None, tmp_path / "out")
    fmu = build.build_one(folder, "SampledVariantKp2", tmp_path / "out")
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    assert float(next(v for v in md.modelVariables if v.name == "Kp").start) == 2.0
    assert md.guid != read_model_description(str(base)).guid
    with pytest.raises(build.BuildError, match="unknown parameter"):
        build.apply_variant(spec, {"parameters": {"nope": 1}}, "x")

    inst = Instance(fmu)
    inst.fmu.enterEventMode()
    inst.fmu.setReal([inst.vr["u_held"]], [0.25])  # allowed in event mode (gray-box extension)
    assert inst.get("uh") == [0.25]
    inst.fmu.enterContinuousTimeMode()
    with pytest.raises(FMICallException):
        inst.fmu.setReal([inst.vr["u_held"]], [0.5])  # not in continuous-time mode
    inst.free()
    plain = Instance(base)
    plain.fmu.enterEventMode()
    with pytest.raises(FMICallException):
        plain.fmu.setReal([plain.vr["u_held"]], [0.25])  # not without the flag
    plain.free()
