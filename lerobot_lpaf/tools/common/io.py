"""Small file helpers shared by the tools: atomic writes (a crash never leaves a half-written result) and
policy labels."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temp file in the same folder and an atomic rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return path


def atomic_save_figure(fig: Any, path: str | Path, **savefig_kwargs: Any) -> Path:
    """Save a matplotlib figure as PNG through a temp file and an atomic rename, then close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fig.savefig(tmp, format="png", **savefig_kwargs)
    plt.close(fig)
    tmp.replace(path)
    return path


def atomic_write_json(path: str | Path, payload: Any) -> Path:
    """JSON version of :func:`atomic_write_text` (indented, keys kept in insertion order)."""
    return atomic_write_text(path, json.dumps(payload, indent=2) + "\n")


def policy_label(path: str) -> str:
    """A short label for a policy path: ``runs/x/train/lpaf_mlp/checkpoints/last/pretrained_model`` ->
    ``lpaf_mlp``; a Hub id keeps its name part."""
    parts = [p for p in Path(path).parts if p not in ("pretrained_model", "last", "checkpoints")]
    parts = [p for p in parts if not p.isdigit()]
    return parts[-1] if parts else str(path)
