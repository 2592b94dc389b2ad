"""Every error the project raises on purpose.

A bad input names the file, the field and the fix: build messages with :func:`where`.
"""

from __future__ import annotations


class HiMemVLNError(Exception):
    """Base class: catch this to handle any error the project raises on purpose."""


class DatasetError(HiMemVLNError, ValueError):
    """An episode or ground-truth file is unreadable or does not match the R2R-CE format."""


class ConfigError(HiMemVLNError, ValueError):
    """A configuration key or value is unknown or invalid."""


class UnknownNameError(ConfigError, KeyError):
    """A registered component name (navigator, encoder, ...) does not exist."""

    def __init__(self, kind: str, name: str, available: list[str] | tuple[str, ...]) -> None:
        self.kind, self.name, self.available = kind, name, tuple(available)
        super().__init__(f"Unknown {kind} {name!r}. Available: {', '.join(self.available)}")

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class EnvError(HiMemVLNError, RuntimeError):
    """The environment cannot run an episode (start off the navigable area, bad scene spec)."""


class MissingExtraError(HiMemVLNError, ImportError):
    """An optional dependency is missing; the message says what to install."""

    def __init__(self, feature: str, install: str) -> None:
        super().__init__(f"{feature} needs an optional dependency. Install it with: {install}")


class CheckpointError(HiMemVLNError, ValueError):
    """A model checkpoint is missing or its keys/shapes do not match the architecture."""


class LLMError(HiMemVLNError, RuntimeError):
    """The LLM server could not be reached or kept failing after the retries (this call)."""

    fatal = False  # the runner stops the whole run on an exception whose ``fatal`` is True


class LLMFatalError(LLMError):
    """No later call can succeed (the key is refused, the model cannot take the input)."""

    fatal = True


class TrajectoryError(HiMemVLNError, ValueError):
    """A saved trajectory record is malformed."""


def where(
    file: object,
    *,
    episode: object | None = None,
    field: str | None = None,
    line: int | None = None,
) -> str:
    """Location prefix for error messages: ``file:line: episode 7: field 'goals[0].radius'``."""
    parts = [str(file) + (f":{line}" if line is not None else "")]
    if episode is not None:
        parts.append(f"episode {episode}")
    if field is not None:
        parts.append(f"field {field!r}")
    return ": ".join(parts)
