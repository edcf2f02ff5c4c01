"""Is the global camera's viewpoint identifiable from its image? A check of the scene's symmetry.

The buttons3d / pusht3d table is square with the same wall on every side. If the global image of a state seen
from azimuth ``a`` equals the reference-view (azimuth 0) image of the same state rotated about the table centre
by ``a``, then no image-only method (fusion, augmentation, data mixing) can tell "camera moved by ``a``" from
"the objects are placed rotated by ``a``": only the state (pusher position) or the wrist camera can.

For ``--episodes`` random states this renders, at every azimuth of ``--azimuths``:
  moved   : the state seen from azimuth a;
  rotated : the state rotated by +a and by -a about the table centre (buttons and pusher), seen from azimuth 0;
  turned  : the state rotated by +-90 deg, seen from azimuth a +- 90 (the 4-fold symmetry of the table);
and prints the mean absolute pixel difference (0..255) between ``moved`` and the closer ``rotated`` image, and
between ``moved`` and the closer ``turned`` image, beside the difference between the reference images of two
unrelated episodes (the scale of "different").
Usage::

    python examples/probe_view_symmetry.py [--episodes 20] [--azimuths=0,45,90] [--size 96] [--no-landmark]

The scene is the env's default, with its landmark (``--env.landmark=true``: the far wall in another colour with
a block behind it), which breaks the symmetry; ``--no-landmark`` (``--env.landmark=false``) probes the
4-fold-symmetric table without it.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from lerobot_lpaf.envs.buttons3d import Buttons3DEnv
from lerobot_lpaf.envs.scene import rotate_px
from lerobot_lpaf.tools.common.cli import add_scene_flags


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=20, help="random states (episode seeds 0..N-1)")
    p.add_argument("--azimuths", default="0,45,90", help="comma list of global-camera azimuths, degrees")
    p.add_argument("--size", type=int, default=96, help="image side, pixels")
    add_scene_flags(
        p,
        landmark_help="with the env's landmark behind the far wall (the default; kept for older commands)",
        no_landmark_help="the 4-fold-symmetric table without the landmark (--env.landmark=false)",
    )
    args = p.parse_args()
    azimuths = [float(a) for a in args.azimuths.split(",")]
    print("command:", " ".join(["python", *sys.argv]))
    env = Buttons3DEnv(image_size=args.size, landmark=args.landmark)
    base = env.camera_pose
    refs, rows, turned_rows = [], {a: [] for a in azimuths}, {a: [] for a in azimuths}
    for ep in range(args.episodes):
        env.reset(seed=ep)
        buttons, pusher = env.button_px.copy(), env.sim.pusher_px().copy()
        refs.append(env.render_global_views({"ref": base})["ref"].astype(np.float32))
        for a in azimuths:
            moved = env.render_global_views({"m": base.replace(azimuth_deg=a)})["m"].astype(np.float32)
            diffs = []
            for sign in (1.0, -1.0):
                env.set_layout(rotate_px(buttons, sign * a), rotate_px(pusher, sign * a))
                rotated = env.render_global_views({"r": base})["r"].astype(np.float32)
                diffs.append(float(np.abs(moved - rotated).mean()))
            rows[a].append(min(diffs))
            diffs = []
            for sign in (1.0, -1.0):
                env.set_layout(rotate_px(buttons, sign * 90.0), rotate_px(pusher, sign * 90.0))
                for cam_sign in (1.0, -1.0):
                    turned = env.render_global_views({"t": base.replace(azimuth_deg=a + cam_sign * 90.0)})[
                        "t"
                    ]
                    diffs.append(float(np.abs(moved - turned.astype(np.float32)).mean()))
            turned_rows[a].append(min(diffs))
            env.set_layout(buttons, pusher)
    unrelated = [float(np.abs(refs[i] - refs[i + 1]).mean()) for i in range(len(refs) - 1)]
    print(
        f"\nbuttons3d{' with landmark' if args.landmark else ' without landmark'}, {args.episodes} states, {args.size}x{args.size} global images, mean |pixel difference|"
    )
    print(
        f"{'azimuth a':>9s} {'vs layout rotated by a, from 0 deg':>36s} {'vs layout rotated 90, from a+-90':>33s}"
    )
    for a in azimuths:
        print(f"{a:9.0f} {np.mean(rows[a]):36.2f} {np.mean(turned_rows[a]):33.2f}")
    print(f"reference images of two unrelated episodes: {np.mean(unrelated):.2f}")
    env.close()


if __name__ == "__main__":
    main()
