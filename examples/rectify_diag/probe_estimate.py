"""Issue 21 diagnosis: where a rectify checkpoint's homography estimate fails under the evaluation's appearance
draws and random remounts (and at fixed azimuths, ``--conds az90`` etc.). For ``--n`` episode seeds per condition
(from ``--seed``, seeds no evaluation uses) it renders the first frame and counts the frames whose corners land
more than 4 px (96 px image) from the exact table-plane homography: ``raw`` the regressor, ``refined`` its fit
from the regressor's corners alone, ``first`` / ``second`` the policy's own estimate at an episode's first and
second call (what lerobot-eval runs), and alternatives (``local``: 9 starts picked by plain ZNCC, ``sel``: the
same picked by local-contrast ZNCC, ``lcn``: fitted in local contrast, ``multi``: the better of the fits from the
regressor and from the identity). Usage::

    python examples/rectify_diag/probe_estimate.py [--checkpoint examples/checkpoints/buttons3d_appearance_3seeds/seed0/lpaf_rect]
        [--n 40] [--conds remount,appearance,appearance_remount,az-90,az90]
"""

import argparse
import json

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
p.add_argument("--conds", default="remount,appearance,appearance_remount")
p.add_argument("--out", default=None)
p.add_argument("--lcn-k", type=int, default=9)
a = p.parse_args()
policy, pre, _ = load_policy(a.checkpoint, "cpu", required_type="lpaf", tool="probe")
f = policy.fusion
cls = EnvConfig.get_choice_class("buttons3d")


out = {}
for cond in a.conds.split(","):
    env = condition_env(cond)
    rows = []
    for s in range(a.seed, a.seed + a.n):
        g, truth = first_frame(env, s, pre)
        pose = env.unwrapped.camera_pose
        policy.reset()
        with torch.inference_mode():
            small = f._small(g)
            raw = f.regress(small).float()
            side = f.regressor.size // 2
            refined, score = hg.refine_scored(small, f.template, raw, (f.refine_iters,), (side,))
            tscore = hg.ncc_score(small, f.template, truth[None], side)
            first = f.predict_corners(g)
            conf = bool(f._confident[0])
            second = f.predict_corners(g)
            ident = hg.canonical().expand(1, 4, 2)
            r_id, s_id = hg.refine_scored(small, f.template, ident, (f.refine_iters,), (side,))
            pick = torch.where((s_id > score)[:, None, None], r_id, refined)
            pick2, _ = hg.refine_scored(small, f.template, pick, (f.track_iters,), (f.regressor.size,))
            starts = [raw]
            cen = raw.mean(1, keepdim=True)
            for sc in (0.8, 1.0, 1.25):
                for th in (-0.3, 0.0, 0.3):
                    if sc == 1.0 and th == 0.0:
                        continue
                    R = torch.tensor(
                        [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]], dtype=torch.float32
                    )
                    starts.append(cen + sc * (raw - cen) @ R.T)
            st = torch.cat(starts)
            rs, ss = hg.refine_scored(
                small.expand(len(st), -1, -1, -1), f.template, st, (f.refine_iters,), (side,)
            )
            best = rs[int(ss.argmax())][None]
            local2, _ = hg.refine_scored(small, f.template, best, (f.track_iters,), (f.regressor.size,))

            def lcn0(x, k=a.lcn_k):
                return hg.local_contrast(x, k)

            L, LT = lcn0(small), lcn0(f.template)
            lsc = hg.ncc_score(L.expand(len(rs), -1, -1, -1), LT, rs, f.regressor.size)
            selb = rs[int(lsc.argmax())][None]
            sel2, _ = hg.refine_scored(small, f.template, selb, (f.track_iters,), (f.regressor.size,))
            sel2_l = hg.ncc_score(L, LT, sel2, f.regressor.size)
            local2_l = hg.ncc_score(L, LT, local2, f.regressor.size)
            truth_l = hg.ncc_score(L, LT, truth[None], f.regressor.size)

            def lcn(x, k=a.lcn_k):
                return hg.local_contrast(x, k)

            ls_, lt_ = lcn(small), lcn(f.template)
            rs, ss = hg.refine_scored(ls_.expand(len(st), -1, -1, -1), lt_, st, (f.refine_iters,), (side,))
            best = rs[int(ss.argmax())][None]
            lcn2, lcn_s = hg.refine_scored(ls_, lt_, best, (f.track_iters,), (f.regressor.size,))
            lcn_truth = hg.ncc_score(ls_, lt_, truth[None], side)

        def err(c, truth=truth):
            return corner_error_px(c, truth)

        rows.append(
            dict(
                seed=s,
                az=pose.azimuth_deg,
                el=pose.elevation_deg,
                raw=err(raw),
                refined=err(refined),
                score=float(score),
                truth_score=float(tscore),
                first=err(first),
                second=err(second),
                confident=conf,
                multi=err(pick2),
                local=err(local2),
                sel=err(sel2),
                sel_l=float(sel2_l),
                local_l=float(local2_l),
                truth_l=float(truth_l),
                lcn=err(lcn2),
                lcn_score=float(lcn_s),
                lcn_truth=float(lcn_truth),
                id_won=bool(s_id > score),
            )
        )
    env.close()
    r = rows

    def bad(k, t=4.0, r=r):
        return sum(x[k] > t for x in r)

    print(
        f"{cond:20s} n={len(r)} raw>4px {bad('raw')} refined>4px {bad('refined')} first>4px {bad('first')} second>4px {bad('second')} "
        f"sel>4px {bad('sel')} lcn>4px {bad('lcn')} local>4px {bad('local')} multi>4px {bad('multi')} id_won {sum(x['id_won'] for x in r)} unconfident {sum(not x['confident'] for x in r)} | median raw {np.median([x['raw'] for x in r]):.2f} second {np.median([x['second'] for x in r]):.2f}"
    )
    print(
        "   lcn score of truth: min {:.2f} median {:.2f}; lcn wrong scores {} vs their truth {}".format(
            min(x["lcn_truth"] for x in r),
            np.median([x["lcn_truth"] for x in r]),
            [round(x["lcn_score"], 2) for x in r if x["lcn"] > 4],
            [round(x["lcn_truth"], 2) for x in r if x["lcn"] > 4],
        )
    )
    print(
        "   sel: LCN score of wrong picks {}, of the right picks min {:.2f}; truth LCN (full size) min {:.2f}".format(
            [round(x["sel_l"], 2) for x in r if x["sel"] > 4],
            min([x["sel_l"] for x in r if x["sel"] <= 4] or [9]),
            min(x["truth_l"] for x in r),
        )
    )
    print("   local: LCN score of wrong picks %s" % ([round(x["local_l"], 2) for x in r if x["local"] > 4]))
    wrong_acc = [x for x in r if x["second"] > 4 and x["confident"]]
    print(
        f"   wrong-but-accepted {len(wrong_acc)}: score {[round(x['score'], 2) for x in wrong_acc]} truth_score {[round(x['truth_score'], 2) for x in wrong_acc]}"
    )
    out[cond] = rows
if a.out:
    with open(a.out, "w") as fh:
        json.dump(out, fh, indent=1)
