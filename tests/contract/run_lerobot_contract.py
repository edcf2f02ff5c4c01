"""Run LeRobot's own generic policy tests with ``lpaf`` added to their parameter lists (``make contract-test``).

LeRobot's test suite is not shipped in its wheel, so this takes a checkout of huggingface/lerobot (``--lerobot-src``;
by default it clones the tag of the installed version into ``.lerobot-src``, which needs access to GitHub),
copies its ``tests/`` folder to a scratch directory, adds ``lpaf`` there and runs:

- ``test_get_policy_and_config_classes``, ``test_policy_defaults``, ``test_save_and_load_pretrained``:
  ``"lpaf"`` is added to the module's ``_ALL_POLICIES``;
- ``test_multikey_construction``: parametrised over ``ACTConfig`` and ``LpafConfig``.

Not run: ``test_policy`` (its datasets come from the Hub) and the env tests (``require_env`` looks for a
``gym_<name>`` package; our envs ship inside ``lerobot_lpaf``). Nothing of LeRobot's is changed on disk.
Usage::

    python tests/contract/run_lerobot_contract.py [--lerobot-src PATH] [-- extra pytest args]
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

TESTS = [
    "test_get_policy_and_config_classes",
    "test_policy_defaults",
    "test_save_and_load_pretrained",
    "test_multikey_construction",
]


def ensure_checkout(src: Path) -> Path:
    """``src`` if it holds LeRobot's tests, else a shallow clone of the installed version's tag there."""
    if (src / "tests" / "policies" / "test_policies.py").is_file():
        return src
    import lerobot

    tag = f"v{lerobot.__version__}"
    url = "https://github.com/huggingface/lerobot"
    print(f"cloning {url} at {tag} into {src}")
    proc = subprocess.run(["git", "clone", "--depth", "1", "--branch", tag, url, str(src)], check=False)
    if proc.returncode != 0:
        raise SystemExit(
            f"could not clone {url} at {tag}: pass --lerobot-src=<a lerobot checkout at {tag}> (it must contain "
            "tests/policies/test_policies.py)"
        )
    return src


def add_lpaf(test_file: Path) -> None:
    """Add lpaf to the parameter lists of LeRobot's generic policy tests (in the scratch copy)."""
    text = test_file.read_text()
    text, n = re.subn(r"_ALL_POLICIES = \[", '_ALL_POLICIES = ["lpaf", ', text, count=1)
    if n != 1:
        raise SystemExit(f"{test_file}: no `_ALL_POLICIES = [` list to add lpaf to; LeRobot's tests changed")
    text, n = re.subn(
        r"def test_multikey_construction\(multikey: bool\):",
        '@pytest.mark.parametrize("config_cls", ["act", "lpaf"])\n'
        "def test_multikey_construction(multikey: bool, config_cls: str):",
        text,
        count=1,
    )
    if n != 1:
        raise SystemExit(f"{test_file}: test_multikey_construction changed its signature")
    text = text.replace(
        "    config = ACTConfig(input_features=input_features, output_features=output_features)",
        "    from lerobot.policies.factory import make_policy_config\n"
        "    config = make_policy_config(config_cls, input_features=input_features, output_features=output_features)",
    )
    text = "import lerobot_policy_lpaf  # noqa: F401  (registers lpaf, as LeRobot's CLIs do)\n" + text
    test_file.write_text(text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--lerobot-src", type=Path, default=Path(".lerobot-src"), help="a huggingface/lerobot checkout"
    )
    parser.add_argument("pytest_args", nargs="*", help="extra pytest arguments (after --)")
    args = parser.parse_args(argv)
    src = ensure_checkout(args.lerobot_src)
    with tempfile.TemporaryDirectory(prefix="lerobot_contract_") as tmp:
        work = Path(tmp)
        shutil.copytree(src / "tests", work / "tests")
        add_lpaf(work / "tests" / "policies" / "test_policies.py")
        selection = " or ".join(TESTS)
        cmd = [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "tests/policies/test_policies.py",
        ]
        cmd += ["-k", f"({selection}) and lpaf", *args.pytest_args]
        print("running:", " ".join(cmd))
        return subprocess.run(cmd, cwd=work, check=False).returncode


if __name__ == "__main__":
    sys.exit(main())
