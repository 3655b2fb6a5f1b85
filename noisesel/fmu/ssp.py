"""The whole scenario as a co-simulation system: native FMUs of every part, wired in an SSP 1.0 file.

``noisesel export-ssp CONFIG --out FILE.ssp`` writes one archive that any SSP
tool can open, and ``noisesel cosim CONFIG --engine libcosim`` runs it in
libcosim (``libcosimpy``) with no Python inside the loop::

    SystemStructure.ssd            components, connectors, connections, parameters, the step
    resources/noisesel_leader.fmu  the leader's q0, q̇0, q̈0 at the communication points
    resources/noisesel_plant<i>.fmu      robot i: Pinocchio's ABA, integrated inside; τ in, q, q̇, y out
    resources/noisesel_follower<i>.fmu   follower i's controller, exported without feedthrough
    resources/config.toml          the scenario (for people)

Every part is the one native library (``fmu/native``).  What depends only on
time and the seed (the leader's reference, the measurement and process noise)
the plant and leader FMUs compute at each step with the core's functions of the
step (``noisesel/native/inputs.hpp``, ``streams.hpp``), as the in-process run
does: a system run draws the same numbers, for any duration, and the archive's
size does not depend on it.

A generic fixed-step master moves outputs to inputs once per communication
step, so every connection carries one step of delay.  The system therefore
reproduces the in-process run with ``simulation.exchange = "jacobi"``
(``docs/fmu.md``, "Systems"); the export sets it whatever the config says.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
import time
import warnings
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from noisesel import signals as S
from noisesel._version import __version__
from noisesel.errors import ConfigError, Problem

__all__ = ["system_config", "with_jacobi", "export_ssp", "validate_ssd", "run_libcosim", "SSD_NAMESPACES"]

SSD_NAMESPACES = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
#: the steps a system run takes beyond the duration: the followers' outputs of the last point are read
#: after one more doStep; and libcosimpy 0.0.6 drops the last sample of a time series it returns
EXTRA_POINTS = 2
LEADER, PLANT, FOLLOWER = "leader", "plant{}", "follower{}"


def system_config(cfg, variant: Optional[str] = None):
    """The config the system runs: variant ``variant`` of ``cfg`` with ``simulation.exchange = "jacobi"``.

    A config the system cannot reproduce is a :class:`ConfigError` naming the field.
    """
    from noisesel.config.build import build_context, follower_model, load_robot
    from noisesel.fmu.native import unsupported
    from noisesel.sim.scenario import _variant_config

    names = cfg.variant_names()
    if variant is None and names:
        variant = names[0]
    vcfg = _variant_config(cfg, variant or "base")
    if vcfg.simulation.message_delay:
        raise ConfigError(Problem("simulation.message_delay", f"= {vcfg.simulation.message_delay}: a system's "
                                  "connections carry exactly one step of delay (the master's exchange); export "
                                  "the SSP with message_delay = 0"))
    h = float(vcfg.noise.sensor_period)
    if abs(h * 1e9 - round(h * 1e9)) > 1e-6:
        raise ConfigError(Problem("noise.sensor_period", f"= {h!r} s is not a whole number of nanoseconds, the "
                                  "time resolution of libcosim's fixed-step master"))
    from noisesel.sim.native import STATE_FAULTS

    for i, f in enumerate(vcfg.faults):
        if f.kind in STATE_FAULTS:
            raise ConfigError(Problem(f"faults[{i}].kind", f"= {f.kind!r}: this fault acts on the state inside the "
                                      "loop, which the system's plant and follower FMUs do not model (sensor "
                                      "faults bias, drift and outliers are the plants' own); run it with "
                                      "noisesel run or noisesel cosim"))
    vcfg = with_jacobi(vcfg)
    robot = load_robot(vcfg)
    if not vcfg.leader.native_spec(build_context(vcfg, robot)):
        raise ConfigError(Problem("leader.kind", f"= {vcfg.leader.kind!r} has no native form (native_spec), which the "
                                  "system's leader FMU plays; run it with noisesel run or noisesel cosim"))
    why = unsupported(vcfg, follower_model(vcfg, robot))
    if why is not None:
        section = why.split()[0]
        field = section if section in ("estimator", "selection", "controller") else "simulation.engine"
        raise ConfigError(Problem(field, f"the system is made of native FMUs, and {why}"))
    return vcfg, variant or "base"


def with_jacobi(cfg):
    """``cfg`` with ``simulation.exchange = "jacobi"`` (itself when it has it)."""
    from noisesel.config.loading import validate

    if cfg.simulation.exchange == "jacobi":
        return cfg
    data = cfg.model_dump(mode="python")
    data["simulation"]["exchange"] = "jacobi"
    return validate(data, source=getattr(cfg, "_source", None))


# ---------------------------------------------------------------- the plant and leader FMUs
def _settings_text(title: str, guid: str, entries: list[tuple[str, object]], variables, more=()) -> str:
    from noisesel.fmu.native import SETTINGS_FORMAT, _num

    lines = [f"# noisesel {__version__}: {title} (docs/fmu.md, Systems)", f"format {SETTINGS_FORMAT}",
             f"guid {guid}"]
    for key, value in entries:
        flat = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
        lines.append(" ".join([key] + [_num(x) for x in flat]))
    lines += [f"var {vr} {v.group} {v.offset} {v.name}" for vr, v in enumerate(variables)]
    return "\n".join(lines + list(more)) + "\n"


def _part_fmu(cfg, dest: Path, ident: str, description: str, settings_name: str, entries, variables,
              extra: dict, dims: dict, fmi: int = 2) -> Path:
    """A plant or leader FMU: settings, model description (FMI ``fmi``; ``dims``: its dimensions), one library."""
    from noisesel.fmu.native import (
        content_guid,
        fmi3_arrays,
        fmi3_settings,
        model_description,
        model_description3,
        write_fmu,
    )

    arrays = fmi3_arrays(variables, dims) if fmi == 3 else []
    more = fmi3_settings(arrays, dims)[0] if arrays else []
    guid = content_guid(_settings_text(description, "-", entries, variables, more), ident,
                        *(v for v in extra.values() if isinstance(v, str)))
    text = _settings_text(description, guid, entries, variables, more)
    if fmi == 3:
        md = model_description3(cfg, ident, guid, description, arrays, dims, feedthrough=False,
                                can_save_state=False)
    else:
        md = model_description(cfg, ident, guid, description, variables, feedthrough=False, can_save_state=False)
    return write_fmu(dest, ident, md, {settings_name: text, **extra})


def _part_engine_text(cfg, sc, agent: int) -> str:
    """A plant's or the leader's ``resources/engine.txt``: follower ``agent``'s EngineConfig (its plant settings,
    h, the measured channels) with the inputs section of robot ``agent`` (1-based): its noise streams, law,
    schedule and sensor faults, and the leader's sinusoid."""
    from noisesel.config.build import build_context, build_graph
    from noisesel.sim.native import _native, engine_config
    from noisesel.sim.streams import input_settings

    ctx = build_context(cfg, sc.robot, receivers=[agent - 1])
    return _native.EngineConfig({**engine_config(cfg, ctx, build_graph(cfg)),
                                 **input_settings(sc, [agent - 1])}).to_text()


def export_plant(cfg, sc, inputs, agent: int, dest: Path, fmi: int = 2) -> Path:
    """Robot ``agent``'s (1-based) plant FMU: the URDF's model, integrated as the in-process plant, measured
    with the core's noise of any step (``engine.txt``'s inputs section): it runs for any duration."""
    from noisesel.fmu.native import _Var

    i, m, p = agent - 1, sc.m, sc.p
    q0, y0 = inputs.q0[i], inputs.y0[i]
    units_y = ["rad"] * m + ["rad/s"] * (p - m)
    variables = [_Var(S.tau(k), "input", f"robot {agent}'s joint torque, joint {k + 1}", "N.m", "tau", k, 0.0)
                 for k in range(m)]
    variables += [_Var(f"q[{k + 1}]", "output", f"robot {agent}'s true position, joint {k + 1}", "rad", "q", k,
                       float(q0[k])) for k in range(m)]
    variables += [_Var(f"qd[{k + 1}]", "output", f"robot {agent}'s true velocity, joint {k + 1}", "rad/s", "qd", k,
                       0.0) for k in range(m)]
    variables += [_Var(S.y(k), "output", f"robot {agent}'s measurement [q; qd], component {k + 1}", units_y[k], "y",
                       k, float(y0[k])) for k in range(p)]
    model_text = sc.robot.model.saveToString()
    return _part_fmu(cfg, dest, f"noisesel_plant{agent}", f"noisesel plant {agent}: {sc.robot.name}'s forward "
                     "dynamics (Pinocchio ABA) and its noisy measurement (native)", "plant.txt",
                     [("q0", q0)], variables, {"model.txt": model_text,
                                               "engine.txt": _part_engine_text(cfg, sc, agent)},
                     {"m": m, "p": p}, fmi)


def export_leader(cfg, sc, inputs, dest: Path, fmi: int = 2) -> Path:
    """The leader FMU: q0, q̇0, q̈0 of the config's leader at every communication point, computed at each step
    (the core's sinusoid, ``engine.txt``'s ``leader.*`` settings)."""
    from noisesel.fmu.native import _Var

    m = sc.m
    variables = []
    for s, sig in enumerate(S.LEADER):
        variables += [_Var(f"{sig.name}[{k + 1}]", "output", f"{sig.description}, joint {k + 1}", sig.unit,
                           sig.name, k, float(inputs.lead[0, s, k])) for k in range(m)]
    return _part_fmu(cfg, dest, "noisesel_leader", f"noisesel leader: the reference of the {cfg.leader.kind} "
                     "leader at the communication points (native)", "leader.txt", [("m", m)], variables,
                     {"engine.txt": _part_engine_text(cfg, sc, 1)}, {"m": m}, fmi)


# ---------------------------------------------------------------- SystemStructure.ssd
def _connections(n: int, m: int, p: int, neighbors: dict[int, list[int]], fmi: int = 2
                 ) -> list[tuple[str, str, str, str]]:
    """``(start element, start connector, end element, end connector)`` of every link of the system: one per
    scalar (FMI 2), or one per array (FMI 3, whose variables are the FMI 2 names without the joint index)."""
    if fmi == 3:
        return list(dict.fromkeys((se, S.unindexed(sc), ee, S.unindexed(ec))
                                  for se, sc, ee, ec in _connections(n, m, p, neighbors)))
    out = []
    for a in range(1, n + 1):
        fol, pl = FOLLOWER.format(a), PLANT.format(a)
        out += [(pl, S.y(k), fol, S.y(k)) for k in range(p)]
        out += [(fol, S.tau(k), pl, S.tau(k)) for k in range(m)]
        out += [(LEADER, f"{sig.name}[{k + 1}]", fol, S.leader(sig.name, k)) for sig in S.LEADER for k in range(m)]
        out += [(FOLLOWER.format(j), S.message(sig.name, k), fol, S.neighbor(j, sig.name, k))
                for j in neighbors[a] for sig in S.MESSAGE for k in range(m)]
    return out


def _fmu_variables(path: Path) -> list:
    from fmpy import read_model_description

    return read_model_description(str(path)).modelVariables


def ssd_xml(cfg, fmus: dict[str, Path], connections, h: float, variant: str = "base") -> bytes:
    """The system structure: one component per FMU (its inputs, outputs and parameters as connectors,
    the parameters' values bound), the connections, and the fixed communication step."""
    for prefix, ns in SSD_NAMESPACES.items():
        ET.register_namespace(prefix, ns)
    q = {k: (lambda tag, _ns=v: f"{{{_ns}}}{tag}") for k, v in SSD_NAMESPACES.items()}
    root = ET.Element(q["ssd"]("SystemStructureDescription"), {
        "name": f"noisesel-{Path(str(getattr(cfg, '_source', None) or 'scenario')).stem}", "version": "1.0",
        "generationTool": f"noisesel {__version__}"})
    system = ET.SubElement(root, q["ssd"]("System"), {
        "name": "scenario", "description": f"{len(cfg.graph.leader)} followers of a leader, their plants and the "
                                           f"leader: variant {variant!r} (noisesel export-ssp)"})
    elements = ET.SubElement(system, q["ssd"]("Elements"))
    for name, path in fmus.items():
        comp = ET.SubElement(elements, q["ssd"]("Component"), {
            "name": name, "type": "application/x-fmu-sharedlibrary", "source": f"resources/{path.name}"})
        conns = ET.SubElement(comp, q["ssd"]("Connectors"))
        params = []
        for v in _fmu_variables(path):
            kind = v.causality
            if kind not in ("input", "output", "parameter"):
                continue
            integer = v.type in ("Integer", "Int32")
            c = ET.SubElement(conns, q["ssd"]("Connector"), {"name": v.name, "kind": kind})
            ET.SubElement(c, q["ssc"]("Integer" if integer else "Real"))
            # an SSP 1.0 parameter value is a scalar: an FMI 3 array parameter keeps its start values
            if kind == "parameter" and not getattr(v, "dimensions", None):
                params.append(v)
        if params:
            pset = ET.SubElement(ET.SubElement(ET.SubElement(ET.SubElement(comp, q["ssd"]("ParameterBindings")),
                                                             q["ssd"]("ParameterBinding")),
                                               q["ssd"]("ParameterValues")),
                                 q["ssv"]("ParameterSet"), {"version": "1.0", "name": "config"})
            plist = ET.SubElement(pset, q["ssv"]("Parameters"))
            for v in params:
                par = ET.SubElement(plist, q["ssv"]("Parameter"), {"name": v.name})
                if v.type in ("Integer", "Int32"):
                    ET.SubElement(par, q["ssv"]("Integer"), {"value": str(int(v.start))})
                else:
                    ET.SubElement(par, q["ssv"]("Real"), {"value": repr(float(v.start))})
    links = ET.SubElement(system, q["ssd"]("Connections"))
    for se, sc_, ee, ec in connections:
        ET.SubElement(links, q["ssd"]("Connection"), {"startElement": se, "startConnector": sc_, "endElement": ee,
                                                      "endConnector": ec})
    exp = ET.SubElement(root, q["ssd"]("DefaultExperiment"), {"startTime": "0.0",
                                                              "stopTime": repr(float(cfg.simulation.duration))})
    ann = ET.SubElement(ET.SubElement(exp, q["ssd"]("Annotations")), q["ssc"]("Annotation"),
                        {"type": "com.opensimulationplatform"})
    ET.SubElement(ET.SubElement(ann, q["osp"]("Algorithm")), q["osp"]("FixedStepAlgorithm"),
                  {"baseStepSize": repr(float(h))})
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


def validate_ssd(xml: bytes) -> list[str]:
    """The SSP 1.0 schema's complaints about ``xml`` (none when it is valid).  The schema is the
    standard's XSD as fmpy ships it."""
    import fmpy
    from lxml import etree

    xsd = Path(fmpy.__file__).parent / "ssp" / "schema" / "SystemStructureDescription.xsd"
    schema = etree.XMLSchema(etree.parse(str(xsd)))
    doc = etree.fromstring(xml)
    return [] if schema.validate(doc) else [f"line {e.line}: {e.message}" for e in schema.error_log]


def export_ssp(cfg, out: Path, variant: Optional[str] = None,
               progress: Optional[Callable[[str], None]] = None, fmi: int = 2) -> Path:
    """Write the system of ``cfg`` (its variant ``variant``, or its first) to ``out`` (a ``.ssp`` file), its FMUs
    FMI ``fmi`` (2, or 3: array variables, connected whole; libcosim imports FMI 2 only, docs/fmu.md)."""
    from noisesel.fmu.native import export_native, fmi_version, people_resources
    from noisesel.fmu.units import neighbors_of
    from noisesel.sim.native import scenario_inputs
    from noisesel.sim.scenario import Scenario

    fmi = fmi_version(fmi)
    vcfg, name = system_config(cfg, variant)
    out = Path(out)
    sc = Scenario(vcfg)
    n, m, p = sc.n, sc.m, sc.p
    say = progress or (lambda _msg: None)
    say("the start values (the first readings and the leader's reference at t = 0)")
    inputs = scenario_inputs(sc, steps=0)
    neighbors = {a: neighbors_of(vcfg, a) for a in range(1, n + 1)}
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="noisesel_ssp_") as tmp:
        folder = Path(tmp)
        fmus: dict[str, Path] = {}
        say("the leader FMU")
        fmus[LEADER] = export_leader(vcfg, sc, inputs, folder / "noisesel_leader.fmu", fmi)
        for a in range(1, n + 1):
            say(f"robot {a}: plant and follower FMUs")
            fmus[PLANT.format(a)] = export_plant(vcfg, sc, inputs, a, folder / f"noisesel_plant{a}.fmu", fmi)
            fmus[FOLLOWER.format(a)] = export_native(vcfg, a, folder / f"noisesel_follower{a}.fmu",
                                                     feedthrough=False, fmi=fmi)
        xml = ssd_xml(vcfg, fmus, _connections(n, m, p, neighbors, fmi), sc.h, name)
        problems = validate_ssd(xml)
        if problems:  # a bug of this module, not of the user's input
            raise RuntimeError("the generated SystemStructure.ssd is not valid SSP 1.0: " + "; ".join(problems[:5]))
        config_text = (f"# the system's scenario: variant {name!r} of {getattr(cfg, '_source', None) or 'a config'}, "
                       "with simulation.exchange = 'jacobi'\n" + people_resources(vcfg, sc.robot)["config.toml"])
        with tempfile.NamedTemporaryFile(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp",
                                         delete=False) as tmpf:
            part = Path(tmpf.name)
        try:
            with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
                z.writestr("SystemStructure.ssd", xml)
                for path in fmus.values():
                    z.write(path, f"resources/{path.name}")
                z.writestr("resources/config.toml", config_text)
            part.chmod(0o644)
            part.replace(out)
        finally:
            part.unlink(missing_ok=True)
    return out


def binding_problems(ssp: Path, m: int) -> list[str]:
    """The follower parameter values an SSP's ``ParameterBindings`` set that the FMU would refuse.

    libcosim aborts its whole process when an FMU refuses a parameter at initialisation (``controller.alpha
    = 2``, say), so the values are checked first, by the core's own validator: each binding is written into
    the follower's ``engine.txt`` configuration by the core's ``EngineConfig.set_value`` (the FMU's own setter), and
    ``EngineConfig.problems`` is asked.
    """
    import io

    from noisesel.archives import read_member
    from noisesel.native import _native

    xml = read_member(ssp, "SystemStructure.ssd", "CONFIG")
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        return [f"SystemStructure.ssd is not XML ({exc})"]
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
    out: list[str] = []
    for comp in root.iterfind(".//ssd:Component", ns):
        source = comp.get("source") or ""
        if not re.fullmatch(r"resources/noisesel_follower\d+\.fmu", source):
            continue
        params = comp.findall(".//ssv:Parameter", ns)
        if not params:
            continue
        with zipfile.ZipFile(io.BytesIO(read_member(ssp, source, "CONFIG", limit=1 << 30))) as fmu:
            settings = _native.EngineConfig.from_text(fmu.read("resources/engine.txt").decode())
            lines = [ln.split() for ln in fmu.read("resources/follower.txt").decode().splitlines()
                     if ln.startswith("param ")]
        keys = {ln[4]: ln[5] for ln in lines if len(ln) >= 6}          # FMU parameter name -> engine key
        for par in params:
            name = par.get("name", "")
            value_el = next(iter(par), None)
            key = keys.get(name)
            if key is None or value_el is None:
                continue
            try:
                value = float(value_el.get("value"))
            except (TypeError, ValueError):
                out.append(f"{comp.get('name')}: {name} = {value_el.get('value')!r} is not a number")
                continue
            hit = re.search(r"\[(\d+)\]$", name)
            why = settings.set_value(key, int(hit.group(1)) - 1 if hit else 0, value)   # as the FMU sets it
            if why:
                out.append(f"{comp.get('name')}: {name} = {value:g}: {key} {why}")
        out += [f"{comp.get('name')}: {key}: {msg}" if key else f"{comp.get('name')}: {msg}"
                for key, msg in settings.problems(m)]
    return out


# ---------------------------------------------------------------- running it in libcosim
def _libcosim():
    try:
        from libcosimpy.CosimEnums import CosimExecutionState, CosimVariableType
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
    except ImportError:
        raise ConfigError(Problem("--engine", "libcosim runs need its Python package: pip install libcosimpy "
                                  "(noisesel's extra 'libcosim' brings it)")) from None
    return CosimExecution, CosimObserver, CosimVariableType, CosimExecutionState, CosimLogLevel, log_output_level


_FMI_LOG = re.compile(r"\[FMI status=(warning|error)[^\]]*\]\s*(.*)$")
_REPAIR = re.compile(r"follower (\d+): filter covariance lost positive-definiteness at t=([-+0-9.eE]+) s")
_FAILURE = re.compile(r"(follower|plant) ?(\d*): (.*?) at t ?= ?([-+0-9.eE]+) s")


@contextlib.contextmanager
def _fd1_captured():
    """Everything written to file descriptor 1 inside the block (libcosim logs there), as a file to read."""
    sys.stdout.flush()
    saved = os.dup(1)
    with tempfile.TemporaryFile() as f:
        os.dup2(f.fileno(), 1)
        try:
            yield f
        finally:
            os.dup2(saved, 1)
            os.close(saved)


def _fmi_messages(f) -> list[tuple[str, str]]:
    f.seek(0)
    out = []
    for line in f.read().decode("utf-8", "replace").splitlines():
        hit = _FMI_LOG.search(line)
        if hit:
            out.append((hit.group(1), hit.group(2).strip()))
    return out


def _repairs(messages) -> tuple:
    """The followers' logged covariance repairs as the in-process run's grouped NumericalEvents."""
    from noisesel.errors import NumericalWarning
    from noisesel.sim.diagnostics import capture_numerical

    with capture_numerical() as cap:
        for level, text in messages:
            hit = _REPAIR.search(text)
            if level == "warning" and hit:
                warnings.warn(NumericalWarning(f"agent {hit.group(1)}: {text.split(': ', 1)[1]}",
                                               agent=int(hit.group(1)), t=float(hit.group(2)),
                                               event="filter covariance lost positive definiteness (repaired)"))
    return cap.events


def _raise_failure(messages, status) -> None:
    """The error of a system run that libcosim stopped: a DivergenceError worded as the in-process one."""
    from noisesel.errors import DivergenceError

    errors = [text for level, text in messages if level == "error"]
    for text in errors:
        hit = _FAILURE.search(text)
        if hit and ("not finite" in text or "singular" in text):
            who = f"agent {hit.group(2)}" if hit.group(1) == "follower" else f"robot {hit.group(2) or '?'}'s plant"
            raise DivergenceError(f"{who}: {hit.group(3)} at t={float(hit.group(4)):.6g} s")
    t = status.current_time * 1e-9
    detail = "; ".join(errors[:3]) or "no FMU said why (libcosim's own log is at its error level)"
    raise RuntimeError(f"libcosim stopped the system at t = {t:.6g} s: {detail}")


def run_libcosim(cfg, variant: Optional[str] = None, progress: Optional[Callable[[float, float], None]] = None,
                 ssp: Optional[Path] = None, chunk: int = 500):
    """Run the system of ``cfg`` (its variant) in libcosim; a :class:`~noisesel.sim.scenario.SimulationResult`.

    ``ssp``: an archive written by :func:`export_ssp` for this config and variant (else one is
    written to a temporary folder; a given one is trusted to be of this config).  The recorded arrays
    are those of the in-process run: the plants' q, q̇ at t_k; the followers' estimate, torque, noise
    level and selection computed at t_k (read after the step from t_k, as a generic master exchanges
    them).  s is not an FMU output: NaN, as in the fmpy co-simulation.  As in-process, the followers' covariance repairs become
    NumericalWarnings (``numerical_events``), the selection's Assumption 2 is checked on the recorded
    weights (``selection_cuts``), and a divergence is a DivergenceError.
    """
    from noisesel.errors import DivergenceError
    from noisesel.model.graph import CutLog
    from noisesel.sim.scenario import Scenario, SimulationResult, _warn_run

    (CosimExecution, CosimObserver, CosimVariableType, CosimExecutionState, CosimLogLevel,
     log_output_level) = _libcosim()
    vcfg, name = system_config(cfg, variant)
    sc = Scenario(vcfg)
    n, m, h, K = sc.n, sc.m, sc.h, sc.steps
    if progress is not None:
        progress(0.0, 0.0)  # the export takes seconds: show the run has begun
    with tempfile.TemporaryDirectory(prefix="noisesel_libcosim_") as tmp:
        path = Path(ssp) if ssp is not None else export_ssp(cfg, Path(tmp) / "system.ssp", variant)
        log_output_level(CosimLogLevel.WARNING)  # the FMUs' warnings and errors, read from the log below
        ex = CosimExecution.from_ssp_file(str(path))
        slave = {info.name.decode(): info.index for info in ex.slave_infos()}
        vrs = {nm: {v.name.decode(): v.reference for v in ex.slave_variables(idx)} for nm, idx in slave.items()}
        observer = CosimObserver.create_time_series(buffer_size=K + EXTRA_POINTS + 2)
        ex.add_observer(observer)
        watch = {"q": ("plant", "q[{}]"), "qd": ("plant", "qd[{}]"), "q_hat": ("follower", "estimate.q[{}]"),
                 "qd_hat": ("follower", "estimate.qd[{}]"), "tau": ("follower", "tau[{}]"),
                 "noise_level": ("follower", "message.noise_level[{}]")}
        nbrs = {a: sorted({S.neighbor_of(v) for v in vrs[FOLLOWER.format(a)] if S.neighbor_of(v) is not None})
                for a in range(1, n + 1)}
        series = [(FOLLOWER.format(a), S.selection(j, k)) for a in range(1, n + 1) for j in nbrs[a] for k in range(m)]
        series += [((PLANT if part == "plant" else FOLLOWER).format(a), pat.format(k + 1))
                   for part, pat in watch.values() for a in range(1, n + 1) for k in range(m)]
        for el, var in series:
            observer.start_time_series(slave[el], vrs[el][var], CosimVariableType.REAL)
        steps = K + EXTRA_POINTS   # the followers' outputs of point K come with the step from t_K
        ns = round(h * 1e9)
        wall0 = time.perf_counter()
        done = 0
        messages: list[tuple[str, str]] = []
        while done < steps:
            done = min(done + chunk, steps)
            with _fd1_captured() as log:
                ok = ex.simulate_until(target_time=done * ns)
                sys.stdout.flush()
                os.fsync(1)
                messages += _fmi_messages(log)
            if not ok:
                try:
                    _raise_failure(messages, ex.status())
                except DivergenceError as exc:
                    exc.events = _repairs(messages)  # what came before it, as in-process
                    raise
            if progress is not None:
                progress(min(done, K) * h, time.perf_counter() - wall0)
        wall = time.perf_counter() - wall0

        def samples(el: str, var: str) -> np.ndarray:
            _t, stp, vals = observer.time_series_real_samples(slave[el], vrs[el][var], from_step=0,
                                                              sample_count=steps + 1)
            out = np.full(steps + 1, np.nan)
            out[np.asarray(stp, dtype=int)] = vals
            if np.isnan(out[: K + 2]).any():
                raise RuntimeError(f"libcosim recorded {len(stp)} samples of {el}.{var}, not {K + 2}")
            return out

        dec = vcfg.output.decimation
        rows = np.arange(K // dec + 1) * dec
        rec = {}
        for key, (part, pat) in watch.items():
            arr = np.empty((len(rows), n, m))
            shift = 0 if part == "plant" else 1  # a follower's point-k outputs are read after its step from t_k
            for a in range(1, n + 1):
                el = (PLANT if part == "plant" else FOLLOWER).format(a)
                for k in range(m):
                    arr[:, a - 1, k] = samples(el, pat.format(k + 1))[rows + shift]
            rec[key] = arr
        # the weights Ω_ij of every point (K + 1, n, n, m), read after the step from it
        weights = np.ones((K + 1, n, n, m))
        for a in range(1, n + 1):
            for j in nbrs[a]:
                for k in range(m):
                    weights[:, a - 1, j - 1, k] = samples(FOLLOWER.format(a), S.selection(j, k))[1: K + 2]
    phase = np.searchsorted(sc.graph.times, np.arange(K + 1) * h, side="right") - 1
    # Assumption 2 on the selected graph, checked where the in-process loop checks it
    cuts = CutLog(sc.graph.b, m)
    every = sc.follower.selection_every
    steps_checked = np.flatnonzero((np.arange(K + 1) % every == 0) | np.r_[False, phase[1:] != phase[:-1]])
    for k in steps_checked:
        cuts.check(k * h, int(phase[k]), sc.graph.adjacency[phase[k]], weights[k])
    # diag Ω_j as received: Σ_i A_ij Ω_ij / Σ_i A_ij in the phase of each point (1 where nobody listens)
    omega = weights[rows]
    A = sc.graph.adjacency[phase[rows]]                              # (T, n, n)
    deg = A.sum(axis=1)                                              # (T, n): Σ_i A_ij
    sel = np.einsum("tij,tijk->tjk", A, omega) / np.maximum(deg, 1e-300)[:, :, None]
    sel = np.where(deg[:, :, None] > 0, sel, 1.0)
    events = _repairs(messages)
    t = rows * h
    leader = sc.leader(t[:, None])
    noise_phase = np.searchsorted(sc.noise_times, t, side="right") - 1
    res = SimulationResult(variant=name, t=t, **rec, selection=sel, R_true=sc.noise_R[noise_phase],
                           q_leader=np.asarray(leader[0]), qd_leader=np.asarray(leader[1]), config=vcfg,
                           wall_time=wall, sensor_period=h, joint_names=sc.robot.joint_names,
                           effort_limit=sc.robot.limits.effort.copy(), s=np.full_like(rec["q"], np.nan))
    res.engine, res.engine_note = "libcosim", "an SSP system of native FMUs"
    res.numerical_events, res.selection_cuts = events, tuple(cuts.events)
    _warn_run(name, res.selection_cuts, res.numerical_events, res)
    return res
