"""Where a result came from: the code state (commit, dirty tree, a fingerprint of the code a part depends on,
LeRobot's version) and the check that a finished part may be reused.

``lpaf-reproduce`` writes :func:`record_for` into each finished part's marker file and, when it meets a finished
part again, compares the recorded settings and code fingerprint with the current ones
(:func:`stale_reasons`). The fingerprint hashes only the source files the part depends on
(:data:`PART_SOURCES`), so a README-only commit does not invalidate trained policies, while a change of the
policy code does.
"""

from __future__ import annotations

import hashlib
import subprocess
from typing import Any

from lerobot_lpaf.paths import REPO_ROOT

# Source files (globs under the repository root) whose content decides each part's output.
PART_SOURCES: dict[str, tuple[str, ...]] = {
    "record": (
        "lerobot_lpaf/envs/*.py",
        "lerobot_lpaf/tools/record/*.py",
        "lerobot_lpaf/multiview/camera_meta.py",
    ),
    "train": ("lerobot_lpaf/policy/*.py", "lerobot_lpaf/multiview/*.py", "configs/*/*.json"),
    "sweep": (
        "lerobot_lpaf/envs/*.py",
        "lerobot_lpaf/policy/*.py",
        *(
            f"lerobot_lpaf/tools/evaluate/{m}.py"
            for m in ("sweep", "grid", "plots", "remount", "report", "store")
        ),
        "lerobot_lpaf/tools/evaluate/rollout.py",
    ),
}


def _git(*args: str) -> str | None:
    try:
        proc = subprocess.run(["git", *args], capture_output=True, text=True, cwd=REPO_ROOT, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return proc.stdout.strip() if proc.returncode == 0 else None


def code_state() -> dict[str, Any]:
    """``{"commit", "dirty", "lerobot"}`` of the running code (commit "unknown" outside a git checkout)."""
    import lerobot

    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "commit": commit or "unknown",
        "dirty": None if status is None else bool(status),
        "lerobot": lerobot.__version__,
    }


def fingerprint(part: str) -> str:
    """SHA-256 (16 hex digits) of the source files ``part`` depends on, and of LeRobot's version."""
    import lerobot

    digest = hashlib.sha256(f"lerobot {lerobot.__version__}\n".encode())
    files = sorted({p for pattern in PART_SOURCES[part] for p in REPO_ROOT.glob(pattern) if p.is_file()})
    for path in files:
        digest.update(str(path.relative_to(REPO_ROOT)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def record_for(part: str, settings: dict[str, Any]) -> dict[str, Any]:
    """What a finished part's marker file holds: its settings, the code state and the part's fingerprint."""
    return {"settings": settings, "code": {**code_state(), "fingerprint": fingerprint(part)}}


def stale_reasons(recorded: dict[str, Any], part: str, settings: dict[str, Any]) -> list[str]:
    """Why a finished part (its marker file's content) may not be reused now; empty when it may."""
    reasons = []
    old = recorded.get("settings")
    if old is None:
        reasons.append("its marker records no settings (made before provenance was recorded)")
    elif old != settings:
        changed = sorted(k for k in set(old) | set(settings) if old.get(k) != settings.get(k))
        reasons += [f"setting {k!r} was {old.get(k)!r}, now {settings.get(k)!r}" for k in changed]
    code = recorded.get("code") or {}
    if code.get("fingerprint") != fingerprint(part):
        reasons.append(
            f"the code it depends on changed (made at commit {code.get('commit', 'unknown')}, "
            f"LeRobot {code.get('lerobot', 'unknown')})"
        )
    return reasons
