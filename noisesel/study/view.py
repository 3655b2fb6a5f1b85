"""``noisesel view``: one self-contained HTML page that shows a run in 3D.

The page draws every follower and the leader's ghost with the URDF's visual geometry, the communication
graph between the arms (each half of a link coloured and thickened by the weight its sender receives), each
follower's noise level ω against ξ, and a timeline with the noise steps and selection events and a plot of
the focus agent's tracking error.

The 3D scene is three.js, the copy that trimesh (a dependency through yourdfpy) ships in its viewer
template: no server, no network, one file.  Python does the kinematics (Pinocchio's forward kinematics and
geometry placements of the reduced model the run used) and the page only places the parts frame by frame,
so the page has no robotics of its own.  A URDF without visual geometry (the Phantom Omni's) is drawn as
cylinders between its joint origins; a mesh that cannot be loaded becomes a small sphere, with a warning
that names it.
"""

from __future__ import annotations

import base64
import json
import math
import os
import re
import warnings
import zipfile
from pathlib import Path
from typing import Optional

import numpy as np

__all__ = ["ViewError", "scene_data", "layout", "view_html", "write_view", "html_out", "write_atomically", "three_js"]

#: frames per simulated second in the page
FPS = 30
#: largest file a page may reach before the write refuses (bytes)
MAX_PAGE_BYTES = 200 * 1024 ** 2


class ViewError(ValueError):
    """A results folder that cannot be viewed: the message says why (the CLI's exit 2)."""


def three_js() -> str:
    """three.js with its GLTF loader and trackball controls, from trimesh's viewer template."""
    import trimesh

    path = Path(trimesh.__file__).parent / "resources" / "templates" / "viewer.zip"
    try:
        text = zipfile.ZipFile(path).read("viewer.html.template").decode("utf-8")
        start, end = text.index("<script>") + len("<script>"), text.index("function init(){")
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise ViewError(f"trimesh's three.js template ({path}) cannot be read: {exc}") from None
    return text[start:end]


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def _load_run(results_dir: Path, variant: Optional[str]):
    from noisesel.config.loading import parse_config
    from noisesel.study.report import is_results_folder

    results_dir = Path(results_dir)
    if not is_results_folder(results_dir):
        raise ViewError(f"{results_dir} is not a noisesel results folder (it needs the README.txt and "
                        "summary.json that `noisesel run` writes)")
    found = sorted(p.name[len("timeseries_"):-len(".npz")] for p in results_dir.glob("timeseries_*.npz"))
    if not found:
        raise ViewError(f"{results_dir} holds no time series (timeseries_<variant>.npz)")
    if variant is None:
        variant = found[0]
    elif variant not in found:
        raise ViewError(f"variant {variant!r} is not in {results_dir}; it holds {', '.join(found)}")
    import tomllib

    try:
        cfg = parse_config(tomllib.loads((results_dir / "config.toml").read_text(encoding="utf-8")),
                           source=str(results_dir / "config.toml"), check=False)
    except Exception as exc:  # noqa: BLE001 - a damaged folder: say so, as the rest of the CLI does
        raise ViewError(f"{results_dir / 'config.toml'} cannot be read as a scenario: {exc}") from None
    try:
        with np.load(results_dir / f"timeseries_{variant}.npz", allow_pickle=False) as z:
            arrays = {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError) as exc:
        raise ViewError(f"{results_dir / f'timeseries_{variant}.npz'} cannot be read: {exc}") from None
    missing = [k for k in ("t", "q", "q_leader", "noise_level", "selection") if k not in arrays]
    if missing:
        raise ViewError(f"timeseries_{variant}.npz lacks {', '.join(missing)}")
    return cfg, variant, arrays, found


def _visual_model(cfg):
    """The reduced Pinocchio model the run used and its visual GeometryModel (empty when the URDF has none)."""
    import pinocchio as pin

    from noisesel.config.build import load_robot

    robot = load_robot(cfg)
    urdf = Path(robot.source)
    dirs = [str(p) for p in list(urdf.parents)[:5]]     # package:// names resolve against an ancestor
    full, visual = _load_visuals(urdf, dirs)
    if robot.locked_joints:
        q_ref = pin.neutral(full)
        ids = []
        for name, val in robot.locked_joints.items():
            jid = full.getJointId(name)
            q_ref[full.joints[jid].idx_q] = val
            ids.append(jid)
        full, visual = pin.buildReducedModel(full, visual, ids, q_ref)
    return robot, full, visual


_MESH_IN_MESSAGE = re.compile(r'"([^"]+)"|resource\s+(\S+)|Mesh\s+(\S+)\s+could not be found')


def _load_visuals(urdf: Path, dirs: list[str], attempts: int = 64):
    """Pinocchio's model and visual GeometryModel of ``urdf``.  A mesh file that is missing is a ViewError; one
    that exists but cannot be read is replaced by a small sphere, with a warning that names it."""
    import tempfile

    import pinocchio as pin

    text, replaced = urdf.read_text(encoding="utf-8"), []
    with tempfile.TemporaryDirectory(prefix="noisesel-view-") as tmp:
        source = urdf
        for _ in range(attempts):
            try:
                return pin.buildModelsFromUrdf(str(source), package_dirs=dirs, geometry_types=pin.GeometryType.VISUAL)
            except Exception as exc:  # noqa: BLE001 - Pinocchio raises bare RuntimeErrors
                message = str(exc)
                found = next((g for m in _MESH_IN_MESSAGE.finditer(message) for g in m.groups() if g), None)
                if found is None:
                    raise ViewError(f"the visual geometry of {urdf} cannot be loaded: {message}") from None
                if found.startswith("package://") or not Path(found).is_file():
                    raise ViewError(f"a visual mesh of {urdf} is missing: {found}") from None
                name = Path(found).name
                pattern = re.compile(r"<mesh\b[^>]*filename\s*=\s*[\"'][^\"']*" + re.escape(name) + r"[\"'][^>]*/>")
                if not pattern.search(text):
                    raise ViewError(f"the mesh {found} of {urdf} cannot be loaded: {message}") from None
                text = pattern.sub('<sphere radius="0.03"/>', text)
                replaced.append(found)
                warnings.warn(f"the mesh {found} cannot be loaded; drawing a sphere in its place", stacklevel=4)
                # relative mesh names keep resolving against the original's folder
                text = re.sub(r'(filename\s*=\s*["\'])(?![a-z]+://|/)', lambda mt: mt.group(1) + str(urdf.parent) + "/",
                              text)
                source = Path(tmp) / urdf.name
                source.write_text(text, encoding="utf-8")
    raise ViewError(f"more than {attempts} meshes of {urdf} cannot be loaded")


def _parts(model, visual) -> tuple[list[dict], list[tuple[str, int]], dict[str, dict]]:
    """The parts to draw: ``(specs, placements, meshes)``.

    specs[i] is a JSON-able shape (``mesh`` with a key into ``meshes``, ``box``, ``cylinder``, ``sphere``);
    placements[i] says where part i sits: ``("geom", index)`` for a visual geometry, ``("link", joint)`` for a
    synthesised link cylinder from the parent joint's origin to joint's.
    """
    import trimesh

    specs, where, meshes = [], [], {}
    for gi, g in enumerate(visual.geometryObjects):
        shape = g.geometry
        kind = type(shape).__name__
        scale = np.asarray(g.meshScale, dtype=float)
        if g.meshPath and os.path.isfile(g.meshPath) and kind not in ("Box", "Cylinder", "Sphere", "Capsule"):
            key = f"{g.meshPath}|{scale.tolist()}"
            if key not in meshes:
                try:
                    mesh = trimesh.load(g.meshPath, force="mesh")
                    mesh.apply_scale(scale)
                    meshes[key] = {"v": _b64(np.asarray(mesh.vertices, np.float32)),
                                   "f": _b64(np.asarray(mesh.faces, np.uint32)), "faces": int(len(mesh.faces))}
                except Exception as exc:  # noqa: BLE001 - any loader failure: a primitive, announced
                    warnings.warn(f"the mesh {g.meshPath} of {g.name} cannot be loaded ({exc}); drawing a sphere",
                                  stacklevel=3)
                    meshes[key] = None
            specs.append({"kind": "mesh", "mesh": key} if meshes[key] is not None else
                         {"kind": "sphere", "r": 0.03})
        elif kind == "Box":
            specs.append({"kind": "box", "size": (2 * np.asarray(shape.halfSide)).tolist()})
        elif kind in ("Cylinder", "Capsule"):
            specs.append({"kind": "cylinder", "r": float(shape.radius), "h": float(2 * shape.halfLength)})
        elif kind == "Sphere":
            specs.append({"kind": "sphere", "r": float(shape.radius)})
        else:
            if g.meshPath:
                warnings.warn(f"the mesh {g.meshPath} of {g.name} is missing; drawing a sphere", stacklevel=3)
            specs.append({"kind": "sphere", "r": 0.03})
        where.append(("geom", gi))
    if not specs:  # no visual geometry at all: a cylinder along each link, a sphere at each joint
        import pinocchio as pin

        for j in range(1, model.njoints):
            specs.append({"kind": "link"})
            where.append(("link", j))
            specs.append({"kind": "sphere", "r": None})                  # the page sizes it by the reach
            where.append(("joint", j))
        # the links beyond the last joints: to each body frame that sits away from its joint (a tool, a tip)
        children = {int(model.parents[j]) for j in range(1, model.njoints)}
        for fi, fr in enumerate(model.frames):
            if (fr.type == pin.FrameType.BODY and int(fr.parentJoint) not in children and int(fr.parentJoint) > 0
                    and np.linalg.norm(fr.placement.translation) > 1e-6):
                specs.append({"kind": "link"})
                where.append(("tip", fi))
    meshes = {k: v for k, v in meshes.items() if v is not None}
    return specs, where, meshes


def _poses(model, visual, where, Q: np.ndarray, base: np.ndarray) -> np.ndarray:
    """``(F, parts, 8)`` float32 per frame and part: position, quaternion (x, y, z, w) and a length (the
    synthesised link cylinders' height, else 1)."""
    import pinocchio as pin

    data, gdata = model.createData(), pin.GeometryData(visual)
    out = np.zeros((len(Q), len(where), 8), np.float32)
    for f, q in enumerate(Q):
        pin.forwardKinematics(model, data, np.asarray(q, dtype=float))
        if visual.ngeoms:
            pin.updateGeometryPlacements(model, data, visual, gdata)
        for p, (what, idx) in enumerate(where):
            if what == "geom":
                M = gdata.oMg[idx]
                pos, rot, length = M.translation, M.rotation, 1.0
            elif what == "joint":
                pos, rot, length = data.oMi[idx].translation, np.eye(3), 1.0
            else:
                if what == "tip":
                    fr = model.frames[idx]
                    a, b = data.oMi[fr.parentJoint].translation, (data.oMi[fr.parentJoint] * fr.placement).translation
                else:
                    a, b = data.oMi[model.parents[idx]].translation, data.oMi[idx].translation
                d = b - a
                length = float(np.linalg.norm(d))
                pos = 0.5 * (a + b)
                rot = _rotation_y_to(d / length) if length > 1e-9 else np.eye(3)
            quat = pin.Quaternion(np.asarray(rot)).coeffs()
            out[f, p, :3] = np.asarray(pos) + base
            out[f, p, 3:7] = quat
            out[f, p, 7] = length
    return out


def _rotation_y_to(u: np.ndarray) -> np.ndarray:
    """A rotation taking the y axis (three.js cylinders' axis) to the unit vector u."""
    y = np.array([0.0, 1.0, 0.0])
    c = float(np.dot(y, u))
    if c > 1 - 1e-12:
        return np.eye(3)
    if c < -1 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    v = np.cross(y, u)
    s = np.linalg.norm(v)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K * ((1 - c) / s ** 2)


def layout(kind: str, n: int, spacing: float) -> np.ndarray:
    """The followers' base positions ``(n, 3)``: ``ring`` (neighbours ``spacing`` apart, around the origin),
    ``line`` (along x, centred) or ``grid`` (a square grid, row by row, centred)."""
    if kind == "line":
        x = (np.arange(n) - (n - 1) / 2) * spacing
        return np.stack([x, np.full(n, spacing), np.zeros(n)], axis=1)
    if kind == "grid":
        cols = int(math.ceil(math.sqrt(n)))
        i = np.arange(n)
        x, y = (i % cols - (cols - 1) / 2) * spacing, -(i // cols - (math.ceil(n / cols) - 1) / 2) * spacing
        return np.stack([x, y + spacing, np.zeros(n)], axis=1)
    radius = 0.5 * spacing / math.sin(math.pi / n) if n > 1 else 0.0
    angles = 2 * math.pi * np.arange(n) / n
    return np.stack([radius * np.cos(angles), radius * np.sin(angles), np.zeros(n)], axis=1)


def _reach(model, Q0: np.ndarray) -> float:
    import pinocchio as pin

    data = model.createData()
    pin.framesForwardKinematics(model, data, np.asarray(Q0, dtype=float))
    return max([float(np.linalg.norm(f.translation)) for f in data.oMf] + [0.1])


def scene_data(results_dir: Path, variant: Optional[str] = None, fps: int = FPS) -> dict:
    """Everything the page draws, as JSON-able data (see :func:`write_view`)."""
    cfg, variant, arr, variants = _load_run(Path(results_dir), variant)
    robot, model, visual = _visual_model(cfg)
    t = np.asarray(arr["t"], dtype=float)
    q = np.asarray(arr["q"], dtype=float)
    T, n, m = q.shape
    if model.nq != m:
        raise ViewError(f"the time series have {m} joints, the robot {robot.name} {model.nq}")
    dt = max(float(t[1] - t[0]), 1e-12) if T > 1 else 1.0
    step = max(1, int(round(1.0 / (fps * dt))))
    rows = np.arange(0, T, step)
    specs, where, meshes = _parts(model, visual)
    reach = _reach(model, q[0, 0])
    bases = layout(getattr(cfg.output, "layout", "ring"), n, 2.6 * reach)
    poses = np.concatenate([_poses(model, visual, where, q[rows, a], bases[a]) for a in range(n)], axis=1)
    ghost = np.concatenate([_poses(model, visual, where, arr["q_leader"][rows], bases[a]) for a in range(n)],
                           axis=1)
    from noisesel.config.build import build_graph

    graph = build_graph(cfg)
    phase = np.searchsorted(graph.times, t[rows], side="right") - 1
    links = sorted({(i, j) for A in graph.adjacency for i, j in zip(*np.nonzero(A)) if i != j})
    if "links" in arr:          # Ω_ij averaged over the joints: what receiver i gives sender j
        per_link = True
        lk = np.asarray(arr["links"], dtype=float)[rows]
        sel = np.stack([np.nan_to_num(lk[:, i, j], nan=0.0) for (i, j) in links], axis=1) if links else \
            np.zeros((len(rows), 0))
    else:                       # older results: the weight each sender receives on average
        per_link = False
        mean = np.asarray(arr["selection"], dtype=float)[rows].mean(axis=2)   # (F, n)
        sel = np.stack([mean[:, j] for (i, j) in links], axis=1) if links else np.zeros((len(rows), 0))
    heard = np.array([[graph.adjacency[p][i, j] > 0 for (i, j) in links] for p in phase], dtype=np.uint8)
    omega = np.asarray(arr["noise_level"], dtype=float)[rows]                    # (F, n, m)
    xi = cfg.selection.noise_threshold(m)
    err = (q - np.asarray(arr["q_leader"], dtype=float)[:, None, :])[rows]
    focus = int(cfg.output.focus.agents[0]) if getattr(cfg.output.focus, "agents", None) else 2
    focus = min(max(focus, 1), n)
    events = [{"t": float(s.t), "kind": "noise step"} for s in cfg.noise.schedule[1:]]
    full_sel = np.asarray(arr["selection"], dtype=float)
    dropped = (full_sel == 0).any(axis=2)                                     # (T, n)
    for k in np.flatnonzero((dropped[1:] != dropped[:-1]).any(axis=1)) + 1:
        who = [int(a) + 1 for a in np.flatnonzero(dropped[k] != dropped[k - 1])]
        events.append({"t": float(t[k]), "kind": "selection", "agents": who})
    events.sort(key=lambda e: e["t"])
    return {
        "name": Path(results_dir).resolve().name if cfg.name in ("", "config") else cfg.name,
        "variant": variant, "variants": variants, "robot": robot.name, "n": n, "m": m,
        "joints": list(robot.joint_names), "fps": fps, "frames": int(len(rows)), "t": t[rows].tolist(),
        "parts": specs, "meshes": meshes, "bases": bases.tolist(), "leader_links": np.asarray(graph.b).tolist(),
        "poses": _b64(poses), "ghost": _b64(ghost), "parts_per_agent": len(where),
        "links": [list(map(int, l)) for l in links], "heard": _b64(heard), "weights": _b64(sel.astype(np.float32)),
        "per_link": per_link,
        "omega": _b64(omega.astype(np.float32)), "xi": None if xi is None else np.asarray(xi).tolist(),
        "error": _b64(err[:, focus - 1, :].astype(np.float32)), "focus": focus, "events": events,
        "reach": reach,
    }


def view_html(results_dir: Path, variant: Optional[str] = None) -> str:
    """The page for ``results_dir`` as text (:func:`write_view` writes it)."""
    from noisesel.study.view_page import PAGE

    data = scene_data(Path(results_dir), variant)
    page = (PAGE.replace("/*THREE*/", three_js())
            .replace("/*DATA*/", json.dumps(data, separators=(",", ":")).replace("</", "<\\/")))
    if len(page) > MAX_PAGE_BYTES:
        raise ViewError(f"the page would be {len(page) / 1e6:.0f} MB, more than {MAX_PAGE_BYTES / 1e6:.0f} MB")
    return page


def html_out(out: Path) -> Path:
    """``out`` if a page may be written there, else a ViewError naming --out."""
    out = Path(out)
    if out.exists() and (out.is_dir() or out.is_symlink()):
        raise ViewError(f"--out {out} is a folder or a link; give a file name ending in .html")
    if out.suffix.lower() not in (".html", ".htm"):
        raise ViewError(f"--out {out} must end in .html")
    return out


def write_atomically(out: Path, text: str) -> int:
    """Write ``text`` to ``out`` through a temporary file beside it; the size in bytes."""
    raw = text.encode("utf-8")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(raw)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return len(raw)


def write_view(results_dir: Path, out: Optional[Path] = None, variant: Optional[str] = None) -> tuple[Path, int]:
    """Write the page for ``results_dir`` (``out``: default ``<results_dir>/view.html``) atomically.

    Returns the path and its size in bytes.  Raises :class:`ViewError` for a folder, variant or output that
    cannot be used.
    """
    out = html_out(Path(out) if out is not None else Path(results_dir) / "view.html")
    page = view_html(results_dir, variant)
    return out, write_atomically(out, page)
