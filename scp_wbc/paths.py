"""Where the project's data folders (robots/, tasks/, checkpoints/) live and how names resolve."""

from __future__ import annotations

import os
from pathlib import Path

from scp_wbc.config import ConfigError


def repo_root() -> Path:
    """Project root: ``$SCP_WBC_HOME`` if set, else the folder holding ``robots/`` above the package."""
    env = os.environ.get("SCP_WBC_HOME")
    if env:
        return Path(env).resolve()
    return Path(__file__).resolve().parent.parent


def robots_dir() -> Path:
    return repo_root() / "robots"


def tasks_dir() -> Path:
    return repo_root() / "tasks"


def checkpoints_dir() -> Path:
    return repo_root() / "checkpoints"


def _resolve(name_or_path: str | Path, folder: Path, kind: str) -> Path:
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.is_file() or "/" in str(name_or_path):
        if not p.is_file():
            raise ConfigError(f"{kind} file not found: {p}")
        return p.resolve()
    cand = folder / f"{name_or_path}.yaml"
    if cand.is_file():
        return cand
    known = sorted(f.stem for f in folder.glob("*.yaml"))
    raise ConfigError(f"unknown {kind} '{name_or_path}'; known: {known} (or give a path to a YAML file)")


def resolve_robot_file(name_or_path: str | Path) -> Path:
    """``iiwa14`` -> ``robots/iiwa14.yaml``; a path is checked and returned."""
    return _resolve(name_or_path, robots_dir(), "robot")


def resolve_task_file(name_or_path: str | Path) -> Path:
    """``whiteboard`` -> ``tasks/whiteboard.yaml``; a path is checked and returned."""
    return _resolve(name_or_path, tasks_dir(), "task")
