"""Build our test FMUs (FMI 2.0 and FMI 3.0, each ME + CS) from fmus/<Model>/{model.json, model.c}.

    python fmus/build.py [--out DIR] [--fmi 2,3] [NAME ...]      (default out: fmus/build/)

NAME is a model folder (builds the model and all its variants) or a variant name.  Layout:

    fmus/build/<Name>.fmu         FMI 2.0: modelDescription.xml, binaries/linux64/<Name>.so
    fmus/build/fmi3/<Name>.fmu    FMI 3.0: modelDescription.xml, binaries/x86_64-linux/<Name>.so
    fmus/build/.gen/...           generated sources, objects and unzipped .so files

(same names; ``--fmi 2`` or ``--fmi 3`` builds one version only).  For every FMU the build

1. turns the model's data files / inline data (JSON) into a C header ``model_data.h``,
2. generates ``model_config.h`` (sizes, index macros, flags) and ``model_meta.c`` (tables the
   runtime needs: value references, start values, names),
3. generates ``modelDescription.xml`` (FMI 2.0: ``gen_model_description``; FMI 3.0:
   ``gen_model_description3``, the same variables and value references as Float64 / Int32 /
   Boolean / Enumeration / String, plus "time" (independent) and one Float64 variable per event
   indicator after the FMI 2 value references),
4. compiles model.c + fmus/runtime/*.c with ``gcc -O2 -fPIC`` once per model folder
   (``compile_shared_objects``) and links them with each variant's model_meta.c
   (``gcc -shared``) into ``binaries/linux64/<modelIdentifier>.so``; for FMI 3 it also compiles
   (once per folder, ``compile_fmi3_objects``) the fmi3 interface fmu3_api.c, the adjoint
   fmu_adjoint.c and a reverse-mode copy of model.c (``-DFMUS_DUAL_TAPE``, dual_tape.h) and
   links them with the same objects into ``binaries/x86_64-linux/<modelIdentifier>.so``, which
   exports only the fmi3 functions, and
5. zips everything into ``<Name>.fmu``.

Every model and variant is built in both versions (the FMI 3 interface calls the runtime's fmi2
functions, so the exporter quirks behave the same in FMI 3), but for a model.json with
"fmi_versions": ["3"]: AllTypes, whose variables have every scalar FMI 3.0 type (FMI3_ONLY_TYPES:
Float32, Int8 ... UInt64, stored as Reals and read and set by fmu3_api.c with their own calls).  FMI 3 adds
fmi3GetAdjointDerivative (providesAdjointDerivatives = providesDirectionalDerivative).
FMI 2 GUIDs hash only what FMI 2 binaries are made of (not FMI3_ONLY_FILES).

It is deterministic (same inputs -> byte-identical .fmu with the same gcc).  All FMUs in both
versions take about 35 s of CPU (half that for FMI 2 only, as before FMI 3).
The model API (model.json keys, variable types and variabilities, event indicators, step
events, the event hooks, C functions, value-reference layout) is documented in
fmus/runtime/model_api.h.  ``build_all(out_dir, names, versions=("2",))`` is the entry point
for tests (versions "2" and/or "3"); ``apply_variant(spec, overrides, where)`` applies one
"variants" entry to a model.json dict.

Models with events and every FMI 2.0 variable type: BouncingBall, Thermostat, Quantizer,
DiscreteController, VanDerPol, Terminator, StepEvents (each with a CS-only variant <Name>CS).
FMUs that behave as real exporters' do (QUIRK_KEYS: OpenModelica's lazy outputs, pythonfmu's
needsExecutionTool, Simulink Coder GRT stepping, broken directional derivatives): the variants
of MassSpringDamper, MultiInputOM, Add, Ramp (tests/test_exporter_fmus.py).  Dense1000: 1000
states, every derivative depends on every state (fmus/Dense1000/generate.py).
"""

import argparse
import copy
import hashlib
import json
import math
import os
import re
import shutil
import subprocess
import sys
import threading
import uuid
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

FMUS_DIR = Path(__file__).resolve().parent
RUNTIME_DIR = FMUS_DIR / "runtime"
DEFAULT_OUT = FMUS_DIR / "build"
RUNTIME_SOURCES = ("fmu_common.c", "fmu_lifecycle.c", "fmu_values.c", "fmu_eval.c", "fmu_me.c", "fmu_cs.c",
                   "fmu_state.c")
# FMI 3.0 only: the fmi3 interface (forward-mode dual numbers, like the runtime) and the adjoint
# (compiled with FMUS_DUAL_TAPE, like the second, reverse-mode copy of model.c)
FMI3_SOURCES = ("fmu3_api.c",)
FMI3_TAPE_SOURCES = ("fmu_adjoint.c",)
# runtime files that only FMI 3 binaries are made of: not hashed into the FMI 2 GUIDs
FMI3_ONLY_FILES = (*FMI3_SOURCES, *FMI3_TAPE_SOURCES, "fmu_adjoint.h", "dual_tape.h", "fmi3Functions.h",
                   "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")
CAPABILITIES = ("directional", "fmustate", "me", "cs")
GUID_NAMESPACE = uuid.UUID("6f1c8a52-3c1e-4b6e-9a51-0d2f6b8e4c11")  # fixed: makes GUIDs reproducible
CFLAGS = ["-O2", "-fPIC", "-std=gnu11", "-Wall", "-Wextra", "-fvisibility=hidden"]  # per object
LDFLAGS = ["-shared", "-s"]


class BuildError(Exception):
    """A model folder is inconsistent or does not compile."""


# --------------------------------------------------------------------------------------------------
# model description in memory
# --------------------------------------------------------------------------------------------------


@dataclass
class Var:
    kind: str  # state, der, input, output, param, discrete
    name: str
    index: int  # index within its kind (x[i], u[i], ...)
    vr: int = -1
    description: str = ""
    start: float | None = None
    nominal: float | None = None
    vmin: float | None = None
    vmax: float | None = None
    unit: str | None = None
    alias_output: int = -1  # state that is also output j
    deps: list[str] = field(default_factory=list)
    vtype: str = "Real"  # Real, Integer, Boolean, Enumeration, String
    declared_type: str | None = None  # Enumeration: name of its TypeDefinition
    variability: str | None = None  # None: the default of its kind (see model_api.h)
    text: str | None = None  # String parameter value
    fmi3_type: str | None = None  # FMI 3 only types (FMI3_ONLY_TYPES): Float32, Int8 ... UInt64

    @property
    def access_type(self) -> str:
        """The fmi2Get/Set family that reads it (Enumerations are read as Integer)."""
        return "Integer" if self.vtype == "Enumeration" else self.vtype


@dataclass
class Model:
    name: str  # FMU name = modelIdentifier (a variant name for variants)
    folder: Path
    spec: dict
    caps: dict
    states: list[Var]
    inputs: list[Var]
    outputs: list[Var]
    params: list[Var]
    discrete: list[Var]
    data: dict  # key -> parsed JSON
    source_hash: str
    fmi3_hash: str = ""  # source_hash plus the FMI 3-only runtime files
    enums: dict = field(default_factory=dict)  # Enumeration type name -> list of item names
    event_indicators: list[str] = field(default_factory=list)
    strings: list[Var] = field(default_factory=list)  # String parameters (not in p[])
    ders: list[Var] = field(default_factory=list)  # der(x) variables, filled by _assign_value_references
    n_vr: int = 0

    @property
    def guid(self) -> str:
        seed = self.spec.get("guid_seed", self.spec["name"])
        return "{" + str(uuid.uuid5(GUID_NAMESPACE, f"{seed}/{self.name}/{self.source_hash}")) + "}"

    @property
    def token(self) -> str:
        """FMI 3.0 instantiationToken (a GUID, like FMI 2's, of the FMI 3 binary's sources)."""
        seed = self.spec.get("guid_seed", self.spec["name"])
        return "{" + str(uuid.uuid5(GUID_NAMESPACE, f"{seed}/{self.name}/fmi3/{self.fmi3_hash}")) + "}"


def _c_ident(name: str) -> str:
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return ident if not ident[0].isdigit() else "_" + ident


def _num(v) -> str:
    """A float as the shortest text that round-trips (valid in XML and C)."""
    f = float(v)
    if not math.isfinite(f):
        raise BuildError(f"non-finite number {v!r}")
    return repr(f)


def _load_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise BuildError(f"{path}: file not found") from None
    except json.JSONDecodeError as e:
        raise BuildError(f"{path}: invalid JSON: {e}") from None


def discover_models() -> dict[str, Path]:
    """Model folders: fmus/<Name>/ containing model.json and model.c."""
    return {
        p.name: p
        for p in sorted(FMUS_DIR.iterdir())
        if p.is_dir() and (p / "model.json").is_file() and (p / "model.c").is_file()
    }


# model-level keys that imitate the quirks of real exporters (fmus/<Model>/README.md, model_api.h);
# a variant may override each of them
QUIRK_KEYS = {
    "lazy_evaluation": (False, (False, True)),       # OpenModelica-like "needs update" caching
    "cs_integrator": ("rk4", ("rk4", "euler")),      # fixed-step method of fmi2DoStep
    "cs_step_mode": ("fixed", ("fixed", "grid")),    # grid: whole internal steps only (Simulink GRT)
    "cs_outputs_at_step_start": (False, (False, True)),  # grid only: outputs lag one internal step
    "needs_execution_tool": (False, (False, True)),  # needsExecutionTool="true" (pythonfmu-like)
    "model_structure_dependencies": (True, (False, True)),  # false: no dependencies attributes
    # a broken fmi2GetDirectionalDerivative; "state_outputs": the partials of an output that is a state
    # are 0 (the FMI 3.0 Reference-FMUs' VanDerPol: its getPartialDerivative knows no such row)
    "directional_fault": ("none", ("none", "error", "wrong", "state_outputs")),
    # "error": a model without continuous states refuses even empty state calls (the Reference-FMUs'
    # fmi3SetContinuousStates / GetContinuousStateDerivatives / GetContinuousStates)
    "empty_state_calls": ("accept", ("accept", "error")),
}
VARIANT_OVERRIDES = ("parameters", "check_finite", "settable_discrete_states", "description", "cs_step",
                     *QUIRK_KEYS)
TYPES = ("Real", "Integer", "Boolean", "Enumeration", "String")
# FMI 3.0 types beyond FMI 2.0's (models with "fmi_versions": ["3"] only) -> the type they are
# declared as here (Float32: a Real, the integer types: an Integer); the runtime stores them as
# Reals (doubles) and fmu3_api.c reads and sets them (meta3_vr_type, T3_* codes in this order)
FMI3_ONLY_TYPES = {"Float32": "Real", "Int8": "Integer", "UInt8": "Integer", "Int16": "Integer",
                   "UInt16": "Integer", "UInt32": "Integer", "Int64": "Integer", "UInt64": "Integer"}
T3_CODES = {"Enumeration": 1, **{t: k for k, t in enumerate(FMI3_ONLY_TYPES, start=2)}}
# each integer type's range; Int64/UInt64 clipped to +-2^53 (a double holds those integers exactly)
INT_RANGES = {"Integer": (-2**31, 2**31 - 1), "Int8": (-2**7, 2**7 - 1), "UInt8": (0, 2**8 - 1),
              "Int16": (-2**15, 2**15 - 1), "UInt16": (0, 2**16 - 1), "UInt32": (0, 2**32 - 1),
              "Int64": (-2**53, 2**53), "UInt64": (0, 2**53)}
STRING_CAPACITY = 64  # bytes a String parameter can hold, terminating NUL included


def apply_variant(spec: dict, overrides: dict, where: str) -> tuple[dict, dict]:
    """A variant = capability flags plus optional overrides of parameter values
    ({"parameters": {"name": value}}), check_finite, settable_discrete_states, description.
    Returns (spec with the overrides applied, capability flags)."""
    spec = copy.deepcopy(spec)
    flags = {k: v for k, v in overrides.items() if k not in VARIANT_OVERRIDES}
    for name, value in overrides.get("parameters", {}).items():
        entry = next((p for p in spec.get("parameters", []) if p["name"] == name), None)
        if entry is None:
            raise BuildError(f"{where}: variant overrides unknown parameter {name!r}")
        entry["value"] = value
    for key in ("check_finite", "settable_discrete_states", "description", "cs_step", *QUIRK_KEYS):
        if key in overrides:
            spec[key] = overrides[key]
    return spec, flags


def _load_enums(folder: Path, types: dict) -> dict[str, list[str]]:
    """"types": {"Mode": ["off", "heat", "cool"]}: Enumeration types, items valued 1, 2, ..."""
    enums = {}
    for tname, items in types.items():
        if not isinstance(items, list) or not items or not all(isinstance(i, str) for i in items):
            raise BuildError(f"{folder}/model.json: types.{tname}: expected a non-empty list of item names")
        if len(set(items)) != len(items):
            raise BuildError(f"{folder}/model.json: types.{tname}: duplicate item names")
        enums[tname] = list(items)
    return enums


# kind -> the variabilities it may declare (first = default) for Real and for the other types
VARIABILITIES = {
    "input": (("continuous", "discrete"), ("discrete",)),
    "output": (("continuous", "discrete"), ("discrete",)),
    "param": (("fixed", "tunable"), ("fixed", "tunable")),
    "discrete": (("discrete",), ("discrete",)),
    "state": (("continuous",), ()),
}


def _check_type(folder: Path, kind: str, v: Var, enums: dict) -> None:
    """Validate type / declared_type / variability of one variable and fill in the default."""
    where = f"{folder}/model.json: {kind} {v.name}"
    if v.vtype not in TYPES:
        raise BuildError(f"{where}: type {v.vtype!r}, expected one of {', '.join(TYPES)}")
    if kind == "state" and v.vtype != "Real":
        raise BuildError(f"{where}: type {v.vtype!r}: a state must be Real (continuous states are Real)")
    if v.vtype == "String" and kind != "param":
        raise BuildError(f"{where}: only parameters may be String")
    if v.vtype == "Enumeration":
        if v.declared_type not in enums:
            raise BuildError(f"{where}: Enumeration needs declared_type, one of the names in \"types\" "
                             f"({', '.join(enums) or 'none declared'})")
    elif v.declared_type is not None:
        raise BuildError(f"{where}: declared_type is only for Enumeration variables")
    allowed = VARIABILITIES[kind][0 if v.vtype == "Real" else 1]
    if v.variability is None:
        v.variability = allowed[0] if allowed else None
    if v.variability not in allowed:
        raise BuildError(f"{where}: variability {v.variability!r}, expected one of {', '.join(allowed)}")


def load_model(folder: Path, variant: str | None = None) -> Model:
    spec = _load_json(folder / "model.json")
    base = spec.get("name", folder.name)
    caps = {c: True for c in CAPABILITIES}
    caps.update(spec.get("capabilities", {}))
    name = base
    if variant is not None:
        variants = spec.get("variants", {})
        if variant not in variants:
            raise BuildError(f"{folder}: no variant {variant!r}")
        spec, flags = apply_variant(spec, variants[variant], f"{folder.name}/{variant}")
        caps.update(flags)
        name = variant
    unknown = set(caps) - set(CAPABILITIES)
    if unknown:
        raise BuildError(f"{folder}: unknown capability flags {sorted(unknown)}")
    if not (caps["me"] or caps["cs"]):
        raise BuildError(f"{name}: needs at least one of me/cs")

    def mk(kind, entries, fields):
        out = []
        for i, e in enumerate(entries):
            if "name" not in e:
                raise BuildError(f"{folder}: {kind} #{i} has no name")
            v = Var(kind, e["name"], i, description=e.get("description", ""), unit=e.get("unit"))
            v.vtype = e.get("type", "Real")
            if v.vtype in FMI3_ONLY_TYPES:
                if [str(x) for x in spec.get("fmi_versions", ["2", "3"])] != ["3"]:
                    raise BuildError(f"{folder}/model.json: {kind} {v.name}: type {v.vtype} needs "
                                     "\"fmi_versions\": [\"3\"] (FMI 2.0 has no such type)")
                v.fmi3_type, v.vtype = v.vtype, FMI3_ONLY_TYPES[v.vtype]
            v.declared_type = e.get("declared_type")
            v.variability = e.get("variability")
            _check_type(folder, kind, v, enums)
            for key, attr in fields:
                if key in e:
                    if v.vtype == "String" and key == "value":
                        v.text = str(e[key])
                    else:
                        setattr(v, attr, float(e[key]))
            if "dependencies" in e:
                v.deps = list(e["dependencies"])
            elif kind in ("state", "output"):
                v.deps = None  # default: all states and inputs
            out.append(v)
        return out

    enums = _load_enums(folder, spec.get("types", {}))
    states = mk("state", spec.get("states", []), [("start", "start"), ("nominal", "nominal")])
    inputs = mk("input", spec.get("inputs", []), [("start", "start"), ("min", "vmin"), ("max", "vmax")])
    outputs = mk("output", spec.get("outputs", []), [])
    params = mk("param", spec.get("parameters", []), [("value", "start"), ("min", "vmin"), ("max", "vmax")])
    zspec = spec.get("discrete_states", 0)
    if isinstance(zspec, int):
        zspec = [{"name": f"z{i + 1}"} for i in range(zspec)]
    discrete = mk("discrete", zspec, [])
    strings = [v for v in params if v.vtype == "String"]
    params = [v for v in params if v.vtype != "String"]
    for i, v in enumerate(params):
        v.index = i
    for i, v in enumerate(strings):
        v.index = i
        v.kind = "string"
        if v.text is None or len(v.text.encode()) >= STRING_CAPACITY:
            raise BuildError(f"{folder}: String parameter {v.name} needs a value shorter than "
                             f"{STRING_CAPACITY} bytes")
    ev_spec = spec.get("event_indicators", 0)
    if isinstance(ev_spec, int):
        ev_spec = [f"indicator {i}" for i in range(ev_spec)]
    event_indicators = [str(e) for e in ev_spec]

    for v in states:
        if v.start is None:
            raise BuildError(f"{name}: state {v.name} needs a start value")
        if v.nominal is None:
            v.nominal = max(1.0, abs(v.start))
        if v.nominal <= 0:
            raise BuildError(f"{name}: nominal of {v.name} must be > 0")
    for v in inputs:
        if v.start is None:
            raise BuildError(f"{name}: input {v.name} needs a start value")
    for v in params:
        if v.start is None:
            raise BuildError(f"{name}: parameter {v.name} needs a value")

    # names: unique across all variables; an output named like a state IS that state
    state_by_name = {v.name: v for v in states}
    known = set(state_by_name) | {v.name for v in inputs}
    real_inputs = [u.name for u in inputs if u.vtype == "Real"]
    seen = set()
    for v in states + [Var("der", f"der({s.name})", 0) for s in states] + inputs + params + strings + discrete:
        if v.name in seen:
            raise BuildError(f"{name}: duplicate variable name {v.name!r}")
        seen.add(v.name)
    for j, y in enumerate(outputs):
        if y.name in state_by_name:
            state_by_name[y.name].alias_output = j
        elif y.name in seen:
            raise BuildError(f"{name}: output {y.name!r} clashes with a non-state variable")
        seen.add(y.name)
    for v in states + outputs:
        if v.deps is None:
            v.deps = [s.name for s in states] + real_inputs
        if v.kind == "output" and v.name in state_by_name:
            v.deps = [v.name]  # the output is the state itself
        bad = set(v.deps) - known
        if bad:
            raise BuildError(f"{name}: dependencies of {v.name} name unknown states/inputs {sorted(bad)}")
    for kind, vs in (("X", states), ("U", inputs), ("Y", outputs), ("P", params), ("Z", discrete),
                     ("S", strings)):
        idents = [_c_ident(v.name) for v in vs]
        if len(set(idents)) != len(idents):
            raise BuildError(f"{name}: {kind}_ names collide after sanitising: {idents}")

    # data: file paths (relative to the model folder) or inline objects
    data, hashed = {}, []
    for key, ref in spec.get("data", {}).items():
        if isinstance(ref, str):
            path = (folder / ref).resolve()
            data[key] = _load_json(path)
            hashed.append(path.read_bytes())
        else:
            data[key] = ref
    # GUID hash: everything the binary is made of (the model folder's C/JSON files, files it
    # includes from elsewhere, listed as "extra_sources", the data and the runtime)
    sources = sorted(f for f in folder.iterdir() if f.suffix in (".c", ".h", ".json") and f.is_file())
    for extra in spec.get("extra_sources", []):
        path = (folder / extra).resolve()
        if not path.is_file():
            raise BuildError(f"{name}: extra source {extra!r} not found")
        sources.append(path)
    sources += sorted(f for f in RUNTIME_DIR.iterdir() if f.name not in FMI3_ONLY_FILES)
    h = hashlib.sha256()
    for blob in [*(f.read_bytes() for f in sources if f.is_file()), *hashed]:
        h.update(hashlib.sha256(blob).digest())
    h3 = hashlib.sha256(h.hexdigest().encode())
    for f in FMI3_ONLY_FILES:
        h3.update(hashlib.sha256((RUNTIME_DIR / f).read_bytes()).digest())

    period = float(spec.get("sample_period", 0.0))
    if period < 0:
        raise BuildError(f"{name}: sample_period must be >= 0")
    if float(spec.get("cs_step", 1e-3)) <= 0:
        raise BuildError(f"{name}: cs_step must be > 0")
    for key, (default, allowed) in QUIRK_KEYS.items():
        if spec.get(key, default) not in allowed:
            raise BuildError(f"{name}: {key} = {spec[key]!r}, expected one of {', '.join(map(repr, allowed))}")
    if spec.get("cs_outputs_at_step_start") and spec.get("cs_step_mode", "fixed") != "grid":
        raise BuildError(f"{name}: cs_outputs_at_step_start needs cs_step_mode \"grid\"")
    if spec.get("directional_fault", "none") != "none" and not caps["directional"]:
        raise BuildError(f"{name}: directional_fault needs the directional capability")

    m = Model(name, folder, spec, caps, states, inputs, outputs, params, discrete, data, h.hexdigest(),
              enums=enums, event_indicators=event_indicators, strings=strings, fmi3_hash=h3.hexdigest())
    _assign_value_references(m)
    return m


def _assign_value_references(m: Model) -> None:
    """vr = position in ModelVariables (index = vr + 1): states, derivatives, inputs,
    outputs that are not states, parameters, discrete states."""
    vr = 0
    for v in m.states:
        v.vr = vr
        vr += 1
    m.ders = []
    for s in m.states:
        d = Var("der", f"der({s.name})", s.index, vr=vr, description=f"derivative of {s.name}")
        m.ders.append(d)
        vr += 1
    for group in (m.inputs, m.outputs, m.params, m.discrete, m.strings):
        for v in group:
            if v.kind == "output" and any(s.alias_output == v.index for s in m.states):
                v.vr = next(s.vr for s in m.states if s.alias_output == v.index)
                continue
            v.vr = vr
            vr += 1
    m.n_vr = vr


def fmi_versions(folder: Path) -> tuple[str, ...]:
    """The FMI versions a model folder is built in: model.json "fmi_versions" (default both)."""
    return tuple(str(v) for v in _load_json(folder / "model.json").get("fmi_versions", ["2", "3"]))


def all_targets() -> dict[str, tuple[Path, str | None]]:
    """FMU name -> (model folder, variant or None)."""
    targets = {}
    for name, folder in discover_models().items():
        spec = _load_json(folder / "model.json")
        targets[spec.get("name", name)] = (folder, None)
        for variant in spec.get("variants", {}):
            targets[variant] = (folder, variant)
    return targets


# --------------------------------------------------------------------------------------------------
# generated C
# --------------------------------------------------------------------------------------------------


def _c_data(prefix: str, value, lines: list[str]) -> None:
    """Emit JSON value as C constants named prefix (see model_api.h)."""
    if isinstance(value, bool):
        lines.append(f"static const int {prefix} = {int(value)};")
    elif isinstance(value, (int, float)):
        lines.append(f"static const double {prefix} = {_num(value)};")
    elif isinstance(value, dict):
        for k, v in value.items():
            _c_data(f"{prefix}_{_c_ident(str(k))}", v, lines)
    elif isinstance(value, list):
        if all(isinstance(v, dict) for v in value) and value:
            lines.append(f"#define {prefix}_COUNT {len(value)}")
            for i, v in enumerate(value):
                _c_data(f"{prefix}_{i}", v, lines)
            return
        shape = _shape(value)
        if shape is None:
            lines.append(f"/* {prefix}: list that is not a rectangular number array: skipped */")
            return
        if 0 in shape:
            lines.append(f"#define {prefix}_LEN 0")
            return
        dims = "".join(f"[{n}]" for n in shape)
        body = _c_initializer(value)[1:-1]
        if len(shape) == 1:
            lines.append(f"#define {prefix}_LEN {shape[0]}")
        elif len(shape) == 2:
            lines.append(f"#define {prefix}_ROWS {shape[0]}")
            lines.append(f"#define {prefix}_COLS {shape[1]}")
        else:
            lines.append(f"#define {prefix}_NDIM {len(shape)}")
        lines.append(f"static const double {prefix}{dims} = {{{body}}};")
    else:
        lines.append(f"/* {prefix}: {type(value).__name__} skipped */")


def _shape(value) -> tuple[int, ...] | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return ()
    if isinstance(value, list):
        if not value:
            return (0,)
        shapes = {_shape(v) for v in value}
        if len(shapes) != 1 or None in shapes:
            return None
        return (len(value), *shapes.pop())
    return None


def _c_initializer(value) -> str:
    """Nested C initializer {{..}, {..}} of a rectangular number array."""
    if isinstance(value, list):
        return "{" + ", ".join(_c_initializer(v) for v in value) + "}"
    return _num(value)


def gen_data_header(m: Model) -> str:
    lines = [
        f"/* Generated by fmus/build.py for {m.name}: data constants.  Do not edit. */",
        "#ifndef MODEL_DATA_H",
        "#define MODEL_DATA_H",
    ]
    for key, value in m.data.items():
        lines.append(f"/* data {key!r} */")
        _c_data(_c_ident(key), value, lines)
    lines.append("#endif")
    return "\n".join(lines) + "\n"


def gen_config_header(m: Model) -> str:
    """Sizes, indices and model-level constants: the same for every variant of a folder
    (the per-variant constants are in model_meta.c)."""
    lines = [
        f"/* Generated by fmus/build.py for {m.name}: sizes, indices, flags.  Do not edit. */",
        "#ifndef MODEL_CONFIG_H",
        "#define MODEL_CONFIG_H",
        f"#define MODEL_NX {len(m.states)}",
        f"#define MODEL_NU {len(m.inputs)}",
        f"#define MODEL_NY {len(m.outputs)}",
        f"#define MODEL_NP {len(m.params)}",
        f"#define MODEL_NZ {len(m.discrete)}",
        f"#define MODEL_SAMPLE_PERIOD {_num(m.spec.get('sample_period', 0.0))}",
        f"#define MODEL_CS_STEP {_num(m.spec.get('cs_step', 1e-3))}",
        f"#define MODEL_NEVENT {len(m.event_indicators)}",
        f"#define MODEL_STEP_EVENTS {int(bool(m.spec.get('step_events', False)))}",
        f"#define MODEL_NS {len(m.strings)}",
        f"#define MODEL_STRING_CAPACITY {STRING_CAPACITY}",
    ]
    groups = (("X", m.states), ("U", m.inputs), ("Y", m.outputs), ("P", m.params), ("Z", m.discrete),
              ("S", m.strings))
    for prefix, vs in groups:
        for v in vs:
            lines.append(f"#define {prefix}_{_c_ident(v.name)} {v.index}")
    for tname, items in m.enums.items():
        for k, item in enumerate(items, start=1):
            lines.append(f"#define {_c_ident(tname)}_{_c_ident(item)} {k}")
    lines.append("#endif")
    return "\n".join(lines) + "\n"


def quirk(m: Model, key: str):
    """The value of one of QUIRK_KEYS for this FMU (model.json, a variant may override it)."""
    return m.spec.get(key, QUIRK_KEYS[key][0])


def _c_array(ctype: str, name: str, values: list, size: str | None = None) -> str:
    vals = values or ["0"]
    return f"const {ctype} {name}[{size or len(vals)}] = {{{', '.join(str(v) for v in vals)}}};"


def gen_meta_source(m: Model, fmi3: bool = False) -> str:
    """model_meta.c: the runtime's tables.  For FMI 3 the GUID is the instantiationToken and
    two more tables follow (which vr is an Enumeration, the vr of "time")."""
    by_vr = sorted(
        [v for v in m.states + m.ders + m.inputs + m.params + m.discrete + m.strings]
        + [y for y in m.outputs if not any(s.alias_output == y.index for s in m.states)],
        key=lambda v: v.vr,
    )
    assert [v.vr for v in by_vr] == list(range(m.n_vr))
    kind_code = {"state": "VK_STATE", "der": "VK_DER", "input": "VK_INPUT", "output": "VK_OUTPUT",
                 "param": "VK_PARAM", "discrete": "VK_DISCRETE", "string": "VK_STRING"}
    type_code = {"Real": "T_REAL", "Integer": "T_INTEGER", "Boolean": "T_BOOLEAN", "String": "T_STRING"}
    flags = []
    int_min, int_max = [], []
    for v in by_vr:
        f = []
        if v.kind == "input" and v.variability == "discrete":
            f.append("VF_DISCRETE_INPUT")
        if v.kind == "param" and v.variability == "tunable":
            f.append("VF_TUNABLE")
        flags.append("|".join(f) or "0")
        lo, hi = -2147483647 - 1, 2147483647
        if v.vtype == "Boolean":
            lo, hi = 0, 1
        elif v.vtype == "Enumeration":
            lo, hi = 1, len(m.enums[v.declared_type])
        elif v.vtype == "Integer":
            tlo, thi = INT_RANGES[v.fmi3_type or "Integer"]
            lo = int(v.vmin) if v.vmin is not None else tlo
            hi = int(v.vmax) if v.vmax is not None else thi
            if not tlo <= lo <= hi <= thi:
                raise BuildError(f"{m.name}: {v.name}: min/max [{lo}, {hi}] outside [{tlo}, {thi}] "
                                 f"({v.fmi3_type or 'Integer'})")
        int_min.append(lo)
        int_max.append(hi)
    events = sorted(float(t) for t in m.spec.get("time_events", []))
    y_alias = [-1] * len(m.outputs)
    for s in m.states:
        if s.alias_output >= 0:
            y_alias[s.alias_output] = s.index
    return "\n".join([
        f"/* Generated by fmus/build.py for {m.name}: runtime tables.  Do not edit. */",
        '#include "instance.h"',
        f"const int meta_n_vr = {m.n_vr};",
        _c_array("signed char", "meta_vr_kind", [kind_code[v.kind] for v in by_vr]),
        _c_array("int", "meta_vr_index", [v.index for v in by_vr]),
        _c_array("signed char", "meta_vr_type", ["T_REAL" if v.fmi3_type else type_code[v.access_type]
                                                 for v in by_vr]),
        _c_array("unsigned char", "meta_vr_flags", flags),
        _c_array("long long", "meta_vr_int_min", int_min),
        _c_array("long long", "meta_vr_int_max", int_max),
        _c_array("char *const", "meta_s_start", [json.dumps(v.text) for v in m.strings], "NSA"),
        _c_array("char *const", "meta_vr_name", [json.dumps(v.name) for v in by_vr]),
        _c_array("double", "meta_x_start", [_num(v.start) for v in m.states], "NXA"),
        _c_array("double", "meta_x_nominal", [_num(v.nominal) for v in m.states], "NXA"),
        _c_array("double", "meta_u_start", [_num(v.start) for v in m.inputs], "NUA"),
        _c_array("double", "meta_p_value", [_num(v.start) for v in m.params], "NPA"),
        _c_array("int", "meta_y_alias", y_alias, "NYA"),
        _c_array("int", "meta_x_output", [s.alias_output for s in m.states], "NXA"),
        f"const int meta_n_time_events = {len(events)};",
        _c_array("double", "meta_time_events", [_num(t) for t in events]),
        f"const char meta_identifier[] = {json.dumps(m.name)};",
        f"const char meta_guid[] = {json.dumps(m.token if fmi3 else m.guid)};",
        *(f"const int meta_cap_{cap} = {int(m.caps[cap])};" for cap in CAPABILITIES),
        f"const int meta_check_finite = {int(bool(m.spec.get('check_finite', True)))};",
        f"const int meta_settable_z = {int(bool(m.spec.get('settable_discrete_states', False)))};",
        f"const double meta_cs_step = {_num(m.spec.get('cs_step', 1e-3))};",
        f"const int meta_lazy = {int(bool(quirk(m, 'lazy_evaluation')))};",
        f"const int meta_cs_euler = {int(quirk(m, 'cs_integrator') == 'euler')};",
        f"const int meta_cs_grid = {int(quirk(m, 'cs_step_mode') == 'grid')};",
        f"const int meta_cs_output_lag = {int(bool(quirk(m, 'cs_outputs_at_step_start')))};",
        f"const int meta_dd_fault = {QUIRK_KEYS['directional_fault'][1].index(quirk(m, 'directional_fault'))};",
        f"const int meta_empty_state_error = {int(quirk(m, 'empty_state_calls') == 'error')};",
        *([_c_array("unsigned char", "meta3_vr_type", [T3_CODES.get(v.fmi3_type or v.vtype, 0) for v in by_vr]),
           f"const unsigned int meta3_vr_time = {m.n_vr};"] if fmi3 else []),
        "",
    ])


# --------------------------------------------------------------------------------------------------
# modelDescription.xml
# --------------------------------------------------------------------------------------------------


def _attrs(**kw) -> str:
    return "".join(f" {k}={quoteattr(str(v))}" for k, v in kw.items() if v is not None)


def _typed_text(vtype: str, value: float) -> str:
    """A start/min/max value as modelDescription.xml writes it for the variable's type."""
    if vtype == "Boolean":
        return "true" if value else "false"
    if vtype in ("Integer", "Enumeration"):
        if value != int(value):
            raise BuildError(f"{vtype} value {value} is not a whole number")
        return str(int(value))
    return _num(value)


def gen_model_description(m: Model) -> str:
    c = m.caps
    name_to_index = {v.name: v.vr + 1 for v in m.states + m.inputs}
    common = dict(
        modelIdentifier=m.name,
        needsExecutionTool=str(bool(quirk(m, "needs_execution_tool"))).lower(),
        canBeInstantiatedOnlyOncePerProcess="false",
        canNotUseMemoryManagementFunctions="false",
        canGetAndSetFMUstate=str(c["fmustate"]).lower(),
        canSerializeFMUstate=str(c["fmustate"]).lower(),
        providesDirectionalDerivative=str(c["directional"]).lower(),
    )
    out = ['<?xml version="1.0" encoding="UTF-8"?>']
    desc = m.spec.get("description", "")
    if m.name != m.spec.get("name"):
        flags = ", ".join(f"{k}={str(v).lower()}" for k, v in c.items())
        desc = f"{desc} [variant {m.name}: {flags}]"
    out.append(
        "<fmiModelDescription"
        + _attrs(fmiVersion="2.0", modelName=m.name, guid=m.guid, description=desc,
                 generationTool="fmu-falsifier fmus/build.py", variableNamingConvention="flat",
                 numberOfEventIndicators=str(len(m.event_indicators)))
        + ">"
    )
    if c["me"]:
        out.append("  <ModelExchange" + _attrs(**common, completedIntegratorStepNotNeeded=(
            "false" if m.spec.get("step_events") else "true")) + "/>")
    if c["cs"]:
        out.append(
            "  <CoSimulation"
            + _attrs(**common, canHandleVariableCommunicationStepSize="true", canInterpolateInputs="false",
                     maxOutputDerivativeOrder="1" if c["directional"] else "0",
                     canRunAsynchronuously="false")
            + "/>"
        )
    units = sorted({v.unit for v in m.states + m.inputs + m.outputs + m.params + m.discrete if v.unit})
    if units:
        out.append("  <UnitDefinitions>")
        out += [f"    <Unit{_attrs(name=u)}/>" for u in units]
        out.append("  </UnitDefinitions>")
    if m.enums:
        out.append("  <TypeDefinitions>")
        for tname, items in m.enums.items():
            out.append(f"    <SimpleType{_attrs(name=tname)}>")
            out.append("      <Enumeration>")
            out += [f"        <Item{_attrs(name=item, value=k)}/>" for k, item in enumerate(items, start=1)]
            out.append("      </Enumeration>")
            out.append("    </SimpleType>")
        out.append("  </TypeDefinitions>")
    out.append("  <LogCategories>")
    for cat, text in (("logEvents", "discrete updates and instantiation"),
                      ("logStatusWarning", "warnings"), ("logStatusDiscard", "discarded evaluations"),
                      ("logStatusError", "errors")):
        out.append(f"    <Category{_attrs(name=cat, description=text)}/>")
    out.append("  </LogCategories>")
    exp = m.spec.get("default_experiment")
    if exp:
        out.append("  <DefaultExperiment" + _attrs(**{k: _num(v) for k, v in exp.items()}) + "/>")

    out.append("  <ModelVariables>")

    def sv(v: Var, causality, variability, initial, **real):
        out.append(
            "    <ScalarVariable"
            + _attrs(name=v.name, valueReference=v.vr, description=v.description or None,
                     causality=causality, variability=variability, initial=initial)
            + ">"
        )
        if v.vtype != "Real":  # only Real variables carry unit/nominal/derivative
            real = {k: val for k, val in real.items() if k in ("start", "min", "max")}
            for k in ("start", "min", "max"):
                if real.get(k) is not None and v.vtype != "String":
                    real[k] = _typed_text(v.vtype, float(real[k]))
            if v.vtype == "String":
                real["start"] = v.text
            if v.vtype == "Boolean":
                real.pop("min", None)
                real.pop("max", None)
            if v.vtype == "Enumeration":
                real = {"declaredType": v.declared_type, **real}
        out.append(f"      <{v.vtype}" + _attrs(**real) + "/>")
        out.append("    </ScalarVariable>")

    entries = []
    for s in m.states:
        entries.append((s.vr, lambda s=s: sv(s, "output" if s.alias_output >= 0 else "local", "continuous",
                                              "exact", unit=s.unit, start=_num(s.start),
                                              nominal=_num(s.nominal))))
    for d in m.ders:
        entries.append((d.vr, lambda d=d: sv(d, "local", "continuous", "calculated",
                                              derivative=m.states[d.index].vr + 1)))
    for u in m.inputs:
        entries.append((u.vr, lambda u=u: sv(u, "input", u.variability, None, unit=u.unit, start=_num(u.start),
                                              min=None if u.vmin is None else _num(u.vmin),
                                              max=None if u.vmax is None else _num(u.vmax))))
    own_outputs = [y for y in m.outputs if not any(s.alias_output == y.index for s in m.states)]
    for y in own_outputs:
        entries.append((y.vr, lambda y=y: sv(y, "output", y.variability, "calculated", unit=y.unit)))
    for p in m.params:
        entries.append((p.vr, lambda p=p: sv(p, "parameter", p.variability, "exact", unit=p.unit,
                                              start=_num(p.start),
                                              min=None if p.vmin is None else _num(p.vmin),
                                              max=None if p.vmax is None else _num(p.vmax))))
    for p in m.strings:
        entries.append((p.vr, lambda p=p: sv(p, "parameter", p.variability, "exact", start=p.text)))
    for z in m.discrete:
        entries.append((z.vr, lambda z=z: sv(z, "local", "discrete", "calculated", unit=z.unit)))
    for _, emit in sorted(entries, key=lambda e: e[0]):
        emit()
    out.append("  </ModelVariables>")

    def deps_of(names) -> str:
        return " ".join(str(i) for i in sorted({name_to_index[n] for n in names}))

    def unknown(index: int, deps: str) -> str:
        # model_structure_dependencies = false: no attribute at all, i.e. "depends on everything"
        if not quirk(m, "model_structure_dependencies"):
            return f'      <Unknown index="{index}"/>'
        return f'      <Unknown index="{index}" dependencies="{deps}"/>'

    # Initialisation knowns: inputs, exact parameters and exact state start values.  z is
    # computed from all of them at initialisation, so with discrete states everything counts.
    param_idx = [p.vr + 1 for p in m.params]
    everything = [s.name for s in m.states] + [u.name for u in m.inputs]

    def init_deps(names) -> str:
        base = everything if m.discrete else names
        return " ".join(str(i) for i in sorted({name_to_index[n] for n in base} | set(param_idx)))

    out.append("  <ModelStructure>")
    if m.outputs:
        out.append("    <Outputs>")
        for y in sorted(m.outputs, key=lambda y: y.vr):  # ordered by variable index
            out.append(unknown(y.vr + 1, deps_of(y.deps)))
        out.append("    </Outputs>")
    if m.states:
        out.append("    <Derivatives>")
        for s, d in zip(m.states, m.ders, strict=True):
            out.append(unknown(d.vr + 1, deps_of(s.deps)))
        out.append("    </Derivatives>")
    initial = [(y.vr, y.deps) for y in own_outputs]
    initial += [(d.vr, s.deps) for s, d in zip(m.states, m.ders, strict=True)]
    if initial:
        out.append("    <InitialUnknowns>")
        for vr, deps in sorted(initial, key=lambda e: e[0]):
            out.append(unknown(vr + 1, init_deps(deps)))
        out.append("    </InitialUnknowns>")
    out.append("  </ModelStructure>")
    out.append("</fmiModelDescription>")
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------------------------------
# modelDescription.xml, FMI 3.0
# --------------------------------------------------------------------------------------------------

FMI3_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "Enumeration": "Enumeration",
             "String": "String"}


def fmi3_extra_vrs(m: Model) -> tuple[int, list[int]]:
    """The value references FMI 3 adds after the FMI 2 ones: the independent variable "time"
    and one Float64 variable per event indicator."""
    return m.n_vr, [m.n_vr + 1 + k for k in range(len(m.event_indicators))]


def gen_model_description3(m: Model) -> str:
    """modelDescription.xml (FMI 3.0) of the same model: the same variables with the same value
    references (Float64/Int32/Boolean/Enumeration/String), plus "time" and the event indicators."""
    c = m.caps
    time_vr, ind_vrs = fmi3_extra_vrs(m)
    names = {v.name for v in m.states + m.ders + m.inputs + m.outputs + m.params + m.strings + m.discrete}
    ind_names = [f"_eventIndicator{k + 1}" for k in range(len(ind_vrs))]
    for n in ("time", *ind_names):
        if n in names:
            raise BuildError(f"{m.name}: the FMI 3 variable {n!r} clashes with a model variable")
    common = dict(
        modelIdentifier=m.name,
        needsExecutionTool=str(bool(quirk(m, "needs_execution_tool"))).lower(),
        canBeInstantiatedOnlyOncePerProcess="false",
        canGetAndSetFMUState=str(c["fmustate"]).lower(),
        canSerializeFMUState=str(c["fmustate"]).lower(),
        providesDirectionalDerivatives=str(c["directional"]).lower(),
        providesAdjointDerivatives=str(c["directional"]).lower(),
        providesPerElementDependencies="false",
    )
    out = ['<?xml version="1.0" encoding="UTF-8"?>']
    desc = m.spec.get("description", "")
    if m.name != m.spec.get("name"):
        flags = ", ".join(f"{k}={str(v).lower()}" for k, v in c.items())
        desc = f"{desc} [variant {m.name}: {flags}]"
    out.append("<fmiModelDescription"
               + _attrs(fmiVersion="3.0", modelName=m.name, instantiationToken=m.token, description=desc,
                        generationTool="fmu-falsifier fmus/build.py", variableNamingConvention="flat")
               + ">")
    if c["me"]:
        out.append("  <ModelExchange" + _attrs(**common, needsCompletedIntegratorStep=(
            "true" if m.spec.get("step_events") else "false"), providesEvaluateDiscreteStates="false") + "/>")
    if c["cs"]:
        # mightReturnEarlyFromDoStep: only where the model terminates the simulation at an event
        # inside the step (and only if the importer allowed early return)
        out.append("  <CoSimulation"
                   + _attrs(**common, canHandleVariableCommunicationStepSize="true",
                            maxOutputDerivativeOrder="1" if c["directional"] else "0",
                            providesIntermediateUpdate="false", mightReturnEarlyFromDoStep="true",
                            canReturnEarlyAfterIntermediateUpdate="false", hasEventMode="false",
                            providesEvaluateDiscreteStates="false")
                   + "/>")
    units = sorted({v.unit for v in m.states + m.inputs + m.outputs + m.params + m.discrete if v.unit})
    if units:
        out.append("  <UnitDefinitions>")
        out += [f"    <Unit{_attrs(name=u)}/>" for u in units]
        out.append("  </UnitDefinitions>")
    if m.enums:
        out.append("  <TypeDefinitions>")
        for tname, items in m.enums.items():
            out.append(f"    <EnumerationType{_attrs(name=tname)}>")
            out += [f"      <Item{_attrs(name=item, value=k)}/>" for k, item in enumerate(items, start=1)]
            out.append("    </EnumerationType>")
        out.append("  </TypeDefinitions>")
    out.append("  <LogCategories>")
    for cat, text in (("logEvents", "discrete updates and instantiation"),
                      ("logStatusWarning", "warnings"), ("logStatusDiscard", "discarded evaluations"),
                      ("logStatusError", "errors")):
        out.append(f"    <Category{_attrs(name=cat, description=text)}/>")
    out.append("  </LogCategories>")
    exp = m.spec.get("default_experiment")
    if exp:
        out.append("  <DefaultExperiment" + _attrs(**{k: _num(v) for k, v in exp.items()}) + "/>")

    out.append("  <ModelVariables>")

    def var(v: Var, causality, variability, initial, **attrs):
        elem = v.fmi3_type or FMI3_TYPE[v.vtype]
        if v.vtype != "Real":  # only Float64 variables carry unit/nominal/derivative
            attrs = {k: val for k, val in attrs.items() if k in ("start", "min", "max")}
            for k in ("start", "min", "max"):
                if attrs.get(k) is not None and v.vtype != "String":
                    attrs[k] = _typed_text(v.vtype, float(attrs[k]))
            if v.vtype == "Boolean":
                attrs.pop("min", None)
                attrs.pop("max", None)
            if v.vtype == "Enumeration":
                attrs = {"declaredType": v.declared_type, **attrs}
        head = (f"    <{elem}" + _attrs(name=v.name, valueReference=v.vr, description=v.description or None,
                                        causality=causality, variability=variability, initial=initial))
        if v.vtype == "String":
            out.append(head + ">")
            out.append(f"      <Start{_attrs(value=v.text)}/>")
            out.append(f"    </{elem}>")
        else:
            out.append(head + _attrs(**attrs) + "/>")

    def opt(x):
        return None if x is None else _num(x)

    entries = []
    for s in m.states:
        entries.append((s.vr, lambda s=s: var(s, "output" if s.alias_output >= 0 else "local", "continuous",
                                               "exact", start=_num(s.start), unit=s.unit,
                                               nominal=_num(s.nominal))))
    for d in m.ders:
        entries.append((d.vr, lambda d=d: var(d, "local", "continuous", "calculated",
                                               derivative=m.states[d.index].vr)))
    for u in m.inputs:
        entries.append((u.vr, lambda u=u: var(u, "input", u.variability, None, start=_num(u.start),
                                               min=opt(u.vmin), max=opt(u.vmax), unit=u.unit)))
    own_outputs = [y for y in m.outputs if not any(s.alias_output == y.index for s in m.states)]
    for y in own_outputs:
        entries.append((y.vr, lambda y=y: var(y, "output", y.variability, "calculated", unit=y.unit)))
    for p in m.params:
        entries.append((p.vr, lambda p=p: var(p, "parameter", p.variability, "exact", start=_num(p.start),
                                               min=opt(p.vmin), max=opt(p.vmax), unit=p.unit)))
    for p in m.strings:
        entries.append((p.vr, lambda p=p: var(p, "parameter", p.variability, "exact")))
    for z in m.discrete:
        entries.append((z.vr, lambda z=z: var(z, "local", "discrete", "calculated", unit=z.unit)))
    for _, emit in sorted(entries, key=lambda e: e[0]):
        emit()
    out.append("    <Float64" + _attrs(name="time", valueReference=time_vr, causality="independent",
                                       variability="continuous", description="simulation time") + "/>")
    for vr, name, text in zip(ind_vrs, ind_names, m.event_indicators, strict=True):
        out.append("    <Float64" + _attrs(name=name, valueReference=vr, description=f"event indicator: {text}",
                                           causality="local", variability="continuous",
                                           initial="calculated") + "/>")
    out.append("  </ModelVariables>")

    name_to_vr = {v.name: v.vr for v in m.states + m.inputs}

    def unknown(elem: str, vr: int, deps: list[int] | None) -> str:
        if deps is None or not quirk(m, "model_structure_dependencies"):
            return f'    <{elem} valueReference="{vr}"/>'  # no attribute: depends on everything
        return f'    <{elem} valueReference="{vr}" dependencies="{" ".join(map(str, sorted(set(deps))))}"/>'

    param_vrs = [p.vr for p in m.params]
    everything = [s.name for s in m.states] + [u.name for u in m.inputs]

    def init_deps(names) -> list[int]:
        base = everything if m.discrete else names
        return [name_to_vr[n] for n in base] + param_vrs

    out.append("  <ModelStructure>")
    for y in sorted(m.outputs, key=lambda y: y.vr):
        out.append(unknown("Output", y.vr, [name_to_vr[n] for n in y.deps]))
    for s, d in zip(m.states, m.ders, strict=True):
        out.append(unknown("ContinuousStateDerivative", d.vr, [name_to_vr[n] for n in s.deps]))
    initial = [(y.vr, y.deps) for y in own_outputs]
    initial += [(d.vr, s.deps) for s, d in zip(m.states, m.ders, strict=True)]
    for vr, deps in sorted(initial, key=lambda e: e[0]):
        out.append(unknown("InitialUnknown", vr, init_deps(deps)))
    for vr in ind_vrs:
        out.append(unknown("EventIndicator", vr, None))
    out.append("  </ModelStructure>")
    out.append("</fmiModelDescription>")
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------------------------------
# compile and zip
# --------------------------------------------------------------------------------------------------


def _unique(path: Path) -> Path:
    """A temporary sibling of path, unique per process and thread (parallel builds)."""
    return path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")


def _write_if_changed(path: Path, text: str) -> None:
    """Atomic write that keeps the file (and its mtime) if the content is unchanged."""
    if not path.exists() or path.read_text() != text:
        tmp = _unique(path)
        tmp.write_text(text)
        tmp.replace(path)


def _gcc(args: list[str], what: str, cwd: Path | None = None) -> None:
    proc = subprocess.run([os.environ.get("CC", "gcc"), *args], capture_output=True, text=True, cwd=cwd)
    if proc.returncode != 0:
        raise BuildError(f"{what}: compilation failed:\n{proc.stderr}")
    if proc.stderr.strip():
        print(f"[{what}] compiler warnings:\n{proc.stderr}", file=sys.stderr)


def compile_shared_objects(folder: Path, out_dir: Path) -> list[Path]:
    """Compile model.c and the runtime once for a model folder: every variant links the same
    objects with its own model_meta.c (per-variant constants), which keeps the build fast."""
    base = load_model(folder, None)
    gen = out_dir / ".gen" / f"{base.name}.shared"
    gen.mkdir(parents=True, exist_ok=True)
    _write_if_changed(gen / "model_data.h", gen_data_header(base))
    _write_if_changed(gen / "model_config.h", gen_config_header(base))
    sources = [folder / "model.c", *(RUNTIME_DIR / f for f in RUNTIME_SOURCES)]
    tmp = _unique(gen / "obj")
    tmp.mkdir()
    _gcc([*CFLAGS, "-c", f"-ffile-prefix-map={FMUS_DIR}=fmus", f"-ffile-prefix-map={gen}=gen",
          f"-I{gen}", f"-I{RUNTIME_DIR}", *map(str, sources)], base.name, cwd=tmp)
    objects = []
    for src in sources:
        obj = gen / f"{src.stem}.o"
        (tmp / f"{src.stem}.o").replace(obj)
        objects.append(obj)
    tmp.rmdir()
    return objects


TAPE_KEEP = ("fmus_tape_model_derivatives", "fmus_tape_model_outputs")  # model_api.h, FMUS_DUAL_TAPE
FMI3_EXPORTS = "{ global: fmi3*; local: *; };\n"  # the FMI 3 binary exports the fmi3 functions only


def compile_fmi3_objects(folder: Path, out_dir: Path) -> list[Path]:
    """The objects an FMI 3 binary needs on top of compile_shared_objects': the fmi3 interface,
    the adjoint and the reverse-mode copy of model.c (-DFMUS_DUAL_TAPE: model_derivatives and
    model_outputs become fmus_tape_model_*, every other global symbol of that copy is made
    local with objcopy, so that it cannot clash with the forward-mode model.c)."""
    base = load_model(folder, None)
    gen = out_dir / ".gen" / f"{base.name}.shared"  # headers written by compile_shared_objects
    inc = [f"-ffile-prefix-map={FMUS_DIR}=fmus", f"-ffile-prefix-map={gen}=gen", f"-I{gen}", f"-I{RUNTIME_DIR}"]
    tmp = _unique(gen / "obj3")
    tmp.mkdir()
    jobs = [(RUNTIME_DIR / s, s.replace(".c", ".o"), []) for s in FMI3_SOURCES]
    jobs += [(RUNTIME_DIR / s, s.replace(".c", ".o"), ["-DFMUS_DUAL_TAPE"]) for s in FMI3_TAPE_SOURCES]
    jobs.append((folder / "model.c", "model_tape.o", ["-DFMUS_DUAL_TAPE"]))
    objects = []
    for src, obj, extra in jobs:
        _gcc([*CFLAGS, *extra, "-c", *inc, "-o", str(tmp / obj), str(src)], f"{base.name} (FMI 3)", cwd=tmp)
        if obj == "model_tape.o":
            proc = subprocess.run([os.environ.get("OBJCOPY", "objcopy"),
                                   *(f"--keep-global-symbol={s}" for s in TAPE_KEEP), str(tmp / obj)],
                                  capture_output=True, text=True)
            if proc.returncode != 0:
                raise BuildError(f"{base.name}: objcopy failed:\n{proc.stderr}")
        (tmp / obj).replace(gen / obj)
        objects.append(gen / obj)
    tmp.rmdir()
    return objects


def _zip_fmu(fmu: Path, files: list[tuple[str, bytes]]) -> None:
    tmp = _unique(fmu)
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for arcname, payload in files:
            info = zipfile.ZipInfo(arcname, date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, payload)
    tmp.replace(fmu)


def build_one3(folder: Path, variant: str | None, out_dir: Path, objects: list[Path],
               objects3: list[Path]) -> Path:
    """Build the FMI 3.0 FMU out_dir/fmi3/<Name>.fmu of one model or variant from the folder's
    shared objects (compile_shared_objects) and FMI 3 objects (compile_fmi3_objects)."""
    m = load_model(folder, variant)
    gen = out_dir / ".gen" / "fmi3" / m.name
    gen.mkdir(parents=True, exist_ok=True)
    shared = objects[0].parent
    _write_if_changed(gen / "model_meta.c", gen_meta_source(m, fmi3=True))
    _write_if_changed(gen / "exports.map", FMI3_EXPORTS)
    md = gen_model_description3(m)
    _write_if_changed(gen / "modelDescription.xml", md)
    meta_obj = _unique(gen / "model_meta.o")
    _gcc([*CFLAGS, "-c", f"-ffile-prefix-map={gen}=gen", f"-I{shared}", f"-I{RUNTIME_DIR}",
          "-o", str(meta_obj), str(gen / "model_meta.c")], f"{m.name} (FMI 3)")
    so = _unique(gen / f"{m.name}.so")
    _gcc([*LDFLAGS, f"-Wl,--version-script={gen / 'exports.map'}", "-o", str(so), *map(str, objects),
          *map(str, objects3), str(meta_obj), "-lm"], f"{m.name} (FMI 3)")
    meta_obj.unlink()
    fmu = out_dir / "fmi3" / f"{m.name}.fmu"
    fmu.parent.mkdir(exist_ok=True)
    _zip_fmu(fmu, [("modelDescription.xml", md.encode()),
                   (f"binaries/x86_64-linux/{m.name}.so", so.read_bytes())])
    so.replace(gen / f"{m.name}.so")
    return fmu


def build_one(folder: Path, variant: str | None, out_dir: Path, objects: list[Path] | None = None) -> Path:
    """Build one FMU (the model or one of its variants).  ``objects`` are the folder's
    compiled model.c and runtime (compile_shared_objects), compiled here if not given."""
    m = load_model(folder, variant)
    if objects is None:
        objects = compile_shared_objects(folder, out_dir)
    gen = out_dir / ".gen" / m.name
    gen.mkdir(parents=True, exist_ok=True)
    shared = objects[0].parent
    _write_if_changed(gen / "model_meta.c", gen_meta_source(m))
    md = gen_model_description(m)
    _write_if_changed(gen / "modelDescription.xml", md)

    meta_obj = _unique(gen / "model_meta.o")
    _gcc([*CFLAGS, "-c", f"-ffile-prefix-map={gen}=gen", f"-I{shared}", f"-I{RUNTIME_DIR}",
          "-o", str(meta_obj), str(gen / "model_meta.c")], m.name)
    so = _unique(gen / f"{m.name}.so")
    _gcc([*LDFLAGS, "-o", str(so), *map(str, objects), str(meta_obj), "-lm"], m.name)
    meta_obj.unlink()

    fmu = out_dir / f"{m.name}.fmu"
    _zip_fmu(fmu, [("modelDescription.xml", md.encode()), (f"binaries/linux64/{m.name}.so", so.read_bytes())])
    so.replace(gen / f"{m.name}.so")  # kept for inspection (nm -D, gdb)
    return fmu


def _build_folder(folder: Path, variants: list[str | None], out_dir: Path, versions: tuple[str, ...]
                  ) -> dict[str, list[Path]]:
    objects = compile_shared_objects(folder, out_dir)
    built = {}
    own = fmi_versions(folder)
    if "2" in versions and "2" in own:
        built["2"] = [build_one(folder, v, out_dir, objects) for v in variants]
    if "3" in versions and "3" in own:
        objects3 = compile_fmi3_objects(folder, out_dir)
        built["3"] = [build_one3(folder, v, out_dir, objects, objects3) for v in variants]
    return built


def build_all(out_dir: Path | str = DEFAULT_OUT, names: list[str] | None = None,
              versions: tuple[str, ...] = ("2",)) -> list[Path]:
    """Build the named FMUs (model folders or variant names; default: all) into out_dir, as
    FMI 2.0 (out_dir/<Name>.fmu) and/or FMI 3.0 (out_dir/fmi3/<Name>.fmu): versions "2", "3".
    Returns the .fmu paths in a stable order (all FMI 2 ones, then all FMI 3 ones).  Raises
    BuildError on failure."""
    versions = tuple(str(v).split(".")[0] for v in versions)
    if not versions or set(versions) - {"2", "3"}:
        raise BuildError(f"versions {versions!r}: expected some of '2', '3'")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    targets = all_targets()
    folders = discover_models()
    chosen: dict[str, tuple[Path, str | None]] = {}
    for n in names or list(targets):
        if n in folders:  # a folder name: the model and all its variants
            chosen.update({k: v for k, v in targets.items() if v[0] == folders[n]})
        elif n in targets:
            chosen[n] = targets[n]
        else:
            raise BuildError(f"unknown model or variant {n!r}; known: {', '.join(sorted(targets))}")
    by_folder: dict[Path, list[str | None]] = {}
    for folder, variant in chosen.values():
        by_folder.setdefault(folder, []).append(variant)
    # the biggest folders first, so that two workers finish together
    order = sorted(by_folder, key=lambda f: -len(by_folder[f]))
    with ThreadPoolExecutor(max_workers=max(1, os.cpu_count() or 1)) as pool:
        futures = {f: pool.submit(_build_folder, f, by_folder[f], out_dir, versions) for f in order}
        built = {f: fut.result() for f, fut in futures.items()}
    result = []
    for ver in ("2", "3"):
        if ver in versions:
            paths = {(f, v): p for f in by_folder if ver in built[f]
                     for v, p in zip(by_folder[f], built[f][ver], strict=True)}
            result += [paths[key] for key in chosen.values() if key in paths]
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default fmus/build)")
    ap.add_argument("--clean", action="store_true", help="remove the output folder first")
    ap.add_argument("--fmi", default="2,3", help="FMI versions to build: 2, 3 or 2,3 (default)")
    ap.add_argument("names", nargs="*", help="model folders or variant names (default: all)")
    args = ap.parse_args(argv)
    if args.clean and args.out.exists():
        shutil.rmtree(args.out)
    try:
        for path in build_all(args.out, args.names or None, tuple(args.fmi.split(","))):
            print(path)
    except BuildError as e:
        print(f"build failed: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
