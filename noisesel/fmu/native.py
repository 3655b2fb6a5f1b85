"""Export one follower's controller as a native FMI 2.0 co-simulation FMU.

The FMU's code is the compiled core (``noisesel/native/engine.hpp``) behind
the FMI C API (``fmu/native/noisesel_fmu.cpp``), built with the package as
``noisesel/native/libnoisesel_fmu.so``.  The importer needs no Python.

Archive layout::

    modelDescription.xml
    binaries/linux64/<id>.so      the library, renamed to the model identifier
    binaries/linux64/lib*.so*     the non-system libraries it needs (Pinocchio, boost), found via $ORIGIN
    resources/model.txt           Pinocchio's text serialization of the reduced robot model
    resources/engine.txt          the core's EngineConfig for this agent, written by the core itself
    resources/follower.txt        the FMU's own settings: the agent, its neighbours, its variables and
                                  tunable parameters (each names the engine key it sets)
    resources/config.toml, *.urdf the scenario and the robot, for people

The variable names come from :mod:`noisesel.signals`, the tunable parameters
from each component's declared fields (``Component.fmu_parameters``).  A
parameter's name is its TOML path, which is also the key of the engine setting
it changes; a declared field that is not a key of the core's ``EngineConfig``
is an export error, never a parameter without effect.  The library validates
the tuned values with the core's own rules (``EngineConfig::problems``).
"""

from __future__ import annotations

import datetime
import functools
import hashlib
import re
import shutil
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from noisesel import signals as S
from noisesel._version import __version__
from noisesel.errors import ConfigError, Problem

__all__ = ["library", "bundled_libraries", "unsupported", "export_native", "model_description", "write_fmu",
           "people_resources", "content_guid", "fmi_version", "fmi3_arrays", "fmi3_settings", "model_description3",
           "SETTINGS_FORMAT", "FMI_VERSIONS"]

#: the "format" line of resources/follower.txt, plant.txt and leader.txt (kSettingsFormat in fmu/native/fmu.hpp)
SETTINGS_FORMAT = 2
#: the FMI versions the native library serves (one library: fmi2.cpp and fmi3.cpp over the same instance code)
FMI_VERSIONS = (2, 3)
LIBRARY_NAME = "libnoisesel_fmu.so"
#: the libraries every glibc Linux importer has (never bundled): the C and C++ runtimes
_SYSTEM_LIBS = ("libc.so", "libm.so", "libdl.so", "librt.so", "libpthread.so", "libstdc++.so", "libgcc_s.so",
                "ld-linux")


def library() -> Path:
    """The native FMU's library, built with the package."""
    from noisesel.sim import native as engine

    # next to the extension module (an editable install keeps both outside the source tree)
    where = Path(engine._native.__file__).parent if engine.available() else Path(__file__).parent / "native"
    path = where / LIBRARY_NAME
    if not path.is_file():
        raise ConfigError(Problem("--backend", f"the native FMU library {LIBRARY_NAME} is not built; reinstall "
                                  "noisesel (pip install .) or export with --backend python"))
    return path


def _dynamic(path: Path) -> tuple[list[str], list[str]]:
    """``(DT_NEEDED, DT_RUNPATH or DT_RPATH)`` of a shared library (pyelftools)."""
    from elftools.elf.dynamic import DynamicSection
    from elftools.elf.elffile import ELFFile

    needed, runpath = [], []
    with open(path, "rb") as fh:
        for section in ELFFile(fh).iter_sections():
            if isinstance(section, DynamicSection):
                for tag in section.iter_tags():
                    if tag.entry.d_tag == "DT_NEEDED":
                        needed.append(tag.needed)
                    elif tag.entry.d_tag in ("DT_RUNPATH", "DT_RPATH"):
                        runpath += (tag.runpath if tag.entry.d_tag == "DT_RUNPATH" else tag.rpath).split(":")
    return needed, runpath


def bundled_libraries(lib: Path) -> list[Path]:
    """The non-system shared libraries ``lib`` loads (see :func:`_bundled`), walked once per library file."""
    st = lib.stat()
    return list(_bundled(str(lib), st.st_size, st.st_mtime_ns))


@functools.lru_cache(maxsize=8)
def _bundled(lib_path: str, size: int, mtime_ns: int) -> tuple[Path, ...]:
    """The non-system shared libraries ``lib`` loads, which the FMU must carry.

    Every needed library but the C and C++ runtimes (:data:`_SYSTEM_LIBS`) is bundled, found
    as the loader finds it: in the ``RUNPATH`` of the library that needs it (``$ORIGIN``
    expanded), and its own needs are followed.  A library that is needed but not found there
    is an export error, never an FMU that fails to load elsewhere.
    """
    lib = Path(lib_path)
    found: dict[str, Path] = {}
    todo = [lib]
    while todo:
        cur = todo.pop()
        needed, runpath = _dynamic(cur)
        dirs = [Path(d.replace("$ORIGIN", str(cur.parent)).replace("${ORIGIN}", str(cur.parent)))
                for d in runpath if d]
        for name in needed:
            if name in found or name.startswith(_SYSTEM_LIBS):
                continue
            hit = next((d / name for d in dirs if (d / name).is_file()), None)
            if hit is None:
                raise ConfigError(Problem("--backend", f"{cur.name} needs {name}, which is not in its RUNPATH "
                                          f"({', '.join(map(str, dirs)) or 'none'}); reinstall noisesel"))
            found[name] = hit
            todo.append(hit)
    return tuple(found[k] for k in sorted(found))


def unsupported(cfg, robot) -> Optional[str]:
    """Why a config's controller cannot be a native FMU, or ``None`` when it can (the native engine's rule)."""
    from noisesel.config.build import build_context
    from noisesel.sim.native import unsupported_config

    return unsupported_config(cfg, build_context(cfg, robot))


# ---------------------------------------------------------------- variables
@dataclass
class _Var:
    name: str
    causality: str          # input | output | parameter
    description: str
    unit: Optional[str] = None
    group: str = ""         # the library's array (y, leader, nbr, tau, msg, est, sel) or "param"
    offset: int = 0
    start: Optional[float] = None
    integer: bool = False


def _variables(cfg, agent: int, m: int, p: int, neighbors: list[int]) -> list[_Var]:
    """Every FMU variable, in value-reference order (the library's arrays and offsets)."""
    from noisesel.components.registry import GROUPS

    n, i = len(cfg.graph.leader), agent - 1
    out: list[_Var] = []
    units_y = ["rad"] * m + ["rad/s"] * (p - m)
    out += [_Var(S.y(k), "input", f"follower {agent}'s measurement [q; qd], component {k + 1}", units_y[k], "y", k,
                 0.0) for k in range(p)]
    for s, sig in enumerate(S.LEADER):
        out += [_Var(S.leader(sig.name, k), "input", f"{sig.description}, joint {k + 1}", sig.unit, "leader",
                     s * m + k, 0.0) for k in range(m)]
    for r, j in enumerate(neighbors):
        for s, sig in enumerate(S.MESSAGE):
            out += [_Var(S.neighbor(j, sig.name, k), "input", f"neighbour {j}'s transmitted {sig.description}, "
                         f"joint {k + 1}", sig.unit, "nbr", (r * len(S.MESSAGE) + s) * m + k, 0.0)
                    for k in range(m)]
    out += [_Var(S.tau(k), "output", f"follower {agent}'s joint torque, joint {k + 1}", "N.m", "tau", k, 0.0)
            for k in range(m)]
    for s, sig in enumerate(S.MESSAGE):
        out += [_Var(S.message(sig.name, k), "output", f"transmitted {sig.description}, joint {k + 1}", sig.unit,
                     "msg", s * m + k, 0.0) for k in range(m)]
    for s, sig in enumerate(S.ESTIMATE):
        out += [_Var(S.estimate(sig.name, k), "output", f"{sig.description}, joint {k + 1}", sig.unit, "est",
                     s * m + k, 0.0) for k in range(m)]
    for r, j in enumerate(neighbors):
        out += [_Var(S.selection(j, k), "output", f"selection weight of neighbour {j} (eq. 16), joint {k + 1}", "1",
                     "sel", r * m + k, 1.0) for k in range(m)]
    # tunable parameters: every component's declared fields, then the leader link
    for section in GROUPS:
        comp = getattr(cfg, section)
        for tun in comp.fmu_parameters():
            full = comp.parameter_array(tun.path, n, m)
            vals = np.atleast_1d(np.array(full[i] if tun.per == "agent" else full, dtype=float))
            names = ([S.parameter(section, tun.path, k) for k in range(m)] if tun.per == "joint"
                     else [S.parameter(section, tun.path)])
            out += [_Var(nm, "parameter", tun.description, tun.unit, "param", 0, float(v), tun.integer)
                    for nm, v in zip(names, vals)]
    out.append(_Var(S.parameter("graph", "leader"), "parameter", f"leader link b_{agent}", "1", "param", 0,
                    float(cfg.graph.leader[i])))
    return out


def _check_tunables(variables: list[_Var]) -> None:
    """Every declared parameter must set a setting of the core (its name, without a joint index)."""
    from noisesel.sim.native import _native

    keys = set(_native.EngineConfig.keys())
    missing = sorted({_engine_key(v.name) for v in variables if v.causality == "parameter"} - keys)
    if missing:
        raise ConfigError(Problem("--backend", "the native FMU has no rule for the tunable parameter(s) "
                                  f"{', '.join(missing)}; export with --backend python"))


def _engine_key(name: str) -> str:
    """The engine setting an FMU parameter sets: its name without a joint index."""
    return name.split("[")[0]


# ---------------------------------------------------------------- resources/follower.txt
def _num(x) -> str:
    return repr(float(x))


def engine_text(cfg, robot, agent: int) -> str:
    """Follower ``agent``'s (1-based) ``resources/engine.txt``: the core's EngineConfig, in the core's own
    text form (the library reads it with the same visitor)."""
    from noisesel.config.build import build_context, build_graph
    from noisesel.sim.native import _native, engine_config

    ctx = build_context(cfg, robot, receivers=[agent - 1])
    return _native.EngineConfig(engine_config(cfg, ctx, build_graph(cfg))).to_text()


def _settings(agent: int, m: int, variables: list[_Var], neighbors: list[int], guid: str,
              feedthrough: bool = True, extra: Optional[list[str]] = None) -> str:
    """The FMU's own settings (resources/follower.txt; read_settings in fmu/native/resources.cpp)."""
    lines = [f"# noisesel {__version__}: follower {agent}'s native FMU (docs/fmu.md); its engine: engine.txt",
             f"format {SETTINGS_FORMAT}", f"guid {guid}", f"agent {agent}", f"m {m}",
             # 0: the outputs are those of the last doStep (a generic master)
             f"io.feedthrough {int(feedthrough)}", " ".join(["neighbors"] + [str(j) for j in neighbors])]
    for vr, v in enumerate(variables):
        if v.causality == "parameter":
            lines.append(f"param {vr} {int(v.integer)} {_num(v.start)} {v.name} {_engine_key(v.name)}")
        else:
            lines.append(f"var {vr} {v.group} {v.offset} {v.name}")
    return "\n".join(lines + list(extra or [])) + "\n"


# ---------------------------------------------------------------- modelDescription.xml
def _timing(causality: str, calculated: bool) -> dict:
    """A variable's variability and initial, FMI 2 and 3 alike."""
    if causality == "parameter":
        return {"variability": "fixed", "initial": "exact"}
    if calculated:
        return {"variability": "discrete", "initial": "calculated"}
    if causality == "output":
        # before the first communication point the outputs are their start values (0, Ω = 1):
        # the engine starts at exitInitializationMode, with the first measurement
        return {"variability": "discrete", "initial": "exact"}
    return {"variability": "discrete"}


def _header(root, cfg, units) -> None:
    """The unit definitions, log categories and default experiment of a native FMU's model description."""
    from noisesel.units import base_units

    if units:
        ud = ET.SubElement(root, "UnitDefinitions")
        for u in units:
            ET.SubElement(ET.SubElement(ud, "Unit", name=u), "BaseUnit",
                          {k: str(e) for k, e in base_units(u).items()})
    cats = ET.SubElement(root, "LogCategories")
    for name, text in (("logStatusError", "errors: bad inputs, parameters and states, numerical failures"),
                       ("logStatusWarning", "warnings: covariance repairs"), ("logAll", "everything")):
        ET.SubElement(cats, "Category", name=name, description=text)
    h = float(cfg.noise.sensor_period)
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime=_num(cfg.simulation.duration),
                  stepSize=_num(h))


def model_description(cfg, ident: str, guid: str, description: str, variables: list[_Var], *,
                      feedthrough: bool = True, can_save_state: bool = True) -> bytes:
    """The modelDescription.xml of a native FMU (a follower, or a plant or leader of noisesel.fmu.ssp).

    ``feedthrough``: whether outputs depend on the inputs at the same communication point (a
    follower's do; without, its outputs are those of the last doStep, as the plant's and the leader's).
    """
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": ident, "guid": guid, "description": description,
        "author": "noisesel", "version": __version__, "generationTool": f"noisesel {__version__}",
        "generationDateAndTime": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "variableNamingConvention": "structured", "numberOfEventIndicators": "0"})
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": ident, "needsExecutionTool": "false", "canHandleVariableCommunicationStepSize": "false",
        "canInterpolateInputs": "false", "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "true",
        "canGetAndSetFMUstate": str(can_save_state).lower(), "canSerializeFMUstate": str(can_save_state).lower(),
        "providesDirectionalDerivative": "false"})
    _header(root, cfg, sorted({v.unit for v in variables if v.unit}))
    mv = ET.SubElement(root, "ModelVariables")

    def calculated(v) -> bool:
        # without feedthrough, a follower's message and estimate before the first step are the filter's
        # start at the y set in initialization mode (the torque and the selection stay at their starts)
        return not feedthrough and v.causality == "output" and S.after_update(v.name)

    for vr, v in enumerate(variables):
        attrib = {"name": v.name, "valueReference": str(vr), "description": v.description, "causality": v.causality,
                  **_timing(v.causality, calculated(v))}
        sv = ET.SubElement(mv, "ScalarVariable", attrib)
        typ = {}
        if v.unit and not v.integer:
            typ["unit"] = v.unit
        if v.start is not None and not calculated(v):
            typ["start"] = str(int(v.start)) if v.integer else _num(v.start)
        ET.SubElement(sv, "Integer" if v.integer else "Real", typ)
    # structure: messages and estimates depend on y; torque and selection on every input
    index = {v.name: idx for idx, v in enumerate(variables, start=1)}
    y_in = [index[v.name] for v in variables if v.causality == "input" and S.is_measurement(v.name)]
    all_in = [index[v.name] for v in variables if v.causality == "input"]
    ms = ET.SubElement(root, "ModelStructure")
    outputs = ET.SubElement(ms, "Outputs")
    for v in variables:
        if v.causality != "output":
            continue
        deps = [] if not feedthrough else y_in if S.after_update(v.name) else all_in
        ET.SubElement(outputs, "Unknown", {"index": str(index[v.name]), "dependencies": " ".join(map(str, deps)),
                                           "dependenciesKind": " ".join(["dependent"] * len(deps))})
    initial = [v for v in variables if calculated(v)]  # the others have initial="exact"
    if initial:
        unknowns = ET.SubElement(ms, "InitialUnknowns")
        for v in initial:
            ET.SubElement(unknowns, "Unknown", {"index": str(index[v.name]), "dependencies": " ".join(map(str, y_in)),
                                                "dependenciesKind": " ".join(["dependent"] * len(y_in))})
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


# ---------------------------------------------------------------- FMI 3.0
def fmi_version(value) -> int:
    """``--fmi``: 2 (the default) or 3; anything else is an error naming the option."""
    try:
        v = int(str(value).strip().removesuffix(".0"))
    except ValueError:
        v = None
    if v not in FMI_VERSIONS:
        raise ConfigError(Problem("--fmi", f"{value!r} is not an FMI version this FMU serves; use 2 or 3"))
    return v


@dataclass
class _Array:
    """An FMI 3 variable: the scalars ``first`` … ``first + count - 1`` of the FMI 2 list, one name."""
    name: str
    causality: str
    description: str
    unit: Optional[str]
    first: int
    count: int
    starts: list
    integer: bool
    dim: Optional[str]       # the structural parameter of its dimension ("m" or "p"), or None: a scalar


_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


def fmi3_arrays(variables: list[_Var], dims: dict[str, int]) -> list[_Array]:
    """The FMI 3 variables of a native FMU's scalar ones: each run of ``name[1]`` … ``name[n]`` becomes the
    array ``name`` of dimension ``p`` (the measurement ``y``) or ``m`` (every per-joint signal and parameter),
    the others stay scalars.  A name FMI 3's structured convention cannot hold, or a run that is not a whole
    array, is refused, naming the variable (export it with ``--fmi 2``)."""
    out: list[_Array] = []
    i = 0
    while i < len(variables):
        v = variables[i]
        base, bracket, _ = v.name.partition("[")
        j = i + 1
        if bracket:
            while j < len(variables) and variables[j].name.partition("[")[0] == base and \
                    variables[j].causality == v.causality:
                j += 1
        run = variables[i:j]
        if not _NAME.match(base):
            raise ConfigError(Problem("--fmi", f"FMU variable {v.name!r} has no FMI 3 structured name; export "
                                      "with --fmi 2"))
        dim = ("p" if base == "y" else "m") if bracket else None
        if bracket and ([w.name for w in run] != [f"{base}[{k + 1}]" for k in range(len(run))]
                        or len(run) != dims.get(dim)):
            raise ConfigError(Problem("--fmi", f"FMU variables {base}[...] are not one array of {dim} = "
                                      f"{dims.get(dim)} elements, which FMI 3 needs; export with --fmi 2"))
        units = {w.unit for w in run}
        desc = re.sub(r", (joint|component) 1$", "", v.description)
        out.append(_Array(base, v.causality, desc if len(run) > 1 else v.description,
                          units.pop() if len(units) == 1 else None, i, len(run), [w.start for w in run],
                          v.integer, dim))
        i = j
    return out


def fmi3_settings(arrays: list[_Array], dims: dict[str, int]) -> tuple[list[str], dict[str, int]]:
    """The settings lines of the FMI 3 variables (``structural``, ``array`` and ``independent``,
    fmu/native/resources.cpp) and the value reference of each structural parameter: the dimensions first (0, 1),
    then the arrays, then the time."""
    lines, vr_of = [], {}
    for vr, (name, value) in enumerate(dims.items()):
        lines.append(f"structural {vr} {name} {value}")
        vr_of[name] = vr
    lines += [f"array {len(dims) + k} {a.first} {a.count} {a.name}" for k, a in enumerate(arrays)]
    lines.append(f"independent {len(dims) + len(arrays)} time")
    return lines, vr_of


def model_description3(cfg, ident: str, token: str, description: str, arrays: list[_Array], dims: dict[str, int], *,
                       feedthrough: bool = True, can_save_state: bool = True) -> bytes:
    """The FMI 3.0 modelDescription.xml of a native FMU: the FMI 2 one's variables as arrays whose dimensions are
    the structural parameters m (joints) and p (measured channels), the same structure and start values."""
    _, vr_of = fmi3_settings(arrays, dims)
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": ident, "instantiationToken": token, "description": description,
        "author": "noisesel", "version": __version__, "generationTool": f"noisesel {__version__}",
        "generationDateAndTime": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "variableNamingConvention": "structured"})
    h = float(cfg.noise.sensor_period)
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": ident, "needsExecutionTool": "false", "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUState": str(can_save_state).lower(), "canSerializeFMUState": str(can_save_state).lower(),
        "providesDirectionalDerivatives": "false", "providesAdjointDerivatives": "false",
        "canHandleVariableCommunicationStepSize": "false", "fixedInternalStepSize": _num(h),
        "maxOutputDerivativeOrder": "0", "providesIntermediateUpdate": "false", "mightReturnEarlyFromDoStep": "false",
        "canReturnEarly": "false", "hasEventMode": "false"})
    _header(root, cfg, sorted({a.unit for a in arrays if a.unit} | {"s"}))
    mv = ET.SubElement(root, "ModelVariables")
    dim_text = {"m": "the joints of the robot model (fixed by the export)",
                "p": "the measured channels: m (positions) or 2m (positions and velocities)"}
    for name, value in dims.items():
        ET.SubElement(mv, "UInt64", {"name": name, "valueReference": str(vr_of[name]), "description": dim_text[name],
                                     "causality": "structuralParameter", "variability": "fixed", "start": str(value)})

    def calculated(a) -> bool:
        return not feedthrough and a.causality == "output" and S.after_update(a.name)

    vr3 = {a.name: len(dims) + k for k, a in enumerate(arrays)}
    ET.SubElement(mv, "Float64", {"name": "time", "valueReference": str(len(dims) + len(arrays)),
                                  "description": "simulation time", "causality": "independent",
                                  "variability": "continuous", "unit": "s"})
    for a in arrays:
        attrib = {"name": a.name, "valueReference": str(vr3[a.name]), "description": a.description,
                  "causality": a.causality, **_timing(a.causality, calculated(a))}
        if a.unit and not a.integer:
            attrib["unit"] = a.unit
        if not calculated(a) and all(x is not None for x in a.starts):
            attrib["start"] = " ".join(str(int(x)) if a.integer else _num(x) for x in a.starts)
        el = ET.SubElement(mv, "Int32" if a.integer else "Float64", attrib)
        if a.dim is not None:
            ET.SubElement(el, "Dimension", valueReference=str(vr_of[a.dim]))
    y_in = [vr3[a.name] for a in arrays if a.causality == "input" and a.name == "y"]
    all_in = [vr3[a.name] for a in arrays if a.causality == "input"]
    ms = ET.SubElement(root, "ModelStructure")
    for a in arrays:
        if a.causality != "output":
            continue
        deps = [] if not feedthrough else y_in if S.after_update(a.name) else all_in
        ET.SubElement(ms, "Output", {"valueReference": str(vr3[a.name]), "dependencies": " ".join(map(str, deps)),
                                     "dependenciesKind": " ".join(["dependent"] * len(deps))})
    for a in arrays:
        if calculated(a):
            ET.SubElement(ms, "InitialUnknown", {"valueReference": str(vr3[a.name]),
                                                 "dependencies": " ".join(map(str, y_in)),
                                                 "dependenciesKind": " ".join(["dependent"] * len(y_in))})
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


# ---------------------------------------------------------------- the archive
def export_native(cfg, agent: int, dest: Path, *, feedthrough: bool = True, fmi: int = 2) -> Path:
    """Write follower ``agent``'s (1-based) native FMU to ``dest`` (a ``.fmu`` path); returns it.

    ``feedthrough=False``: the FMU for a generic master (``noisesel export-ssp``), whose outputs are
    those the last doStep computed (see ``fmu/native/fmu.hpp``).  ``fmi``: 2, or 3 (array variables
    whose dimensions are the structural parameters m and p; the same library and resources).
    """
    from noisesel.config.build import follower_model, load_robot
    from noisesel.fmu.units import neighbors_of

    robot = follower_model(cfg, load_robot(cfg))  # a follower carries its own (possibly mismatched) model
    why = unsupported(cfg, robot)
    if why is not None:
        raise ConfigError(Problem("--backend", f"a native FMU cannot run this config: {why}; export with "
                                  "--backend python"))
    library()
    ident = f"noisesel_follower{agent}"   # a C identifier, whatever the file is called
    m = robot.nv
    neighbors = neighbors_of(cfg, agent)
    p = 2 * m if cfg.estimator.ukf.measure == "full" else m
    variables = _variables(cfg, agent, m, p, neighbors)
    _check_tunables(variables)
    model_text = robot.model.saveToString()
    engine = engine_text(cfg, robot, agent)
    dims = {"m": m, "p": p}
    arrays = fmi3_arrays(variables, dims) if fmi_version(fmi) == 3 else []
    extra = fmi3_settings(arrays, dims)[0] if arrays else []
    # a GUID from the content: the same export gives the same FMU identity
    provisional = _settings(agent, m, variables, neighbors, "-", feedthrough, extra)
    guid = content_guid(provisional, engine, model_text, ident)
    settings = _settings(agent, m, variables, neighbors, guid, feedthrough, extra)
    description = (f"noisesel follower {agent}: CD-UKF, online noise estimation, neighbour selection and "
                   "sliding-mode control (native)")
    if fmi == 3:
        md = model_description3(cfg, ident, guid, description, arrays, dims, feedthrough=feedthrough)
    else:
        md = model_description(cfg, ident, guid, description, variables, feedthrough=feedthrough)
    return write_fmu(dest, ident, md, {"model.txt": model_text, "engine.txt": engine, "follower.txt": settings,
                                       **people_resources(cfg, robot)})


def content_guid(*parts: str) -> str:
    """A GUID from an FMU's content: the same export gives the same FMU identity."""
    digest = hashlib.sha256("".join(parts).encode()).hexdigest()
    return "{" + str(uuid.UUID(digest[:32])) + "}"


def people_resources(cfg, robot) -> dict:
    """``resources/config.toml`` and the robot's URDF: the scenario, for people (the library reads neither)."""
    import tomli_w

    from noisesel.config.schema import toml_safe

    data = cfg.model_dump(mode="json", exclude_none=True)
    urdf_name = Path(robot.source).name
    data["robot"]["urdf"] = urdf_name
    data["robot"].pop("name", None)
    data["simulation"]["variants"] = {}
    return {"config.toml": tomli_w.dumps(toml_safe(data)), urdf_name: Path(robot.source)}


#: archives written by this process, by a digest of everything in them but the model description's
#: date (:func:`_archive_key`): the same export again is a copy, not a second compression of its libraries
_ARCHIVES: dict[str, Path] = {}


def _archive_key(ident: str, lib: Path, resources: dict) -> str:
    h = hashlib.sha256(ident.encode())
    st = lib.stat()
    h.update(f"{lib}:{st.st_size}:{st.st_mtime_ns}".encode())
    for name in sorted(resources):
        content = resources[name]
        data = content.read_bytes() if isinstance(content, Path) else (
            content.encode() if isinstance(content, str) else bytes(content))
        h.update(name.encode() + b"\0" + hashlib.sha256(data).digest())
    return h.hexdigest()


def write_fmu(dest: Path, ident: str, model_description_xml: bytes, resources: dict) -> Path:
    """Write a native FMU archive to ``dest``: the library as ``ident``, the libraries it needs, and
    ``resources`` (name -> text, bytes or a file's Path).  Written to a temporary file first, so that
    nothing half-written is ever at ``dest``.  An archive this process already wrote with the same
    content is copied."""
    lib = library()
    dest.parent.mkdir(parents=True, exist_ok=True)
    key = _archive_key(ident, lib, resources)
    with tempfile.NamedTemporaryFile(dir=dest.parent, prefix=f".{dest.name}.", suffix=".tmp", delete=False) as tmpf:
        tmp = Path(tmpf.name)
    cached = _ARCHIVES.get(key)
    if cached is not None and cached.is_file():
        try:
            shutil.copyfile(cached, tmp)
            tmp.chmod(0o644)
            tmp.replace(dest)
        finally:
            tmp.unlink(missing_ok=True)
        return dest
    try:
        # the binaries' folder: FMI 2's platform name, or FMI 3's platform tuple
        binaries = "binaries/x86_64-linux" if b'fmiVersion="3.0"' in model_description_xml else "binaries/linux64"
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", model_description_xml)
            z.write(lib, f"{binaries}/{ident}.so")
            for dep in bundled_libraries(lib):
                z.write(dep, f"{binaries}/{dep.name}")
            for name, content in resources.items():
                if isinstance(content, Path):
                    z.write(content, f"resources/{name}")
                else:
                    z.writestr(f"resources/{name}", content)
        tmp.chmod(0o644)
        tmp.replace(dest)
    finally:
        tmp.unlink(missing_ok=True)
    _remember(key, dest)
    return dest


def _remember(key: str, dest: Path) -> None:
    """Keep a copy of a written archive for :func:`write_fmu` (in a folder of this process's, removed at exit)."""
    global _CACHE_DIR
    if _CACHE_DIR is None:
        import atexit

        _CACHE_DIR = Path(tempfile.mkdtemp(prefix="noisesel-fmus-"))
        atexit.register(shutil.rmtree, _CACHE_DIR, True)
    if len(_ARCHIVES) >= 64:  # bounded: the oldest goes
        old = _ARCHIVES.pop(next(iter(_ARCHIVES)))
        old.unlink(missing_ok=True)
    copy = _CACHE_DIR / f"{key}.fmu"
    try:
        shutil.copyfile(dest, copy)
    except OSError:
        return
    _ARCHIVES[key] = copy


_CACHE_DIR: Optional[Path] = None
