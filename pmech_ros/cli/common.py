"""What every pmech subcommand shares: the user-error type and config loading with --set."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..core import params as P


class UsageError(Exception):
    """A bad argument or file: printed as one line, exit code 2."""


class Interrupted(Exception):
    """Ctrl-C: the message says what was kept (exit code 130)."""


class LostControl(Exception):
    """A cell run that stopped (loss of control, deadline) or went to FAULT: the summary was
    written and printed; one line says why (exit code 3)."""


def config_paths(config: str | Sequence[str] | None) -> list[Path]:
    """``--config`` (repeatable: each file overlays the ones before it), found as
    `cell_spec.find_config` finds one; none given: paper.yaml."""
    from .cell_spec import find_config
    names = [config] if isinstance(config, str) else list(config or ["paper.yaml"])
    return [find_config(n) for n in names]


def load_config(config: str | Sequence[str] | None, sets: list[str] | None = None
                ) -> dict[str, Any]:
    """The config file(s), with ``--set KEY=VALUE`` overrides (values parsed as YAML)."""
    p = P.load_files(config_paths(config))
    changes = {}
    for item in sets or []:
        key, sep, raw = item.partition("=")
        if not sep:
            raise UsageError(f"--set {item!r}: expected KEY=VALUE")
        changes[key.strip()] = P.yaml_load(raw)
    return P.override(p, **changes) if changes else p
