# ruff: noqa: E701, E702, B023  (a diagnostic script kept as it was run)
"""Issue 21: the first-call estimate of a rectify checkpoint with the policy's own code (``now``: with the
rescue when ``fusion_refine_starts`` > 1) against candidate designs, as the number of frames (of ``--n`` per
condition) more than ``--thr`` px (96 px image) from the exact table-plane homography: ``sel9`` 9 local starts
picked by local-contrast ZNCC, ``sel9x10`` / ``sel5x10`` 9 / 5 starts fitted 10 iterations then the pick goes
on, ``cascade`` / ``cascade_fb`` the rescue's first draft (it picked among the identity's fit too, which wins
wrongly at +-90 degrees). ``--count`` also prints how many first fits the policy's rescue took up. Usage::

    python examples/rectify_diag/probe_rescue.py --thr 6 --count [--checkpoint ...] [--conds remount,appearance,appearance_remount,az-90,az90,az45,az0]
"""

import argparse

import numpy as np
import torch
from conditions import condition_env, corner_error_px, first_frame
from lerobot.envs.configs import EnvConfig

import lerobot_lpaf.envs  # noqa
from lerobot_lpaf.policy import homography as hg
from lerobot_lpaf.tools.common.loading import load_policy

p = argparse.ArgumentParser()
p.add_argument("--checkpoint", default="examples/checkpoints/buttons3d_appearance_3seeds/seed0/lpaf_rect")
p.add_argument("--n", type=int, default=40)
p.add_argument("--seed", type=int, default=5000000)
p.add_argument("--conds", default="remount,appearance,appearance_remount,az-90,az90")
p.add_argument("--lcn-k", type=int, default=9)
p.add_argument("--tau1", type=float, default=0.45)
p.add_argument("--tau2", type=float, default=0.3)
p.add_argument("--thr", type=float, default=4.0)
p.add_argument("--short", type=int, default=10)
p.add_argument("--count", action="store_true")
a = p.parse_args()
torch.set_num_threads(1)
policy, pre, _ = load_policy(a.checkpoint, "cpu", required_type="lpaf", tool="probe")
f = policy.fusion
cls = EnvConfig.get_choice_class("buttons3d")


def lcn(x, k=a.lcn_k):
    return hg.local_contrast(x, k)


def local_starts(raw):
    starts, cen = [raw], raw.mean(1, keepdim=True)
    for sc in (0.8, 1.0, 1.25):
        for th in (-0.3, 0.0, 0.3):
            if sc == 1.0 and th == 0.0:
                continue
            R = torch.tensor([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]], dtype=torch.float32)
            starts.append(cen + sc * (raw - cen) @ R.T)
    return torch.cat(starts)


trig = [0]
orig = f._rescue
S, side = f.regressor.size, f.regressor.size // 2
LT = lcn(f.template)
for cond in a.conds.split(","):
    env = condition_env(cond)
    res = {k: [] for k in ("now", "sel9", "cascade", "cascade_fb", "sel9x10", "sel5x10")}
    rescued = 0
    fell = 0
    trig[0] = 0

    def counting(small, raw, refined, score):
        c = hg.local_contrast(small, f.contrast_window)
        trig[0] += int((f._contrast_score(c, refined) < f.rescue_below).sum())
        return orig(small, raw, refined, score)

    f._rescue = counting if a.count else orig
    for s in range(a.seed, a.seed + a.n):
        g, truth = first_frame(env, s, pre)
        policy.reset()

        def err(c):
            return corner_error_px(c, truth)

        with torch.inference_mode():
            f.predict_corners(g)
            now = f.predict_corners(g)
            small = f._small(g)
            L = lcn(small)
            raw = f.regress(small).float()
            st = torch.cat([local_starts(raw), hg.canonical().expand(1, 4, 2)])
            rs, _ = hg.refine_scored(
                small.expand(len(st), -1, -1, -1), f.template, st, (f.refine_iters,), (side,)
            )
            ls = hg.ncc_score(L.expand(len(rs), -1, -1, -1), LT, rs, S)

            def full(c):
                return hg.refine_scored(small, f.template, c[None], (f.track_iters,), (S,))[0]

            res["now"].append(err(now))
            res["sel9"].append(err(full(rs[int(ls[:9].argmax())])))
            for name, idx in (("sel9x10", list(range(9))), ("sel5x10", [0, 2, 3, 5, 6])):
                r10, _ = hg.refine_scored(
                    small.expand(len(idx), -1, -1, -1), f.template, st[idx], (a.short,), (side,)
                )
                l10 = hg.ncc_score(L.expand(len(idx), -1, -1, -1), LT, r10, S)
                w, _ = hg.refine_scored(
                    small, f.template, r10[int(l10.argmax())][None], (f.refine_iters - a.short,), (side,)
                )
                res[name].append(err(full(w[0])))
            if ls[0] >= a.tau1:
                c = rs[0]
            else:
                rescued += 1
                c = rs[int(ls.argmax())]
            res["cascade"].append(err(full(c)))
            best = max(float(ls[0]), float(ls.max())) if ls[0] < a.tau1 else float(ls[0])
            if best < a.tau2:
                fell += 1
                c2 = hg.canonical()
            else:
                c2 = full(c)
            res["cascade_fb"].append(err(c2))
    env.close()
    print(
        f"{cond:20s} "
        + "  ".join(f"{k} {sum(e > a.thr for e in v):2d}" for k, v in res.items())
        + f"  | rescue triggered {trig[0]} of {a.n}",
        flush=True,
    )
