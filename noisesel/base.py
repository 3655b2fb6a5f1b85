"""Base class of every configurable component.

A component is an immutable, validated description (a frozen pydantic model
that rejects unknown keys).  Its ``kind`` field selects the implementation
from TOML; ``build(...)`` returns the runtime object, which never
re-validates.  Evolving quantities never live on the component: they live in
explicit state containers owned by the runtime object's caller.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class Component(BaseModel):
    """Frozen, ``extra="forbid"`` pydantic model with a ``kind`` discriminator."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True)

    kind: str


class Section(BaseModel):
    """A frozen, ``extra="forbid"`` config section that is not pluggable."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True)
