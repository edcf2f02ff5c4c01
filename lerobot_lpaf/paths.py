"""Checks of the local paths a user passes (a checkpoint directory, a dataset root), so that a path that does not
exist is reported as such instead of as a Hub error.

LeRobot treats a ``--policy.path`` that is not an existing directory as a Hub repo id (``HFValidationError:
Repo id must be in the form ...`` for ``outputs/run/checkpoints/last/pretrained_model``), and a
``--dataset.root`` without a dataset as a place to download ``--dataset.repo_id`` into (an offline or
"repository not found" error). The lpaf tools and :meth:`LpafPolicy.from_pretrained` call these checks first.

``lerobot-train`` and ``lerobot-eval`` themselves resolve ``--policy.path`` (``TrainPipelineConfig.validate`` /
``EvalPipelineConfig.__post_init__`` -> ``PreTrainedConfig.from_pretrained``) and load the dataset
(``make_dataset`` -> ``LeRobotDatasetMetadata``) before any code of this plugin runs: the policy config class
is only chosen from the checkpoint's config.json and the policy is built after the dataset. So no hook of ours
comes first there, and those two errors stay LeRobot's (``examples/train_three_stages.sh`` checks the dataset
root and chains the checkpoint paths itself).
"""

from __future__ import annotations

from pathlib import Path

# The repository (or source tree) this package runs from: configs/ and the code fingerprints are found here.
REPO_ROOT = Path(__file__).resolve().parents[1]


def looks_local(path: str | Path) -> bool:
    """Whether ``path`` can only be a local path, not a Hub repo id (``name`` or ``org/name``)."""
    text = str(path)
    return text.startswith((".", "/", "~")) or text.count("/") > 1 or "\\" in text


def require_checkpoint_dir(path: str | Path, flag: str = "--policy.path") -> None:
    """Raise FileNotFoundError when ``path`` (given as ``flag``) looks local but is no directory.

    A Hub-style id (``org/name``) that is not a local directory passes: it is looked up on the Hub.
    """
    if looks_local(path) and not Path(path).expanduser().is_dir():
        raise FileNotFoundError(
            f"{flag}={path}: no such directory. A checkpoint is the pretrained_model folder of a training run, "
            "e.g. <output_dir>/checkpoints/last/pretrained_model (it holds config.json and model.safetensors); "
            "check the path, or train the previous stage first."
        )


def require_dataset_root(root: str | Path, flag: str = "--dataset.root") -> Path:
    """``Path(root)`` when it holds a LeRobotDataset (``meta/info.json``), else FileNotFoundError naming
    ``flag``."""
    root = Path(root).expanduser()
    if not (root / "meta" / "info.json").is_file():
        found = "does not exist" if not root.exists() else "holds no meta/info.json"
        raise FileNotFoundError(
            f"{flag}={root}: no LeRobotDataset there ({found}). Record one with lpaf-record --root={root}, "
            "or pass the root of an existing dataset."
        )
    return root
