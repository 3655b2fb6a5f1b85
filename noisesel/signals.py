"""The names of every signal: message fields and FMU variables, defined once.

The in-process simulator, the FMU slave, the FMU exporter and the
co-simulation master all take their names from here.  A message carries the
paper's four signals (:data:`MESSAGE`) plus any that the scenario's estimator
declares (:meth:`noisesel.components.base.Component.message_signals`); :func:`message_signals`
gives the full list for a config.

FMU variable names (``k`` is a 0-based joint index, ``j`` a 1-based agent):

==========================  =====================================================
``y[k]``                    the agent's measurement, input
``leader.q|qd|qdd[k]``      the leader's reference, inputs
``neighbor<j>.<signal>[k]`` neighbour ``j``'s message, inputs
``message.<signal>[k]``     the agent's own message, outputs
``estimate.q|qd[k]``        the agent's filter estimate, outputs
``tau[k]``                  the agent's torque, outputs
``neighbor<j>.selection[k]`` the selection weight Ω it gives neighbour ``j``, outputs
``<section>.<field>[k]``    a tunable parameter (the TOML path of its field)
==========================  =====================================================

FMI indices are 1-based, so ``[k]`` is written ``[k + 1]``.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Signal", "MESSAGE", "LEADER", "ESTIMATE", "message_signals", "y", "leader", "neighbor", "message",
           "estimate", "tau", "selection", "parameter", "index", "is_measurement", "is_reference", "after_update",
           "after_control", "neighbor_of"]


@dataclass(frozen=True)
class Signal:
    """A per-joint signal: its name, FMI unit and description."""

    name: str
    unit: str
    description: str


#: the paper's message: what each agent transmits (section 3.2)
MESSAGE: tuple[Signal, ...] = (
    Signal("q", "rad", "position"),
    Signal("qd", "rad/s", "velocity"),
    Signal("qdd_hat", "rad/s2", "estimated acceleration"),
    Signal("noise_level", "rad2", "noise level omega (eq. 15)"),
)

#: the leader's reference
LEADER: tuple[Signal, ...] = (
    Signal("q", "rad", "leader position q0"),
    Signal("qd", "rad/s", "leader velocity qd0"),
    Signal("qdd", "rad/s2", "leader acceleration qdd0"),
)

#: the filter estimate an FMU exposes
ESTIMATE: tuple[Signal, ...] = (
    Signal("q", "rad", "filter estimate of q"),
    Signal("qd", "rad/s", "filter estimate of qd"),
)


def message_signals(cfg) -> tuple[Signal, ...]:
    """Every message signal of a config: the paper's four, then the estimator's own."""
    extra = tuple(cfg.estimator.message_signals())
    clash = {s.name for s in extra} & {s.name for s in MESSAGE}
    if clash:
        raise ValueError(f"estimator kind {cfg.estimator.kind!r} redefines message signals {sorted(clash)}")
    return MESSAGE + extra


def index(k: int) -> str:
    """The FMI index suffix of 0-based joint ``k``."""
    return f"[{k + 1}]"


def y(k: int) -> str:
    return f"y{index(k)}"


def leader(name: str, k: int) -> str:
    return f"leader.{name}{index(k)}"


def neighbor(j: int, name: str, k: int) -> str:
    return f"neighbor{j}.{name}{index(k)}"


def message(name: str, k: int) -> str:
    return f"message.{name}{index(k)}"


def estimate(name: str, k: int) -> str:
    return f"estimate.{name}{index(k)}"


def tau(k: int) -> str:
    return f"tau{index(k)}"


def selection(j: int, k: int) -> str:
    return f"neighbor{j}.selection{index(k)}"


def parameter(section: str, path: str, k: int | None = None) -> str:
    """The FMU name of a tunable parameter: its TOML path, with a joint index for per-joint ones."""
    return f"{section}.{path}" + ("" if k is None else index(k))


def unindexed(name: str) -> str:
    """An FMU variable's name without its joint index: the FMI 3 array that scalar ``name`` belongs to."""
    return name.split("[", 1)[0]


def is_measurement(name: str) -> bool:
    """Whether FMU variable ``name`` is a component of the measurement ``y``."""
    return name.startswith("y[")


def is_reference(name: str) -> bool:
    """Whether FMU variable ``name`` is an input of the control step (leader or neighbour)."""
    return name.startswith(("leader.", "neighbor")) and ".selection[" not in name


def after_update(name: str) -> bool:
    """Whether output ``name`` follows from the measurement alone (the message and the estimate)."""
    return name.startswith(("message.", "estimate."))


def after_control(name: str) -> bool:
    """Whether output ``name`` is computed by the control step (the torque and the selection)."""
    return name.startswith("tau[") or ".selection[" in name


def neighbor_of(name: str) -> int | None:
    """The agent number ``j`` of a ``neighbor<j>.…`` variable name, else None."""
    if not name.startswith("neighbor"):
        return None
    head = name[len("neighbor"):].split(".", 1)[0]
    return int(head) if head.isdigit() else None
