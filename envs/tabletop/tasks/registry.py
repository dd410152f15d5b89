"""The task registry: ``TASKS`` (name -> Task subclass) and ``register``."""

from __future__ import annotations

from .base import Task

__all__ = ["TASKS", "register"]

TASKS: dict[str, type[Task]] = {}


def register(cls: type[Task]) -> type[Task]:
    """Add a ``Task`` subclass to ``TASKS`` under ``cls.name`` (usable as a decorator)."""
    if not (isinstance(cls, type) and issubclass(cls, Task)):
        raise TypeError(f"register: expected a Task subclass, got {cls!r}")
    TASKS[cls.name] = cls
    return cls
