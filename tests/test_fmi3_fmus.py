"""The FMI 3.0 twins of our test FMUs (fmus/build.py --fmi 3: fmus/build/fmi3/<Name>.fmu), through real
fmpy: they validate, simulate (ME and CS) like their FMI 2.0 twins, expose events, termination, FMU
states and Int32/Boolean/Enumeration values through the fmi3 API, and fmi3GetAdjointDerivative (a
reverse-mode tape in the runtime) is the transpose of fmi3GetDirectionalDerivative, which is the
central finite difference of the derivatives and outputs.  Dense1000: the adjoint costs about one
model evaluation, not n of them.
"""

from __future__ import annotations

import ctypes
import importlib.util
import shutil
import sys
import time
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy import extract, read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi3 import FMU3Model, FMU3Slave, fmi3Float64  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

# model folders built here (each with its variants), FMI 2 and FMI 3: every feature of the runtime
# (events of every kind, termination, all variable types, exporter quirks) and the derivative models
FOLDERS = ["LinearTest", "BouncingBall", "Thermostat", "Quantizer", "DiscreteController", "Terminator",
           "StepEvents", "SampledTest", "VanDerPol", "FnnNonlinear", "Maglev", "SteamCondenser",
           "MassSpringDamper", "MultiInputOM", "Add", "Ramp", "HeatRod10", "Dense1000"]
# derivative checks: models whose derivatives and outputs are smooth at the checked points
SMOOTH = ["LinearTest", "VanDerPol", "FnnNonlinear", "Maglev", "SteamCondenser", "MassSpringDamper",
          "HeatRod10", "Dense1000"]


def _load_build():
    spec = importlib.util.spec_from_file_location("fmus_build_fmi3", ROOT / "fmus" / "build.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["fmus_build_fmi3"] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> dict[str, tuple[Path, Path]]:
    """name -> (FMI 2 .fmu, FMI 3 .fmu), built from source with real gcc."""
    out = tmp_path_factory.mktemp("fmi3_fmus")
    paths = _load_build().build_all(out, FOLDERS, versions=("2", "3"))
    half = len(paths) // 2
    fmi2, fmi3 = paths[:half], paths[half:]
    assert [p.name for p in fmi2] == [p.name for p in fmi3]
    assert all(p.parent.name == "fmi3" for p in fmi3)
    return {p2.stem: (p2, p3) for p2, p3 in zip(fmi2, fmi3, strict=True)}


def _names() -> list[str]:
    targets = _load_build().all_targets()
    return [n for n, (folder, _) in targets.items() if folder.name in FOLDERS]


ALL = _names()


# ---- raw fmi3 instances ---------------------------------------------------------------------


class Inst:
    """An initialised FMI 3 instance (ME: in continuous-time mode; CS: in step mode)."""

    def __init__(self, path: Path, kind: str = "ME", tmp: Path | None = None, start: dict | None = None,
                 unzipped: Path | None = None):
        self.md = read_model_description(path)
        if unzipped is not None:  # another instance's directory: the same loaded library
            self.dir = str(unzipped)
        else:
            self.dir = extract(path, unzipdir=tmp) if tmp else extract(path)
        self.own_dir = tmp is None and unzipped is None
        ident = (self.md.modelExchange if kind == "ME" else self.md.coSimulation).modelIdentifier
        cls = FMU3Model if kind == "ME" else FMU3Slave
        self.fmu = cls(guid=self.md.guid, unzipDirectory=self.dir, modelIdentifier=ident, instanceName="t")
        self.messages: list[str] = []

        def log(env, status, category, message):
            self.messages.append(message.decode())

        self._log = log
        if kind == "ME":
            self.fmu.instantiate(logMessage=log)
        else:
            self.fmu.instantiate(logMessage=log, earlyReturnAllowed=True)
        self.kind = kind
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.var = {v.name: v for v in self.md.modelVariables}
        self.ders = [d.variable.valueReference for d in self.md.derivatives]
        self.states = [d.variable.derivative.valueReference for d in self.md.derivatives]
        self.outputs = [o.variable.valueReference for o in self.md.outputs if o.variable.type == "Float64"]
        self.inputs = [v.valueReference for v in self.md.modelVariables
                       if v.causality == "input" and v.type == "Float64"]
        self.nx = len(self.states)
        self.fmu.enterInitializationMode(startTime=0.0)
        for name, value in (start or {}).items():
            self.fmu.setFloat64([self.vr[name]], [value])
        self.fmu.exitInitializationMode()
        if kind == "ME":
            self.event_iteration()
            self.fmu.enterContinuousTimeMode()

    def event_iteration(self):
        need = True
        while need:
            need, term, _, _, _, _ = self.fmu.updateDiscreteStates()
            if term:
                return True
        return False

    def x(self) -> np.ndarray:
        a = (fmi3Float64 * self.nx)()
        self.fmu.getContinuousStates(a, self.nx)
        return np.array(a[:])

    def set_x(self, x):
        self.fmu.setContinuousStates((fmi3Float64 * self.nx)(*x), self.nx)

    def dx(self) -> np.ndarray:
        a = (fmi3Float64 * self.nx)()
        self.fmu.getContinuousStateDerivatives(a, self.nx)
        return np.array(a[:])

    def close(self):
        try:
            self.fmu.terminate()
        except Exception:  # noqa: BLE001 - a test that broke the instance on purpose: free it anyway
            pass
        self.fmu.freeInstance()
        if self.own_dir:
            shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture
def inst(built, tmp_path):
    made = []

    def make(name, kind="ME", **kw):
        i = Inst(built[name][1], kind, tmp_path / f"{name}-{kind}-{len(made)}", **kw)
        made.append(i)
        return i

    yield make
    for i in made:
        i.close()


# ---- modelDescription and validation ------------------------------------------------------------


@pytest.mark.parametrize("name", ALL)
def test_validates(built, name):
    assert validate_fmu(str(built[name][1])) == []


FMI3_OF = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "Enumeration": "Enumeration",
           "String": "String"}


@pytest.mark.parametrize("name", ALL)
def test_model_description_is_the_fmi2_twins(built, name):
    md2, md3 = (read_model_description(p) for p in built[name])
    assert md3.fmiVersion == "3.0" and md2.fmiVersion == "2.0"
    assert md3.guid != md2.guid
    v3 = {v.valueReference: v for v in md3.modelVariables}
    assert len(v3) == len(md3.modelVariables)  # unique value references
    for v in md2.modelVariables:
        w = v3[v.valueReference]
        assert (w.name, w.type, w.causality, w.variability, w.initial) == (
            v.name, FMI3_OF[v.type], v.causality, v.variability, v.initial)
        assert w.start == v.start or (v.type == "Real" and float(w.start) == float(v.start))
        if v.declaredType is not None:
            assert w.declaredType.name == v.declaredType.name
            assert [(i.name, i.value) for i in w.declaredType.items] == [
                (i.name, i.value) for i in v.declaredType.items]
        if v.derivative is not None:
            assert w.derivative.valueReference == v.derivative.valueReference
    extra = [v for v in md3.modelVariables if v.valueReference >= len(md2.modelVariables)]
    assert [v.causality for v in extra] == ["independent"] + ["local"] * md2.numberOfEventIndicators
    assert len(md3.eventIndicators) == md2.numberOfEventIndicators

    def deps(unknowns):
        return [(u.variable.valueReference, None if u.dependencies is None else
                 sorted(d.valueReference for d in u.dependencies)) for u in unknowns]

    for a, b in ((md2.outputs, md3.outputs), (md2.derivatives, md3.derivatives),
                 (md2.initialUnknowns, md3.initialUnknowns)):
        assert deps(a) == deps(b)
    for iface in ("modelExchange", "coSimulation"):
        assert (getattr(md2, iface) is None) == (getattr(md3, iface) is None)
    x2, x3 = (ET.fromstring(zipfile.ZipFile(p).read("modelDescription.xml")) for p in built[name])
    for i2 in x2:
        if i2.tag in ("ModelExchange", "CoSimulation"):
            a3 = x3.find(i2.tag).attrib
            assert a3["providesDirectionalDerivatives"] == i2.attrib["providesDirectionalDerivative"]
            assert a3["providesAdjointDerivatives"] == i2.attrib["providesDirectionalDerivative"]
            assert a3["canGetAndSetFMUState"] == i2.attrib["canGetAndSetFMUstate"]
            assert a3["needsExecutionTool"] == i2.attrib["needsExecutionTool"]


def test_fmi3_binary_exports_only_fmi3_functions(built, tmp_path):
    so = next(Path(extract(built["LinearTest"][1], unzipdir=tmp_path)).glob("binaries/x86_64-linux/*.so"))
    lib = ctypes.CDLL(str(so))
    assert lib.fmi3GetAdjointDerivative and lib.fmi3DoStep
    with pytest.raises(AttributeError):
        _ = lib.fmi2GetReal
    with pytest.raises(AttributeError):
        _ = lib.fmus_tape_model_derivatives


# ---- simulation parity with the FMI 2 twin ---------------------------------------------------------

SKIP_SIM = {"FaultySegfault", "FaultyHang"}
SIM_OPTIONS = {"Dense1000": dict(stop_time=0.5, output_interval=0.05),
               "SteamCondenser": dict(stop_time=5.0), "Maglev": dict(stop_time=1.0)}


def _sim_cases():
    cases = []
    for name in ALL:
        folder, variant = _load_build().all_targets()[name]
        m = _load_build().load_model(folder, variant)
        for kind, cap in (("ModelExchange", "me"), ("CoSimulation", "cs")):
            if m.caps[cap] and name not in SKIP_SIM:
                cases.append((name, kind))
    return cases


@pytest.mark.parametrize(("name", "kind"), _sim_cases())
def test_simulates_like_its_fmi2_twin(built, name, kind):
    f2, f3 = built[name]
    md = read_model_description(f3)
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    opts = dict(fmi_type=kind, output=outputs, **SIM_OPTIONS.get(name, {}))
    if kind == "ModelExchange" and name == "Dense1000":
        opts["solver"] = "Euler"  # CVode's dense finite-difference Jacobian of 1000 states is slow
        opts["step_size"] = 0.01
    r2 = simulate_fmu(str(f2), **opts)
    r3 = simulate_fmu(str(f3), early_return_allowed=kind == "CoSimulation", **opts)
    assert r3.dtype.names == r2.dtype.names
    assert len(r3) == len(r2)
    for col in r2.dtype.names:
        a, b = r2[col].astype(float), r3[col].astype(float)
        np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-9, err_msg=f"{name} {kind} {col}")


# ---- events, termination, FMU state, variable types through the fmi3 API -------------------------


def test_event_indicators_are_variables_and_time_is_independent(built, inst):
    i = inst("BouncingBall")
    n = len(i.md.eventIndicators)
    assert n > 0
    g = (fmi3Float64 * n)()
    i.fmu.setTime(0.3)
    i.fmu.getEventIndicators(g, n)
    vrs = [e.variable.valueReference for e in i.md.eventIndicators]
    assert i.fmu.getFloat64(vrs) == list(g)
    assert i.fmu.getFloat64([i.vr["time"]]) == [0.3]
    with pytest.raises(FMICallException):
        i.fmu.setFloat64([i.vr["time"]], [1.0])


def test_me_state_event_resets_the_ball(built, inst):
    """Fall to the floor through the fmi3 ME API: the indicator crosses, fmi3UpdateDiscreteStates
    reports valuesOfContinuousStatesChanged, the velocity is reversed (and damped)."""
    i = inst("BouncingBall")
    n = len(i.md.eventIndicators)
    g = (fmi3Float64 * n)()
    t, h = 0.0, 1e-3
    for _ in range(100000):
        x, dx = i.x(), i.dx()
        i.fmu.getEventIndicators(g, n)
        before = list(g)
        t += h
        i.fmu.setTime(t)
        i.set_x(x + h * dx)
        i.fmu.getEventIndicators(g, n)
        if any((a > 0 >= b) or (a < 0 <= b) for a, b in zip(before, g, strict=True)):
            break
    else:
        pytest.fail("no state event")
    v_before = i.x()[1]
    i.fmu.enterEventMode()
    need, term, _, changed, _, _ = i.fmu.updateDiscreteStates()
    assert changed and not term
    assert v_before < 0 < i.x()[1]


def test_cs_termination_is_terminate_simulation(built, inst):
    i = inst("Terminator", "CS")
    t, h, end = 0.0, 0.1, 100.0
    while t < end:
        event, term, early, last = i.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        assert not event
        if term:
            assert early and t <= last < t + h
            break
        t += h
    else:
        pytest.fail("Terminator did not terminate")
    r2 = simulate_fmu(str(built["Terminator"][0]), fmi_type="CoSimulation", output_interval=h, stop_time=end)
    assert last == pytest.approx(r2["time"][-1], abs=1e-12)


def test_me_termination(built, inst):
    r = simulate_fmu(str(built["Terminator"][1]), fmi_type="ModelExchange", stop_time=100.0)
    assert r["time"][-1] < 100.0


@pytest.mark.parametrize("kind", ["ME", "CS"])
def test_fmu_state_round_trip(built, inst, kind):
    i = inst("VanDerPol", kind)
    y = i.outputs

    def advance(t0, t1):
        if kind == "ME":
            t = t0
            while t < t1 - 1e-12:
                t += 0.01
                i.fmu.setTime(t)
                i.set_x(i.x() + 0.01 * i.dx())
        else:
            i.fmu.doStep(currentCommunicationPoint=t0, communicationStepSize=t1 - t0)
        return i.fmu.getFloat64(y)

    advance(0.0, 0.5)
    state = i.fmu.getFMUState()
    blob = i.fmu.serializeFMUState(state)
    first = advance(0.5, 1.0)
    i.fmu.setFMUState(state)
    assert advance(0.5, 1.0) == first
    restored = i.fmu.deserializeFMUState(blob)
    i.fmu.setFMUState(restored)
    assert advance(0.5, 1.0) == first
    i.fmu.freeFMUState(state)
    i.fmu.freeFMUState(restored)


def test_integer_boolean_enumeration_values(built, inst):
    i = inst("DiscreteController", "CS")
    md = i.md
    ints = [v for v in md.modelVariables if v.type == "Int32"]
    bools = [v for v in md.modelVariables if v.type == "Boolean"]
    enums = [v for v in md.modelVariables if v.type == "Enumeration"]
    strings = [v for v in md.modelVariables if v.type == "String"]
    assert ints and bools and enums and strings
    for t in np.arange(0.0, 1.0, 0.1):
        i.fmu.doStep(currentCommunicationPoint=float(t), communicationStepSize=0.1)
    r2 = simulate_fmu(str(built["DiscreteController"][0]), fmi_type="CoSimulation", stop_time=1.0,
                      output_interval=0.1, output=[v.name for v in ints + bools + enums])
    got_i = i.fmu.getInt32([v.valueReference for v in ints])
    got_b = i.fmu.getBoolean([v.valueReference for v in bools])
    got_e = i.fmu.getInt64([v.valueReference for v in enums])
    assert all(isinstance(b, bool) for b in got_b)
    assert [r2[v.name][-1] for v in ints] == got_i
    assert [bool(r2[v.name][-1]) for v in bools] == got_b
    assert [r2[v.name][-1] for v in enums] == got_e
    n_items = len(enums[0].declaredType.items)
    assert all(1 <= e <= n_items for e in got_e)
    # each family reads only its own variables
    with pytest.raises(FMICallException):
        i.fmu.getInt32([enums[0].valueReference])
    with pytest.raises(FMICallException):
        i.fmu.getInt64([ints[0].valueReference])


def test_enumeration_input_range_is_checked_before_conversion(built, tmp_path):
    path = built["DiscreteController"][1]
    md = read_model_description(path)
    enum_inputs = [v for v in md.modelVariables if v.type == "Enumeration" and v.causality in ("input", "parameter")]
    assert enum_inputs
    v = enum_inputs[0]
    for value, ok in ((1, True), (len(v.declaredType.items), True), (0, False), (2**32 + 1, False)):
        i = Inst(path, "CS", tmp_path / f"e{value}")
        try:
            if ok:
                i.fmu.setInt64([v.valueReference], [value])
                assert i.fmu.getInt64([v.valueReference]) == [value]
            else:
                with pytest.raises(FMICallException):
                    i.fmu.setInt64([v.valueReference], [value])
        finally:
            i.fmu.freeInstance()


# ---- derivatives ------------------------------------------------------------------------------------


def _point(i: Inst, rng) -> None:
    """Move an ME instance to a generic point: states perturbed, inputs inside their range."""
    x = i.x()
    i.set_x(x + 0.05 * (np.abs(x) + 1.0) * rng.standard_normal(i.nx))
    for vr in i.inputs:
        v = next(w for w in i.md.modelVariables if w.valueReference == vr)
        lo = float(v.min) if v.min is not None else float(v.start) - 1.0
        hi = float(v.max) if v.max is not None else float(v.start) + 1.0
        i.fmu.setFloat64([vr], [float(lo + (hi - lo) * rng.uniform(0.3, 0.7))])


def _jacobian_by_directional(i: Inst, unknowns, knowns) -> np.ndarray:
    cols = []
    for k in range(len(knowns)):
        e = [0.0] * len(knowns)
        e[k] = 1.0
        cols.append(i.fmu.getDirectionalDerivative(unknowns, knowns, e))
    return np.array(cols).T


def _adjoint(i: Inst, unknowns, knowns, seed) -> np.ndarray:
    # fmpy 0.3.32's getAdjointDerivative sizes the result by the unknowns: pass the knowns' count
    return np.array(i.fmu.getAdjointDerivative(unknowns, knowns, list(seed), nSensitivity=len(knowns)))


@pytest.mark.parametrize("name", SMOOTH)
def test_adjoint_is_the_transpose_of_the_directional_derivative(built, inst, name):
    rng = np.random.default_rng(sum(map(ord, name)))
    i = inst(name)
    _point(i, rng)
    unknowns = i.ders + i.outputs
    knowns = i.states + i.inputs
    J = _jacobian_by_directional(i, unknowns, knowns)
    assert np.abs(J).max() > 0
    for _ in range(3):
        v = rng.standard_normal(len(unknowns))
        got = _adjoint(i, unknowns, knowns, v)
        want = J.T @ v
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(J).max() * np.abs(v).sum())
    # subsets, repeated and reordered references: the same transpose
    sub_u = unknowns[::-1][: max(1, len(unknowns) // 2)] + unknowns[:1]
    sub_k = knowns[1::2] + knowns[:1] if len(knowns) > 1 else knowns
    Js = _jacobian_by_directional(i, sub_u, sub_k)
    v = rng.standard_normal(len(sub_u))
    np.testing.assert_allclose(_adjoint(i, sub_u, sub_k, v), Js.T @ v, rtol=1e-12,
                               atol=1e-12 * (np.abs(Js).max() + 1) * np.abs(v).sum())


def _central_difference(i: Inst, unknowns, known_vr, h) -> np.ndarray:
    def f():
        dx = i.dx()
        y = np.array(i.fmu.getFloat64(i.outputs)) if i.outputs else np.zeros(0)
        vals = dict(zip(i.ders, dx, strict=True)) | dict(zip(i.outputs, y, strict=True))
        return np.array([vals[u] for u in unknowns])

    if known_vr in i.states:
        k = i.states.index(known_vr)
        x = i.x()
        xp, xm = x.copy(), x.copy()
        xp[k] += h
        xm[k] -= h
        i.set_x(xp)
        fp = f()
        i.set_x(xm)
        fm = f()
        i.set_x(x)
    else:
        u = i.fmu.getFloat64([known_vr])[0]
        i.fmu.setFloat64([known_vr], [u + h])
        fp = f()
        i.fmu.setFloat64([known_vr], [u - h])
        fm = f()
        i.fmu.setFloat64([known_vr], [u])
    return (fp - fm) / (2 * h)


def _fd_mismatch(i: Inst, rng, n_cols: int | None = None) -> float:
    unknowns = i.ders + i.outputs
    knowns = i.states + i.inputs
    cols = range(len(knowns)) if n_cols is None else rng.choice(len(knowns), n_cols, replace=False)
    worst = 0.0
    for k in cols:
        e = [0.0] * len(knowns)
        e[k] = 1.0
        dd = np.array(i.fmu.getDirectionalDerivative(unknowns, knowns, e))
        scale = max(1.0, abs(i.fmu.getFloat64([knowns[k]])[0]))
        fd = _central_difference(i, unknowns, knowns[k], 1e-6 * scale)
        worst = max(worst, float(np.max(np.abs(dd - fd) / (1e-5 * (np.abs(fd) + 1.0)))))
    return worst


@pytest.mark.parametrize("name", SMOOTH)
def test_directional_derivative_is_the_central_difference(built, inst, name):
    rng = np.random.default_rng(1 + sum(map(ord, name)))
    i = inst(name)
    _point(i, rng)
    assert _fd_mismatch(i, rng, n_cols=8 if i.nx > 100 else None) < 1.0


def test_wrong_directional_derivative_fails_the_checks(built, inst):
    """MassSpringDamperDDWrong (a broken exporter): its adjoint is the transpose of its (wrong)
    directional derivative, and the finite-difference check catches both."""
    rng = np.random.default_rng(7)
    i = inst("MassSpringDamperDDWrong")
    _point(i, rng)
    assert _fd_mismatch(i, rng) > 10.0
    unknowns, knowns = i.ders + i.outputs, i.states + i.inputs
    J = _jacobian_by_directional(i, unknowns, knowns)
    v = rng.standard_normal(len(unknowns))
    np.testing.assert_allclose(_adjoint(i, unknowns, knowns, v), J.T @ v, rtol=1e-12, atol=1e-14)
    good = inst("MassSpringDamper")
    _point(good, np.random.default_rng(7))
    assert not np.allclose(_adjoint(good, unknowns, knowns, v), J.T @ v)


def test_adjoint_refuses_what_it_does_not_provide(built, inst):
    i = inst("VanDerPol")
    params = [v.valueReference for v in i.md.modelVariables if v.causality == "parameter"]
    with pytest.raises(FMICallException):  # a parameter is no known
        i.fmu.getAdjointDerivative(i.ders, params[:1], [1.0] * len(i.ders), nSensitivity=1)
    i = inst("HeatRod10")
    local = [vr for vr in i.states if i.var[next(n for n, r in i.vr.items() if r == vr)].causality == "local"]
    assert local
    with pytest.raises(FMICallException):  # a state is no unknown (unless it is an output)
        i.fmu.getAdjointDerivative(local[:1], i.states, [1.0], nSensitivity=len(i.states))
    i = inst("VanDerPol")
    with pytest.raises(FMICallException):  # nSensitivity must be the number of knowns
        i.fmu.getAdjointDerivative(i.ders, i.states, [1.0] * len(i.ders), nSensitivity=len(i.states) + 1)
    i = inst("LinearTestNoDD")
    assert not i.md.modelExchange.providesAdjointDerivatives
    with pytest.raises(FMICallException):
        i.fmu.getAdjointDerivative(i.ders, i.states, [1.0] * len(i.ders), nSensitivity=len(i.states))


def test_adjoint_in_co_simulation_equals_model_exchange(built, inst):
    me, cs = inst("SteamCondenser"), inst("SteamCondenser", "CS")
    v = list(np.linspace(-1.0, 1.0, len(me.ders + me.outputs)))
    a = _adjoint(me, me.ders + me.outputs, me.states + me.inputs, v)
    b = _adjoint(cs, cs.ders + cs.outputs, cs.states + cs.inputs, v)
    np.testing.assert_array_equal(a, b)


def _best_time(fn, repeat=5) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def test_dense1000_adjoint_costs_one_evaluation_not_n(built, inst):
    """Every derivative of Dense1000 depends on every state.  The gradient of one scalar
    (a row of J, 1001 entries) by fmi3GetAdjointDerivative is one call of about the cost of one
    fmi3GetContinuousStateDerivatives; by directional derivatives it is 1001 calls."""
    i = inst("Dense1000")
    _point(i, np.random.default_rng(3))
    n_k = i.nx + len(i.inputs)
    lib = i.fmu
    c = lib.component
    unknowns = (ctypes.c_uint32 * i.nx)(*i.ders)
    knowns = (ctypes.c_uint32 * n_k)(*(i.states + i.inputs))
    seed = (fmi3Float64 * i.nx)(*np.random.default_rng(4).standard_normal(i.nx))
    sens = (fmi3Float64 * n_k)()
    one = (fmi3Float64 * n_k)(*([0.0] * n_k))
    out = (fmi3Float64 * i.nx)()
    x = (fmi3Float64 * i.nx)(*i.x())
    dx = (fmi3Float64 * i.nx)()

    def evaluate():  # a fresh evaluation (setting the states drops the cache)
        lib.fmi3SetContinuousStates(c, x, i.nx)
        lib.fmi3GetContinuousStateDerivatives(c, dx, i.nx)

    def adjoint():
        lib.fmi3GetAdjointDerivative(c, unknowns, i.nx, knowns, n_k, seed, i.nx, sens, n_k)

    def directional():
        lib.fmi3GetDirectionalDerivative(c, unknowns, i.nx, knowns, n_k, one, n_k, out, i.nx)

    t_eval, t_adj, t_dir = _best_time(evaluate), _best_time(adjoint), _best_time(directional)
    print(f"\nDense1000: evaluation {t_eval * 1e3:.3f} ms, adjoint {t_adj * 1e3:.3f} ms, "
          f"directional {t_dir * 1e3:.3f} ms (x {n_k} for a gradient: {t_dir * n_k:.2f} s)")
    assert t_adj < 10 * t_eval
    assert t_adj * 50 < t_dir * n_k
    # and it is the gradient: a few entries against directional derivatives
    for k in (0, 499, n_k - 1):
        e = [0.0] * n_k
        e[k] = 1.0
        col = np.array(i.fmu.getDirectionalDerivative(list(unknowns), list(knowns), e))
        assert sens[k] == pytest.approx(float(col @ np.array(seed[:])), rel=1e-12, abs=1e-14)


def test_adjoint_of_a_broken_exporter_fails_and_the_instance_survives(built, inst):
    i = inst("MassSpringDamperDDError")
    assert i.md.modelExchange.providesAdjointDerivatives
    with pytest.raises(FMICallException):
        i.fmu.getAdjointDerivative(i.ders, i.states, [1.0] * len(i.ders), nSensitivity=len(i.states))
    assert len(i.dx()) == i.nx  # still usable, as after its fmi2GetDirectionalDerivative


@pytest.mark.parametrize("name", ["Dense1000", "HeatRod10"])
def test_adjoints_of_two_instances_in_two_threads(built, inst, name):
    """The tape being recorded is one variable of the library, set under a lock: two instances
    taping at the same time (ctypes releases the GIL) give the results each gives alone."""
    import threading

    a = inst(name)
    b = inst(name, unzipped=a.dir)  # the same .so, so the same tape variable
    _point(a, np.random.default_rng(11))
    _point(b, np.random.default_rng(12))
    unknowns, knowns = a.ders + a.outputs, a.states + a.inputs
    seed = list(np.random.default_rng(13).standard_normal(len(unknowns)))
    alone = [_adjoint(x, unknowns, knowns, seed) for x in (a, b)]
    assert not np.allclose(alone[0], alone[1])
    results: dict[int, list] = {0: [], 1: []}

    def work(k, x):
        for _ in range(20):
            results[k].append(_adjoint(x, unknowns, knowns, seed))

    threads = [threading.Thread(target=work, args=(k, x)) for k, x in enumerate((a, b))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for k in (0, 1):
        assert len(results[k]) == 20
        for r in results[k]:
            np.testing.assert_array_equal(r, alone[k])
