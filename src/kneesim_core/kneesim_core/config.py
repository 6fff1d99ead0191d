"""Loading YAML configuration into validated pydantic models.

Every configuration file of the project (subjects, tasks, controller, tuner) is
read through :func:`load_model`, so a malformed or out-of-range file is refused
with one message that names the file and the offending field, e.g.::

    config/subjects/AB1.yaml: body.mass_kg: Input should be greater than 30
"""

from __future__ import annotations

from pathlib import Path
from typing import TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

ModelT = TypeVar("ModelT", bound=BaseModel)


class ConfigError(ValueError):
    """A configuration file or mapping that cannot be used, with the field that is wrong."""


class StrictModel(BaseModel):
    """Base for configuration models: unknown keys are errors, values are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def format_validation_error(error: ValidationError, source: str) -> str:
    """One line per problem: ``source: dotted.field: message``."""
    lines = []
    for item in error.errors():
        field = ".".join(str(part) for part in item["loc"]) or "<root>"
        lines.append(f"{source}: {field}: {item['msg']}")
    return "\n".join(lines)


def validate_mapping(model: type[ModelT], data: object, source: str = "<mapping>") -> ModelT:
    """Validate an already-parsed mapping, raising :class:`ConfigError` on failure."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: <root>: expected a mapping, got {type(data).__name__}")
    try:
        return model.model_validate(data)
    except ValidationError as error:
        raise ConfigError(format_validation_error(error, source)) from None


def load_model(model: type[ModelT], path: str | Path) -> ModelT:
    """Read a YAML file and validate it against ``model``.

    Raises
    ------
    ConfigError
        If the file is missing, is not valid YAML, or fails validation; the
        message names the file and the field.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise ConfigError(f"{path}: cannot read: {error.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        raise ConfigError(f"{path}: not valid YAML{where}: {error}") from None
    return validate_mapping(model, data, str(path))
