"""Installing the plugin changes nothing it does not own: importing the discovery module (what every LeRobot
CLI does for every installed ``lerobot_policy_*`` distribution) replaces no attribute of a LeRobot module or
class, sets no environment variable and does not import mujoco. The shipped stage configs pin no device."""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Runs in a fresh interpreter: imports the LeRobot modules the plugin touches, fingerprints every attribute
# of them (and of their classes) by identity, imports the plugin, and reports what changed.
PROBE = r"""
import importlib, inspect, json, os, sys
modules = [
    "lerobot.configs.policies", "lerobot.configs.train", "lerobot.datasets.dataset_reader",
    "lerobot.datasets.lerobot_dataset", "lerobot.envs.configs", "lerobot.envs.factory", "lerobot.envs.utils",
    "lerobot.policies.factory", "lerobot.policies.pretrained", "lerobot.processor",
    "lerobot.scripts.lerobot_eval", "lerobot.scripts.lerobot_train", "lerobot.utils.import_utils",
]
def fingerprint():
    out = {}
    for name in modules:
        mod = importlib.import_module(name)
        for attr, value in vars(mod).items():
            out[f"{name}.{attr}"] = id(value)
            if inspect.isclass(value) and value.__module__.startswith("lerobot"):
                for cattr, cvalue in vars(value).items():
                    out[f"{name}.{attr}.{cattr}"] = id(cvalue)
    return out
before = fingerprint()
before_env = dict(os.environ)  # after LeRobot's own imports, which may set some (torch's library paths)
import lerobot_policy_lpaf  # noqa: F401
after = fingerprint()
changed = sorted(k for k in before if k in after and before[k] != after[k])
env_changes = sorted(k for k in set(before_env) | set(os.environ) if before_env.get(k) != os.environ.get(k))
print(json.dumps({"changed": changed, "env": env_changes, "mujoco": "mujoco" in sys.modules}))
"""


def _probe(env: dict[str, str]) -> dict:
    proc = subprocess.run(
        [sys.executable, "-c", PROBE], capture_output=True, text=True, env=env, cwd=ROOT, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_import_replaces_no_lerobot_attribute_and_sets_no_variable():
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env["HF_HUB_OFFLINE"] = "1"
    report = _probe(env)
    assert report["changed"] == [], f"the plugin import replaced LeRobot attributes: {report['changed']}"
    assert report["env"] == [], f"the plugin import changed environment variables: {report['env']}"
    assert report["mujoco"] is False, (
        "the plugin import must not import mujoco (its GL backend is fixed then)"
    )


def test_env_creation_chooses_a_gl_backend_when_unset():
    """Creating one of our envs (not importing the plugin) is what picks MuJoCo's backend, and it renders."""
    code = (
        "import os, gymnasium as gym, lerobot_policy_lpaf\n"
        "assert 'MUJOCO_GL' not in os.environ\n"
        "env = gym.make('lerobot_lpaf/Buttons3D-v0', image_size=32)\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(os.environ.get('MUJOCO_GL'), obs['pixels']['global'].std() > 0, env.unwrapped is env)\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    backend, renders, unwrapped = proc.stdout.split()
    assert backend in ("egl", "osmesa") and renders == "True"
    # gym.make returns the env itself, so LeRobot's vector env reads its per-episode instruction.
    assert unwrapped == "True"


def test_shipped_configs_pin_no_device_and_use_trackio():
    configs = sorted((ROOT / "configs").glob("*/*.json"))
    # 3 lpaf stages x 3 sims (buttons3d, pusht3d, metaworld_mv); buttons3d also: an ACT base on the reference
    # camera, 2 lpaf_adapter stages
    assert len(configs) == 12
    for path in configs:
        cfg = json.loads(path.read_text())
        assert "device" not in cfg["policy"], f"{path} pins policy.device={cfg['policy']['device']!r}"
        assert "wandb" not in cfg, f"{path} has a wandb block (LeRobot 0.7 tracks runs with trackio)"
        assert cfg["trackio"] == {"enable": False}, path
