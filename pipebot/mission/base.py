"""Shared base for every user-settable configuration model: frozen, strict about unknown keys."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class FieldError(ValueError):
    """A model-level check that concerns one field: the mission loader reports it at that field.

    Raise it from a ``model_validator`` as ``FieldError("network", "give route or network, not
    both")``; ``str(error)`` is the message alone.
    """

    def __init__(self, field: str, message: str):
        super().__init__(message)
        self.field = field


class Config(BaseModel):
    """Base of all mission models: frozen, ``extra="forbid"``, finite numbers, documented fields."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True,
                              allow_inf_nan=False)
