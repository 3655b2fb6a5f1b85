"""Export one follower's controller as an FMI 2.0 co-simulation FMU.

Two backends: ``native`` (the default; :mod:`noisesel.fmu.native`, the compiled
core behind the FMI C API, no Python at the importer) and ``python``
(pythonfmu, below).  ``auto`` takes the native one whenever every component of
the config has a native implementation.

The pythonfmu FMU's code is ``fmu/noisesel_follower.py``; its resources are the
resolved config, the robot's URDF and ``agent.json``.  After pythonfmu has
built the archive we complete its ``modelDescription.xml``: units and unit
definitions on every signal, and a full ``ModelStructure`` (``Outputs`` and
``InitialUnknowns`` with their direct-feedthrough dependencies), which
pythonfmu does not write.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from noisesel import signals as S
from noisesel.config.build import load_robot
from noisesel.config.schema import Config, toml_safe
from noisesel.errors import ConfigError, Problem
from noisesel.fmu.units import neighbors_of
from noisesel.units import base_units

__all__ = ["export_fmu", "fmu_source", "choose_backend", "BACKENDS"]

#: the FMU backends: the compiled core (no Python at the importer), or pythonfmu
BACKENDS = ("auto", "native", "python")

def fmu_source() -> Path:
    """The slave script ``noisesel_follower.py`` (``fmu/``, shipped in the package as ``noisesel/fmu_slave``)."""
    import importlib.resources

    cand = Path(str(importlib.resources.files("noisesel").joinpath("fmu_slave", "noisesel_follower.py")))
    if cand.is_file():
        return cand
    raise ConfigError(Problem("fmu_slave", "the FMU slave noisesel_follower.py is not installed; "
                              "reinstall noisesel"))


def choose_backend(cfg: Config, backend: str = "auto") -> tuple[str, str]:
    """``(backend, why)``: the backend an export uses, and why ``auto`` fell back to ``python`` ("" otherwise)."""
    from noisesel.fmu import native as fmu_native

    if backend not in BACKENDS:
        raise ConfigError(Problem("--backend", f"unknown backend {backend!r}; use one of {', '.join(BACKENDS)}"))
    if backend == "python":
        return "python", ""
    why = fmu_native.unsupported(cfg, load_robot(cfg))
    if why is None:
        return "native", ""
    if backend == "native":
        raise ConfigError(Problem("--backend", f"a native FMU cannot run this config: {why}; use --backend python"))
    return "python", why


def export_fmu(cfg: Config, agent: int, out: Path | str, backend: str = "auto", fmi: int = 2) -> Path:
    """Build the FMU of follower ``agent`` (1-based) of a validated config at ``out``.

    ``out`` is a ``.fmu`` file name or a folder (then ``noisesel_follower<agent>.fmu`` in it).
    ``backend``: ``"native"``, ``"python"`` or ``"auto"`` (native when the config allows it).
    ``fmi``: 2 or 3 (native only: pythonfmu writes FMI 2.0).
    Returns the FMU's path.
    """
    from noisesel.fmu.native import fmi_version

    fmi = fmi_version(fmi)
    n = len(cfg.graph.leader)
    if not 1 <= agent <= n:
        raise ConfigError(Problem("--agent", f"follower {agent} does not exist; the scenario has followers 1..{n}"))
    out = Path(out)
    ident = f"noisesel_follower{agent}"
    dest = out if out.suffix == ".fmu" else out / f"{ident}.fmu"
    chosen, why = choose_backend(cfg, backend)
    if chosen == "native":
        from noisesel.fmu.native import export_native

        return export_native(cfg, agent, dest, fmi=fmi)
    if fmi == 3:
        raise ConfigError(Problem("--fmi", "= 3 needs the native backend, which cannot run this config"
                                  + (f" ({why})" if why else "") + "; the pythonfmu backend writes FMI 2.0: "
                                  "export with --fmi 2"))
    return _export_python(cfg, agent, dest, ident)


def _export_python(cfg: Config, agent: int, dest: Path, ident: str) -> Path:
    """The pythonfmu FMU (it needs Python with noisesel and Pinocchio at the importer)."""
    from pythonfmu import FmuBuilder

    dest.parent.mkdir(parents=True, exist_ok=True)
    robot = load_robot(cfg)
    with tempfile.TemporaryDirectory(prefix="noisesel_fmu_") as tmp:
        tmp = Path(tmp)
        urdf_name = Path(robot.source).name
        shutil.copy2(robot.source, tmp / urdf_name)
        # the FMU's config names its own copy of the URDF
        import tomli_w

        data = cfg.model_dump(mode="json", exclude_none=True)
        data["robot"]["urdf"] = urdf_name
        data["robot"].pop("name", None)
        data["simulation"]["variants"] = {}
        (tmp / "config.toml").write_text(tomli_w.dumps(toml_safe(data)))
        (tmp / "agent.json").write_text(json.dumps({"agent": agent, "neighbors": neighbors_of(cfg, agent),
                                                    "model_identifier": ident}, indent=1))
        script = tmp / "noisesel_follower.py"
        shutil.copy2(fmu_source(), script)
        project = [tmp / urdf_name, tmp / "config.toml", tmp / "agent.json"]
        built = FmuBuilder.build_FMU(script, dest=tmp / "build", project_files=project,
                                     canGetAndSetFMUstate=True, canSerializeFMUstate=True,
                                     needsExecutionTool=True, canHandleVariableCommunicationStepSize=False)
        slave = _instantiate(script, tmp)
        _complete_model_description(Path(built), slave)
        shutil.move(str(built), dest)
    return dest


def _instantiate(script: Path, resources: Path):
    spec = importlib.util.spec_from_file_location("noisesel_follower_export", script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.NoiseselFollower(instance_name="export", resources=str(resources))


def _complete_model_description(fmu: Path, slave) -> None:
    """Add units and a full ModelStructure to the FMU's modelDescription.xml, in place."""
    with zipfile.ZipFile(fmu) as z:
        entries = {name: z.read(name) for name in z.namelist()}
    root = ET.fromstring(entries["modelDescription.xml"])
    # units
    units_used = sorted(set(slave.units.values()))
    ud = ET.Element("UnitDefinitions")
    for u in units_used:
        unit = ET.SubElement(ud, "Unit", name=u)
        ET.SubElement(unit, "BaseUnit", **{k: str(v) for k, v in base_units(u).items()})
    # FMI 2.0 order: UnitDefinitions comes right after CoSimulation (before LogCategories)
    cosim_idx = list(root).index(root.find("CoSimulation"))
    root.insert(cosim_idx + 1, ud)
    variables = root.find("ModelVariables")
    index_of, inputs = {}, {"y": [], "act": []}
    for idx, sv in enumerate(variables.findall("ScalarVariable"), start=1):
        name = sv.get("name")
        index_of[name] = idx
        if name in slave.units:
            real = sv.find("Real")
            if real is not None:
                real.set("unit", slave.units[name])
        if sv.get("causality") == "input":
            inputs["y" if S.is_measurement(name) else "act"].append(idx)
    # structure: messages and estimates depend on y; torque and selection on every input
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    outputs = ET.SubElement(structure, "Outputs")
    initial = ET.SubElement(structure, "InitialUnknowns")
    for sv in variables.findall("ScalarVariable"):
        if sv.get("causality") != "output":
            continue
        name = sv.get("name")
        deps = inputs["y"] if S.after_update(name) else inputs["y"] + inputs["act"]
        attrib = {"index": str(index_of[name]), "dependencies": " ".join(map(str, deps)),
                  "dependenciesKind": " ".join(["dependent"] * len(deps))}
        ET.SubElement(outputs, "Unknown", attrib)
        ET.SubElement(initial, "Unknown", {"index": str(index_of[name]), "dependencies": " ".join(map(str, deps))})
    entries["modelDescription.xml"] = ET.tostring(root, encoding="utf-8", xml_declaration=True)
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in entries.items():
            z.writestr(name, data)
    tmp.replace(fmu)
