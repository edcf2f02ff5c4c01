"""Feasibility probe for MetaWorld next to the project's sims (issue 25; results in docs/metaworld_feasibility.md).

Needs `metaworld` (not a dependency of this project). Runs, in the current environment:
  - the scripted expert of each task for a few episodes, through metaworld directly and through LeRobot's
    `lerobot.sim.integrations.metaworld.MetaworldEnv` (what `--env.type=metaworld` builds);
  - the time of one render of a named camera at a small size;
  - whether editing `model.cam_pos` / `model.cam_quat` of a global camera changes the render;
  - a short state trace of one expert episode (to compare MuJoCo versions, `--trace-out`).

`--weld-fix` builds the task classes as subclasses whose `reset_mocap_welds` writes only the first 11 entries of
each weld's `eq_data` row (what metaworld 3.1.2 does), so metaworld 3.0.0 constructs on MuJoCo builds whose
`mjNEQDATA` is 12. Nothing in metaworld is patched: only the subclasses built here carry the override.
With it the LeRobot wrapper is not tried (it builds metaworld's own classes through `metaworld.MT1`).

    MUJOCO_GL=egl python examples/metaworld_probe.py --episodes 3 --json-out mw.json
"""

from __future__ import annotations

import argparse
import json
import time

import mujoco
import numpy as np

TASKS = ("push-v3", "reach-v3", "pick-place-v3", "door-open-v3")
WELD = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 5.0])


def _policy_for(task: str):
    import metaworld.policies as policies

    name = "Sawyer" + "".join(p.capitalize() for p in task.replace("-v3", "").split("-")) + "V3Policy"
    return getattr(policies, name)()


def _env_class(task: str, weld_fix: bool, weld_flag: float | None):
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    cls = ALL_V3_ENVIRONMENTS[task]
    if not weld_fix:
        return cls

    def reset_mocap_welds(self) -> None:
        if self.model.nmocap > 0 and self.model.eq_data is not None:
            for i in range(self.model.eq_data.shape[0]):
                if self.model.eq_type[i] == mujoco.mjtEq.mjEQ_WELD:
                    self.model.eq_data[i, : WELD.size] = WELD
                    if weld_flag is not None and self.model.eq_data.shape[1] > WELD.size:
                        self.model.eq_data[i, WELD.size :] = weld_flag

    return type(cls.__name__ + "WeldFix", (cls,), {"reset_mocap_welds": reset_mocap_welds})


def make_direct(task: str, weld_fix: bool, weld_flag: float | None, **kwargs):
    """A task env without `metaworld.MT1`: positions drawn from the env's own seeded generator at each reset."""
    env = _env_class(task, weld_fix, weld_flag)(**kwargs)
    env._partially_observable = False
    env.__dict__.pop("sawyer_observation_space", None)  # cached with the goal hidden; set_task() drops it too
    env._set_task_called = True
    env._freeze_rand_vec = False
    env.seeded_rand_vec = True
    env._set_task_inner()
    return env


def run_direct(task, episodes, weld_fix, weld_flag, trace=None):
    env = make_direct(task, weld_fix, weld_flag)
    policy = _policy_for(task)
    out = []
    for ep in range(episodes):
        env.seed(1000 + ep)
        obs, _ = env.reset()
        steps, success, t0 = 0, False, time.perf_counter()
        for steps in range(1, env.max_path_length + 1):  # noqa: B007
            obs, _, _, truncated, info = env.step(policy.get_action(obs))
            if trace is not None and ep == 0 and steps in (1, 10, 25, 50, 100):
                trace.setdefault(task, {})[str(steps)] = [round(float(v), 6) for v in obs[:7]]
            if info["success"]:
                success = True
                break
            if truncated:
                break
        out.append({"success": success, "steps": steps, "seconds": round(time.perf_counter() - t0, 2)})
    env.close()
    return out


def run_lerobot(task, episodes):
    from lerobot.sim.integrations.metaworld import MetaworldEnv

    env = MetaworldEnv(task=f"metaworld-{task}", obs_type="pixels_agent_pos")
    out = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=1000 + ep)
        raw = env._env._get_obs()
        steps, success, t0 = 0, False, time.perf_counter()
        for steps in range(1, 501):  # noqa: B007
            obs, _, terminated, truncated, info = env.step(
                env.expert_policy.get_action(raw).astype(np.float32)
            )
            raw = env._env._get_obs()
            if info["is_success"]:
                success = True
                break
            if terminated or truncated:
                break
        out.append(
            {
                "success": success,
                "steps": steps,
                "seconds": round(time.perf_counter() - t0, 2),
                "pixels": list(obs["pixels"].shape),
            }
        )
    env.close()
    return out


def render_and_camera(camera, size, weld_fix, weld_flag):
    env = make_direct(
        "push-v3", weld_fix, weld_flag, render_mode="rgb_array", camera_name=camera, width=size, height=size
    )
    env.seed(1000)
    env.reset()
    t0 = time.perf_counter()
    first = env.render().copy()
    t_first = time.perf_counter() - t0
    times = []
    for _ in range(20):
        t0 = time.perf_counter()
        img = env.render()
        times.append(time.perf_counter() - t0)
    model, data = env.model, env.data
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    res = {
        "camera": camera,
        "size": size,
        "shape": list(img.shape),
        "first_render_s": round(t_first, 4),
        "render_median_ms": round(1000 * float(np.median(times)), 2),
        "cam_mode": int(model.cam_mode[cam]),
        "cam_pos": [round(float(v), 4) for v in model.cam_pos[cam]],
        "cam_quat": [round(float(v), 4) for v in model.cam_quat[cam]],
        "cam_fovy": float(model.cam_fovy[cam]),
    }
    base = env.render().astype(np.int16)
    model.cam_pos[cam] = model.cam_pos[cam] + np.array([0.15, 0.0, 0.0])
    no_forward = env.render().astype(np.int16)
    mujoco.mj_forward(model, data)
    moved = env.render().astype(np.int16)
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, np.array([0.0, 0.0, 1.0]), np.deg2rad(15.0))
    new_quat = np.zeros(4)
    mujoco.mju_mulQuat(new_quat, q, model.cam_quat[cam].copy())
    model.cam_quat[cam] = new_quat
    mujoco.mj_forward(model, data)
    turned = env.render().astype(np.int16)
    env.step(np.zeros(4, dtype=np.float32))
    after_step = env.render().astype(np.int16)
    res.update(
        {
            "mad_base_vs_first": round(float(np.abs(base - first).mean()), 3),
            "mad_pos_edit_before_mj_forward": round(float(np.abs(no_forward - base).mean()), 3),
            "mad_pos_edit_after_mj_forward": round(float(np.abs(moved - base).mean()), 3),
            "mad_quat_edit_after_mj_forward": round(float(np.abs(turned - moved).mean()), 3),
            "mad_after_step_vs_turned": round(float(np.abs(after_step - turned).mean()), 3),
        }
    )
    env.close()
    return res


def _median_render_ms(renderer, data, camera, n=20):
    renderer.update_scene(data, camera=camera)
    renderer.render()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        renderer.update_scene(data, camera=camera)
        renderer.render()
        times.append(time.perf_counter() - t0)
    return round(1000 * float(np.median(times)), 2)


def render_variants(camera, size, weld_fix, weld_flag):
    """96 px render times with `mujoco.Renderer` (as our sims render) on MetaWorld's scene, as shipped and with
    shadows, multisampling and reflections off, next to one buttons3d render under the same load.

    buttons3d (and with it torch, through lerobot) is imported before the first EGL context is made: importing
    torch's native libraries after EGL is initialised crashed this process (segmentation fault in triton's import)."""
    out = {}
    try:
        from lerobot_lpaf.envs.buttons3d import Buttons3DEnv

        b = Buttons3DEnv()
        b.reset(seed=0)
        sim = b.sim
        out["buttons3d_global_96"] = _median_render_ms(sim.renderer(size), sim.data, sim.global_cam_id)
        b.close()
    except Exception as e:  # noqa: BLE001
        out["buttons3d_global_96"] = f"{type(e).__name__}: {e}"
    for variant in ("as_shipped", "no_shadow_msaa", "no_shadow_msaa_reflect"):
        env = make_direct("push-v3", weld_fix, weld_flag)
        env.seed(1000)
        env.reset()
        model = env.model
        if variant != "as_shipped":
            model.vis.quality.shadowsize = 0
            model.vis.quality.offsamples = 0
            model.light_castshadow[:] = 0
        if variant == "no_shadow_msaa_reflect":
            model.mat_reflectance[:] = 0
        renderer = mujoco.Renderer(model, height=size, width=size)
        out[variant] = _median_render_ms(renderer, env.data, camera)
        renderer.close()
        env.close()
    return {"camera": camera, "size": size, "median_ms": out}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--tasks", default=",".join(TASKS))
    p.add_argument("--weld-fix", action="store_true")
    p.add_argument(
        "--weld-flag", type=float, default=None, help="with --weld-fix: also set eq_data[:, 11:] to this"
    )
    p.add_argument("--skip-lerobot", action="store_true")
    p.add_argument("--cameras", default="corner,corner2")
    p.add_argument("--size", type=int, default=96)
    p.add_argument("--json-out", default=None)
    p.add_argument("--render-only", action="store_true", help="only the render timings (render_variants)")
    args = p.parse_args()
    import metaworld

    report = {
        "mujoco": mujoco.__version__,
        "mjNEQDATA": int(mujoco.mjNEQDATA),
        "metaworld": getattr(metaworld, "__version__", None),
        "weld_fix": args.weld_fix,
        "weld_flag": args.weld_flag,
    }
    try:
        from importlib.metadata import version

        report["metaworld"] = version("metaworld")
    except Exception:  # noqa: BLE001
        pass
    if args.render_only:
        report["render_variants"] = [
            render_variants(c, args.size, args.weld_fix, args.weld_flag) for c in args.cameras.split(",")
        ]
        print(report["render_variants"], flush=True)
        if args.json_out:
            with open(args.json_out, "w") as f:
                json.dump(report, f, indent=1)
        return
    trace: dict = {}
    report["direct"] = {}
    for task in args.tasks.split(","):
        report["direct"][task] = run_direct(task, args.episodes, args.weld_fix, args.weld_flag, trace)
        print(task, "direct", report["direct"][task], flush=True)
    report["trace"] = trace
    if not args.skip_lerobot and not args.weld_fix:
        report["lerobot"] = {}
        for task in args.tasks.split(","):
            try:
                report["lerobot"][task] = run_lerobot(task, args.episodes)
            except Exception as e:  # noqa: BLE001
                report["lerobot"][task] = f"{type(e).__name__}: {e}"
            print(task, "lerobot", report["lerobot"][task], flush=True)
    report["render"] = [
        render_and_camera(c, args.size, args.weld_fix, args.weld_flag) for c in args.cameras.split(",")
    ]
    for r in report["render"]:
        print(r, flush=True)
    if args.json_out:
        with open(args.json_out, "w") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
