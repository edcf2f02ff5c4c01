"""Paths in what ships or is published, written so that they name nothing of the machine that made them.

A published result (``summary.json``, ``results.md``, ``results.csv``, README blocks) and a shipped checkpoint
(``config.json``, ``train_config.json``, the model card) are read on other machines: an absolute path of the
machine that made them (``/home/me/lerobot-lpaf/runs/x/train/...``) tells a reader nothing and leaks the machine.
:func:`portable_text` rewrites each absolute path to one relative to the repository (``runs/x/train/...``) when
it lies inside it, else relative to the run folder, named by its folder name (``x/train/...``), else from its
last ``runs`` folder on (``runs/y/train/...``: another run, in another checkout or worktree, as ``lpaf-reproduce``
names its output folders), else under the user's home as ``~/...``. Relative paths and URLs are left alone.
"""

from __future__ import annotations

import re
import shutil
from collections.abc import Mapping
from pathlib import Path

from lerobot_lpaf.paths import REPO_ROOT

# An absolute POSIX path: "/" and a name, not preceded by a name character, a ":" (URLs) or another "/".
ABSOLUTE_PATH = re.compile(r"(?<![\w.:/~})\]$*>+-])/(?:[\w.+@-]+/)*[\w.+@-]+/?")
TEXT_SUFFIXES = (".json", ".md", ".csv", ".txt", ".yaml", ".yml")


def anchors_for(run_dir: Path | None = None) -> dict[str, str]:
    """The absolute prefixes to rewrite and what each becomes, longest first: the run folder (relative to the
    repository when inside it, else its folder name), the repository (nothing) and the home folder (``~``)."""
    out: dict[str, str] = {}
    if run_dir is not None:
        run = Path(run_dir).resolve()
        try:
            out[str(run)] = str(run.relative_to(REPO_ROOT))
        except ValueError:
            out[str(run)] = run.name
    out[str(REPO_ROOT)] = ""
    out[str(Path.home().resolve())] = "~"
    return dict(sorted(out.items(), key=lambda kv: -len(kv[0])))


def portable_path(path: str, anchors: Mapping[str, str]) -> str:
    """``path`` with its longest matching absolute prefix of ``anchors`` replaced, else from its last ``runs``
    folder on (the home folder's anchor comes after that), else itself."""
    home = {prefix: short for prefix, short in anchors.items() if short == "~"}
    for prefix, short in anchors.items():
        if short == "~":
            continue
        if path == prefix:
            return short or "."
        if path.startswith(prefix.rstrip("/") + "/"):
            rest = path[len(prefix.rstrip("/")) + 1 :]
            return f"{short}/{rest}" if short else rest
    parts = path.split("/")
    if "runs" in parts[1:-1]:
        return "/".join(parts[len(parts) - 1 - parts[::-1].index("runs") :])
    for prefix, short in home.items():
        if path == prefix or path.startswith(prefix.rstrip("/") + "/"):
            return short + path[len(prefix.rstrip("/")) :]
    return path


def portable_text(text: str, run_dir: Path | None = None) -> str:
    """``text`` with every absolute path under the run folder, the repository or the home folder rewritten (see
    the module docstring); other absolute paths (``/dev/null``, system files) are left as they are."""
    anchors = anchors_for(run_dir)
    return ABSOLUTE_PATH.sub(lambda m: portable_path(m.group(0), anchors), text)


def absolute_paths(text: str, allowed: tuple[str, ...] = ("/dev/null", "/usr/bin/env")) -> list[str]:
    """The absolute paths ``text`` names (``allowed`` ones aside): what :func:`portable_text` could not place."""
    return [p for p in ABSOLUTE_PATH.findall(text) if p not in allowed]


def copy_portable(src: Path, dest: Path, run_dir: Path | None = None) -> None:
    """Copy ``src`` to ``dest``; a text file (:data:`TEXT_SUFFIXES`) with its paths made portable."""
    if src.suffix in TEXT_SUFFIXES:
        with open(src, newline="") as f:  # newline="": a CSV's \r\n line ends are kept as they are
            text = portable_text(f.read(), run_dir)
        with open(dest, "w", newline="") as f:
            f.write(text)
        shutil.copystat(src, dest)
    else:
        shutil.copy2(src, dest)
