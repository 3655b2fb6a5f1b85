"""Robot dynamics from a URDF, through Pinocchio, batched over leading axes.

:class:`RobotModel` pairs an immutable Pinocchio ``Model`` with reusable
workspaces (a ``Data`` and a ``ModelPool`` for the parallel ABA).  Every
public method accepts arrays whose *last* axis is the joint axis and any
number of leading (batch) axes, e.g. ``q`` of shape ``(n_agents, n_sigma, nv)``.

The URDF is read three times, each for what it does best:

* the XML is parsed strictly first, so that a malformed file gives a clear
  error instead of a "recovered" half model;
* yourdfpy validates the file and provides joint names and limits;
* Pinocchio builds the dynamic model.
"""

from __future__ import annotations

import copy
import difflib
import functools
import importlib.metadata
import os
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pinocchio as pin

from noisesel.errors import ConfigError, Problem

__all__ = ["RobotModel", "example_robots", "example_robot_table", "find_example_robot"]

#: Short names, as the historical example-robot-data loader spelled them,
#: for URDF files whose stem is not the name users type.
_EXAMPLE_ALIASES: dict[str, str] = {
    "ur3": "ur3_robot",
    "ur5": "ur5_robot",
    "ur10": "ur10_robot",
    "ur3_limited": "ur3_joint_limited_robot",
    "ur5_limited": "ur5_joint_limited_robot",
    "ur10_limited": "ur10_joint_limited_robot",
}


#: Smallest batch for which the ABA uses more than one thread (measured: on
#: 2 cores, 2 threads win from about 16 items on the Omni).
_PARALLEL_MIN_BATCH = 16


# --------------------------------------------------------------------------
# example-robot-data discovery
# --------------------------------------------------------------------------
def _example_robot_roots() -> list[Path]:
    """Folders that may hold example-robot-data's ``robots/`` tree.

    example-robot-data >= 6 ships only data, installed under Pinocchio's
    cmeel prefix (``site-packages/cmeel.prefix/share/example-robot-data``),
    and no Python loader.  We ask the installed distribution for its files
    first; if that fails (e.g. a system package), we look for the cmeel
    prefix on ``sys.path`` and in ``$EXAMPLE_ROBOT_DATA_DIR``.
    """
    roots: list[Path] = []
    env = os.environ.get("EXAMPLE_ROBOT_DATA_DIR")
    if env:
        roots.append(Path(env))
    try:
        for f in importlib.metadata.distribution("example-robot-data").files or []:
            parts = Path(str(f)).parts
            if "robots" in parts and parts[-1].endswith(".urdf"):
                idx = parts.index("robots")
                roots.append(Path(str(f.locate())).parents[len(parts) - idx - 1])
                break
    except importlib.metadata.PackageNotFoundError:
        pass
    for entry in sys.path:
        cand = Path(entry) / "cmeel.prefix" / "share" / "example-robot-data"
        if cand.is_dir():
            roots.append(cand)
    # de-duplicate, keep order
    seen: set[Path] = set()
    out = []
    for r in roots:
        r = r.resolve()
        if r not in seen and (r / "robots").is_dir():
            seen.add(r)
            out.append(r)
    return out


@functools.lru_cache(maxsize=1)
def example_robots() -> dict[str, Path]:
    """Map every nameable example-robot-data robot to its URDF file.

    A robot is named by its URDF file stem (``z1``, ``so101``,
    ``double_pendulum``), or by the short alias the historical loader used
    (``ur5`` for ``ur5_robot``).
    """
    found: dict[str, Path] = {}
    for root in _example_robot_roots():
        for urdf in sorted((root / "robots").glob("*/urdf/*.urdf")):
            found.setdefault(urdf.stem, urdf)
    for alias, stem in _EXAMPLE_ALIASES.items():
        if stem in found:
            found.setdefault(alias, found[stem])
    return dict(sorted(found.items()))


class _quiet_stderr:
    """Silence C/C++ writes to file descriptor 2 (not only Python's sys.stderr)."""

    def __enter__(self):
        try:
            sys.stderr.flush()
            self._saved = os.dup(2)
            self._null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(self._null, 2)
        except OSError:  # pragma: no cover - no fd 2
            self._saved = None
        return self

    def __exit__(self, *exc):
        if self._saved is not None:
            os.dup2(self._saved, 2)
            os.close(self._saved)
            os.close(self._null)
        return False


def example_robot_table() -> list[dict]:
    """Name, DOF and joints of every example-robot-data robot, as noisesel would load it.

    A robot with joints that noisesel does not support (continuous or
    multi-DOF joints) is listed with a note instead of a DOF.
    """
    rows = []
    seen: dict[Path, str] = {}
    for name, path in example_robots().items():
        alias_of = seen.get(path)
        seen.setdefault(path, name)
        try:
            with _quiet_stderr():  # urdfdom prints parser complaints straight to fd 2
                model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # pragma: no cover - depends on the installed data
            rows.append({"name": name, "dof": None, "joints": [], "note": f"cannot load: {exc}"})
            continue
        joints = [model.names[j] for j in range(1, model.njoints)]
        bad = [model.names[j] for j in range(1, model.njoints) if model.joints[j].nq != 1 or model.joints[j].nv != 1]
        note = f"same file as {alias_of!r}" if alias_of else ""
        if bad:
            note = (note + "; " if note else "") + f"unsupported joints: {', '.join(bad[:3])}"
        rows.append({"name": name, "dof": None if bad else int(model.nv), "joints": joints, "note": note})
    return rows


def find_example_robot(name: str) -> Path:
    """Return the URDF path of the example-robot-data robot ``name``.

    Raises
    ------
    ConfigError
        If no such robot is installed; the message suggests close names.
    """
    robots = example_robots()
    if name in robots:
        return robots[name]
    if not robots:
        raise ConfigError(
            Problem("robot", f"'{name}' is neither a URDF file nor a robot name, and no "
                    "example-robot-data installation was found (pip install example-robot-data)")
        )
    close = difflib.get_close_matches(name, list(robots), n=3)
    hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    raise ConfigError(
        Problem("robot", f"'{name}' is neither a URDF file nor a known example-robot-data robot{hint} "
                "(`noisesel robots` lists them)")
    )


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
#: a URDF noisesel reads is a regular file of at most this many bytes (example-robot-data's largest: 80 kB)
MAX_URDF_BYTES = 64 * 1024 ** 2


def _check_urdf_file(path: Path, where: str) -> None:
    """A URDF must be a regular, non-empty file of sane size (not a device, a folder or /proc/self/mem)."""
    import stat

    try:
        st = path.stat()
    except OSError as exc:
        why = "URDF file not found" if isinstance(exc, FileNotFoundError) else f"cannot be read ({exc.strerror or exc})"
        raise ConfigError(Problem(where, why)) from None
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(Problem(where, "is not a regular file (a URDF is an XML file)"))
    if st.st_size == 0 or st.st_size > MAX_URDF_BYTES:
        raise ConfigError(Problem(where, f"is {st.st_size} bytes; a URDF is a non-empty XML file of at most "
                                  f"{MAX_URDF_BYTES // 1024 ** 2} MB"))


def _cache_dir() -> Path:
    """Where noisesel keeps what it derived from files it read (``NOISESEL_CACHE_DIR``, else the user's cache)."""
    import os

    env = os.environ.get("NOISESEL_CACHE_DIR")
    base = Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "noisesel"
    return base


def _urdf_info(path: Path) -> dict:
    """What noisesel needs from yourdfpy's reading of a URDF: its name, each joint's limits
    ``(lower, upper, effort, velocity)`` and the links without an inertial; the file is validated.

    yourdfpy imports trimesh, about a second; a URDF that validated once is remembered by the digest of
    its bytes and the yourdfpy version (a failure is never cached, so its message is always fresh).
    """
    import hashlib
    import importlib.metadata
    import json

    data = path.read_bytes()
    try:
        version = importlib.metadata.version("yourdfpy")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - a dependency
        version = "?"
    key = hashlib.sha256(data + b"\0" + version.encode()).hexdigest()
    cached = _cache_dir() / "urdf" / f"{key}.json"
    try:
        info = json.loads(cached.read_text())
        if isinstance(info, dict) and {"name", "limits", "links_without_inertial"} <= set(info):
            return info
    except (OSError, ValueError):
        pass
    ydf = RobotModel._load_yourdfpy(path)
    limits = {}
    for j in ydf.robot.joints:
        lim = getattr(j, "limit", None)
        if lim is not None:
            limits[j.name] = [None if v is None else float(v) for v in (lim.lower, lim.upper, lim.effort, lim.velocity)]
    info = {"name": ydf.robot.name, "limits": limits,
            "links_without_inertial": [lk.name for lk in ydf.robot.links if lk.inertial is None]}
    try:  # a cache that cannot be written only costs the second next time
        from noisesel.files import write_atomic

        cached.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(cached, json.dumps(info))
    except OSError:
        pass
    return info


def _is_flat(a, nv: int) -> bool:
    return type(a) is np.ndarray and a.ndim == 2 and a.shape[1] == nv and a.dtype == np.float64 \
        and a.flags.c_contiguous
def _gravity_vector(gravity: float | Sequence[float]) -> np.ndarray:
    g = np.asarray(gravity, dtype=float)
    if g.ndim == 0:
        return np.array([0.0, 0.0, -float(g)])
    if g.shape != (3,):
        raise ConfigError(Problem("robot.gravity", f"must be a number or a 3-vector, got shape {g.shape}"))
    return g.copy()


@dataclass(frozen=True)
class JointLimits:
    """Limits of the actuated joints, in Pinocchio's joint order.

    Arrays have shape ``(nv,)``; ``inf`` where the URDF states no limit.
    """

    lower: np.ndarray
    upper: np.ndarray
    effort: np.ndarray
    velocity: np.ndarray


# --------------------------------------------------------------------------
# the model
# --------------------------------------------------------------------------
class RobotModel:
    """Rigid-body dynamics of a fixed-base robot, batched over leading axes.

    Build one with :meth:`load` (a URDF path or an example-robot-data name),
    :meth:`from_urdf` or :meth:`from_example`.

    Parameters
    ----------
    urdf:
        Path of the URDF file.
    locked_joints:
        Joints to remove from the model, held at a fixed position: a mapping
        ``name -> position`` (rad or m), or a sequence of names held at 0.
    gravity:
        Gravity magnitude along ``-z`` (m/s^2), or a 3-vector in the base frame.
    threads:
        Threads for the batched ABA/RNEA (``pinocchio.abaInParallel``).  The
        default is 1: on a busy machine Pinocchio's OpenMP threads contend
        with other work and a run can become many times slower (measured:
        35x with two other processes on 2 cores).  Raise it on an idle
        machine with large batches (``docs/performance.md``).
    name:
        A display name; defaults to the URDF's robot name.

    Notes
    -----
    Only joints with a scalar coordinate (revolute with limits, prismatic)
    are supported, so that ``q`` and ``v`` both live in ``R^nv``.
    """

    def __init__(
        self,
        urdf: str | Path,
        *,
        locked_joints: Mapping[str, float] | Sequence[str] = (),
        gravity: float | Sequence[float] = 9.81,
        threads: int | None = None,
        name: str | None = None,
    ) -> None:
        path = Path(urdf)
        where = str(path) if len(str(path)) <= 300 else str(path)[:297] + "..."
        _check_urdf_file(path, where)
        self.source = path.resolve()
        try:
            ET.parse(path)
        except ET.ParseError as exc:
            raise ConfigError(Problem(where, f"malformed XML ({exc})")) from None
        except (OSError, RecursionError) as exc:
            raise ConfigError(Problem(where, f"cannot be read as XML ({exc})")) from None

        info = _urdf_info(path)
        try:
            full = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # Pinocchio raises a bare RuntimeError/ValueError
            raise ConfigError(Problem(where, f"Pinocchio cannot build a model: {exc}")) from None

        if isinstance(locked_joints, Mapping):
            locked = {str(k): float(v) for k, v in locked_joints.items()}
        else:
            locked = {str(k): 0.0 for k in locked_joints}
        model = self._lock(full, locked, where)
        bad = [
            f"'{model.names[j]}' ({model.joints[j].shortname()})"
            for j in range(1, model.njoints)
            if model.joints[j].nq != 1 or model.joints[j].nv != 1
        ]
        if bad:
            raise ConfigError(
                Problem(where, "noisesel needs joints with one scalar coordinate (revolute with limits, "
                        f"or prismatic); unsupported: {', '.join(bad)}")
            )
        if model.nv == 0:
            raise ConfigError(Problem(where, "the robot has no actuated joint"))
        model.gravity.linear = _gravity_vector(gravity)

        self.model: pin.Model = model
        self.name = name or info["name"] or path.stem
        self.locked_joints = dict(locked)
        self.joint_names: tuple[str, ...] = tuple(model.names[j] for j in range(1, model.njoints))
        self.limits = self._limits(info, where)
        self.threads = max(1, int(threads if threads is not None else 1))
        self._data = model.createData()
        self._pool = pin.ModelPool(model, self.threads)
        self._triu = np.triu_indices(model.nv, 1)
        self._zeros: dict = {}
        self._check_inertia(info, where)

    # ----------------------------------------------------------- builders
    def with_scaled_inertias(self, factor: float) -> "RobotModel":
        """The same robot with every link's spatial inertia times ``factor``.

        Mass and rotational inertia scale together and the centres of mass stay:
        the model of a robot whose links are all ``factor`` times as dense.  Used
        for model mismatch (``robot.model_mass_scale``); ``factor = 1`` returns
        ``self``.
        """
        if factor == 1.0:
            return self
        twin = copy.copy(self)
        for derived in ("_native_model", "_scaled_twins"):  # caches of this model, not of the twin's
            twin.__dict__.pop(derived, None)
        model = pin.Model(self.model)
        for j in range(1, model.njoints):
            inertia = model.inertias[j]
            model.inertias[j] = pin.Inertia(factor * inertia.mass, inertia.lever, factor * inertia.inertia)
        twin.model = model
        twin._data = model.createData()
        twin._pool = pin.ModelPool(model, self.threads)
        twin._zeros = {}
        twin.name = f"{self.name} (inertias x{factor:g})"
        return twin

    @classmethod
    def from_urdf(cls, path: str | Path, **kwargs) -> "RobotModel":
        """Build from a URDF file (same keywords as the constructor)."""
        return cls(path, **kwargs)

    @classmethod
    def from_example(cls, name: str, **kwargs) -> "RobotModel":
        """Build from an example-robot-data robot name such as ``ur5`` or ``z1``."""
        kwargs.setdefault("name", name)
        return cls(find_example_robot(name), **kwargs)

    @classmethod
    def load(cls, source: str | Path, *, base_dir: str | Path | None = None, **kwargs) -> "RobotModel":
        """Build from a URDF path or, failing that, an example-robot-data name.

        A relative path is taken relative to ``base_dir`` (e.g. the folder of
        the config file that names it).  A string that is not an existing file
        and has no ``.urdf`` suffix is looked up as an example-robot-data name.
        """
        p = Path(source)
        if base_dir is not None and not p.is_absolute():
            p = Path(base_dir) / p
        if p.is_file() or str(source).endswith(".urdf") or os.sep in str(source):
            return cls.from_urdf(p, **kwargs)
        return cls.from_example(str(source), **kwargs)

    # ----------------------------------------------------------- properties
    @property
    def nv(self) -> int:
        """Number of actuated degrees of freedom (``m`` in the paper)."""
        return int(self.model.nv)

    dof = nv

    @property
    def gravity_vector(self) -> np.ndarray:
        """Gravity in the base frame, shape ``(3,)`` (m/s^2)."""
        return np.array(self.model.gravity.linear)

    def __repr__(self) -> str:
        locked = f", locked={sorted(self.locked_joints)}" if self.locked_joints else ""
        return f"RobotModel({self.name!r}, nv={self.nv}, joints={list(self.joint_names)}{locked})"

    # ----------------------------------------------------------- dynamics
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia matrix ``M(q)``, symmetrised.

        Pinocchio's ``crba`` fills only the upper triangle; we mirror it.

        Parameters
        ----------
        q : array, shape ``(..., nv)`` (rad or m)

        Returns
        -------
        array, shape ``(..., nv, nv)`` (kg m^2)
        """
        qf, lead = self._flat(q)
        out = np.empty((qf.shape[0], self.nv, self.nv))
        for b in range(qf.shape[0]):
            out[b] = pin.crba(self.model, self._data, qf[b])
        iu = self._triu
        out[:, iu[1], iu[0]] = out[:, iu[0], iu[1]]
        return out.reshape(lead + (self.nv, self.nv))

    def coriolis_matrix(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Coriolis/centrifugal matrix ``C(q, v)`` with ``dM/dt - 2C`` skew.

        Shapes ``(..., nv)`` in, ``(..., nv, nv)`` out (kg m^2 / s).
        """
        qf, lead = self._flat(q)
        vf, _ = self._flat(v, lead)
        out = np.empty((qf.shape[0], self.nv, self.nv))
        for b in range(qf.shape[0]):
            out[b] = pin.computeCoriolisMatrix(self.model, self._data, qf[b], vf[b])
        return out.reshape(lead + (self.nv, self.nv))

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Generalised gravity ``g(q)``, shape ``(..., nv)`` (N m)."""
        qf, lead = self._flat(q)
        out = np.empty_like(qf)
        for b in range(qf.shape[0]):
            out[b] = pin.computeGeneralizedGravity(self.model, self._data, qf[b])
        return out.reshape(lead + (self.nv,))

    def nonlinear_effects(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``C(q, v) v + g(q)``, shape ``(..., nv)`` (N m)."""
        qf, lead = self._flat(q)
        vf, _ = self._flat(v, lead)
        out = np.empty_like(qf)
        for b in range(qf.shape[0]):
            out[b] = pin.nonLinearEffects(self.model, self._data, qf[b], vf[b])
        return out.reshape(lead + (self.nv,))

    def inverse_mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """``M(q)⁻¹`` by Pinocchio's ``computeMinverse``, symmetrised by copying its upper triangle.

        Shapes ``(B, nv)`` in, ``(B, nv, nv)`` out (1 / (kg m²)).
        """
        qf, lead = self._flat(q)
        out = np.empty((qf.shape[0], self.nv, self.nv))
        lower = np.tril_indices(self.nv, -1)
        for b in range(qf.shape[0]):
            Mi = pin.computeMinverse(self.model, self._data, qf[b])
            out[b] = Mi
            out[b][lower] = Mi.T[lower]
        return out.reshape(lead + (self.nv, self.nv))

    def bias_forces(self, q: np.ndarray, v: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``C(q, v) v + g(q)`` by RNEA with zero acceleration, batched like :meth:`inverse_dynamics`."""
        zeros = self._zeros.get(np.shape(q))
        if zeros is None:
            zeros = self._zeros[np.shape(q)] = np.zeros(np.shape(q))
        return self._batched(pin.rneaInParallel, q, v, zeros, out)

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray,
                         out: np.ndarray | None = None) -> np.ndarray:
        """Joint accelerations by the articulated-body algorithm.

        All items go through one ``pinocchio.abaInParallel`` call, whatever
        the batch size, so that an item's result does not depend on what it
        was batched with (the FMU, with one agent, and the simulator, with n,
        then agree bit for bit).

        Parameters
        ----------
        q, v, tau : arrays, shape ``(..., nv)``
        out : optional array, shape ``(..., nv)``, C-contiguous, written in place

        Returns
        -------
        array, shape ``(..., nv)`` (rad/s^2 or m/s^2)
        """
        return self._batched(pin.abaInParallel, q, v, tau, out)

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                         out: np.ndarray | None = None) -> np.ndarray:
        """Torques ``M(q) a + C(q, v) v + g(q)`` by the recursive Newton-Euler algorithm.

        Batched like :meth:`forward_dynamics` (``pinocchio.rneaInParallel``).
        Shapes ``(..., nv)`` in and out (N m).
        """
        return self._batched(pin.rneaInParallel, q, v, a, out)

    def _batched(self, fn, q, v, x, out):
        nv = self.model.nv
        if (out is not None and _is_flat(q, nv) and _is_flat(v, nv) and _is_flat(x, nv) and _is_flat(out, nv)
                and q.shape == v.shape == x.shape == out.shape):
            # the hot path: (B, nv) contiguous float64 arrays go straight to Pinocchio
            fn(self.threads if q.shape[0] >= _PARALLEL_MIN_BATCH else 1, self._pool, q.T, v.T, x.T, out.T)
            return out
        qf, lead = self._flat(q)
        vf, _ = self._flat(v, lead)
        xf, _ = self._flat(x, lead)
        if out is None:
            res = np.empty_like(qf)
        else:
            if not out.flags.c_contiguous or out.shape != lead + (self.nv,):
                raise ValueError(f"out must be C-contiguous with shape {lead + (self.nv,)}")
            res = out.reshape(qf.shape)  # a view, since out is contiguous
        # threads only pay off on larger batches; results are bit-identical either way
        threads = self.threads if qf.shape[0] >= _PARALLEL_MIN_BATCH else 1
        fn(threads, self._pool, qf.T, vf.T, xf.T, res.T)
        return res.reshape(lead + (self.nv,)) if out is None else out

    # ----------------------------------------------------------- internals
    def _flat(self, x: np.ndarray, lead: tuple[int, ...] | None = None) -> tuple[np.ndarray, tuple[int, ...]]:
        if type(x) is np.ndarray and x.dtype == np.float64 and x.flags.c_contiguous:
            a = x  # the hot path: no copy, no conversion
        else:
            a = np.ascontiguousarray(x, dtype=float)
        if a.shape[-1:] != (self.model.nv,):
            raise ValueError(f"expected last axis of size nv={self.model.nv}, got shape {a.shape}")
        if lead is not None and a.shape[:-1] != lead:
            a = np.ascontiguousarray(np.broadcast_to(a, lead + (self.model.nv,)))
        return a.reshape(-1, self.model.nv), a.shape[:-1]

    @staticmethod
    def _load_yourdfpy(path: Path):
        import logging

        import yourdfpy

        log = logging.getLogger("yourdfpy")
        records: list[str] = []

        class _Collect(logging.Handler):
            def emit(self, record: logging.LogRecord) -> None:  # pragma: no cover - trivial
                records.append(record.getMessage())

        handler = _Collect(level=logging.ERROR)
        log.addHandler(handler)
        old_propagate = log.propagate
        log.propagate = False
        try:
            ydf = yourdfpy.URDF.load(
                str(path), build_scene_graph=False, load_meshes=False, load_collision_meshes=False
            )
            ok = ydf.validate()
        except Exception as exc:
            raise ConfigError(Problem(str(path), f"not a valid URDF ({exc})")) from None
        finally:
            log.removeHandler(handler)
            log.propagate = old_propagate
        if not ok:
            detail = "; ".join(records) or "yourdfpy validation failed"
            raise ConfigError(Problem(str(path), f"not a valid URDF ({detail})"))
        return ydf

    @staticmethod
    def _lock(full: pin.Model, locked: dict[str, float], where: str) -> pin.Model:
        if not locked:
            return full
        names = [full.names[j] for j in range(1, full.njoints)]
        unknown = [n for n in locked if n not in names]
        if unknown:
            raise ConfigError(
                Problem("robot.locked_joints", f"unknown joint(s) {unknown} in {where}; joints are {names}")
            )
        q_ref = pin.neutral(full)
        ids = []
        for n, val in locked.items():
            jid = full.getJointId(n)
            jm = full.joints[jid]
            if jm.nq != 1:
                raise ConfigError(Problem("robot.locked_joints", f"joint '{n}' has {jm.nq} coordinates; "
                                          "only scalar joints can be locked at a value"))
            q_ref[jm.idx_q] = val
            ids.append(jid)
        return pin.buildReducedModel(full, ids, q_ref)

    def _limits(self, info: dict, where: str) -> JointLimits:
        lo, hi, eff, vel = (np.full(self.nv, np.inf) for _ in range(4))
        lo[:] = -np.inf
        for k, n in enumerate(self.joint_names):
            lim = info["limits"].get(n)
            if lim is None:
                continue
            lower, upper, effort, velocity = lim
            if lower is not None and upper is not None and upper > lower:
                lo[k], hi[k] = lower, upper
            if effort:
                eff[k] = effort
            if velocity:
                vel[k] = velocity
        return JointLimits(lo, hi, eff, vel)

    def _check_inertia(self, info: dict, where: str) -> None:
        """Reject models whose mass matrix is singular (e.g. missing inertials)."""
        lo = np.where(np.isfinite(self.limits.lower), self.limits.lower, -np.pi)
        hi = np.where(np.isfinite(self.limits.upper), self.limits.upper, np.pi)
        rng = np.random.default_rng(0)
        qs = np.vstack([(lo + hi) / 2, rng.uniform(lo, hi, size=(3, self.nv))])
        for q in qs:
            M = self.mass_matrix(q)
            w = np.linalg.eigvalsh(M)
            if not np.all(np.isfinite(w)) or w[0] <= 1e-12 * max(1.0, abs(w[-1])):
                weak = [self.joint_names[k] for k in np.flatnonzero(np.diag(M) <= 1e-12 * max(1.0, abs(w[-1])))]
                no_inertial = info["links_without_inertial"]
                detail = f"; joint(s) moving no inertia: {weak}" if weak else ""
                detail += f"; links without <inertial>: {no_inertial}" if no_inertial else ""
                raise ConfigError(
                    Problem(where, f"the mass matrix is singular (smallest eigenvalue {w[0]:.3g} at "
                            f"q={np.round(q, 3).tolist()}){detail}. Every moving link needs an <inertial>.")
                )
