"""Shared base for every user-settable configuration model: frozen, strict about unknown keys."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class Config(BaseModel):
    """Base of all mission models: frozen, ``extra="forbid"``, documented fields."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True)
