"""Which auxiliary views the fusion stages train on, as a function of the optimizer step.

The paper (Ablations, "Multiview Data Involvement Strategy") adds auxiliary viewpoints *progressively* rather
than all at once. :class:`ViewCurriculum` groups the auxiliary streams by their angular distance to the
reference camera (|azimuth - reference azimuth|, so +-45 deg form one group and +-90 deg the next) and
enables one more group every ``steps_per_view`` steps (``progressive``), or every group from step 0
(``one_pass``). Streams without a known azimuth form the last group. A stream whose azimuth is drawn per episode
from a range (``lpaf-record --aux-camera NAME:az=lo..hi``) counts at the azimuth of its range farthest from the
reference, the hardest view it shows (not the range's midpoint, which for a range around the reference would put
its widest views into the first group); see ``CameraStreamMeta.curriculum_azimuth``.

The step it is queried with is the position stored in the policy's ``curriculum_position`` buffer, which is
saved in every checkpoint; see :mod:`lerobot_lpaf.policy.modeling_lpaf`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

CURRICULUM_MODES = ("progressive", "one_pass")


def angular_distance(angle_deg: float, reference_deg: float) -> float:
    """Absolute azimuth difference in degrees, wrapped to [0, 180]."""
    return abs((angle_deg - reference_deg + 180.0) % 360.0 - 180.0)


class ViewCurriculum:
    """Auxiliary view groups ordered by angular distance, enabled over the training steps.

    Args:
        keys: Auxiliary image feature keys.
        angles: Azimuth in degrees of each key (None where unknown), same order as ``keys``.
        reference_angle: Azimuth of the reference camera in degrees.
        mode: ``progressive`` or ``one_pass``.
        steps_per_view: Steps between enabling the next group (``progressive``).
    """

    def __init__(
        self,
        keys: Sequence[str],
        angles: Sequence[float | None],
        reference_angle: float,
        mode: str,
        steps_per_view: int,
    ):
        if mode not in CURRICULUM_MODES:
            raise ValueError(f"curriculum must be one of {list(CURRICULUM_MODES)}, found {mode!r}.")
        if len(keys) != len(angles):
            raise ValueError(f"one angle per auxiliary key expected: {len(keys)} keys, {len(angles)} angles.")
        if steps_per_view < 1:
            raise ValueError(f"steps_per_view must be >= 1, found {steps_per_view}.")
        self.mode = mode
        self.steps_per_view = steps_per_view
        by_distance: dict[float, list[str]] = {}
        for key, angle in zip(keys, angles, strict=True):
            dist = math.inf if angle is None else round(angular_distance(float(angle), reference_angle), 3)
            by_distance.setdefault(dist, []).append(key)
        self.groups: list[tuple[str, ...]] = [tuple(by_distance[d]) for d in sorted(by_distance)]

    def num_active_groups(self, step: int) -> int:
        """How many groups are enabled at ``step`` (0 when there are no auxiliary views)."""
        if not self.groups:
            return 0
        if self.mode == "one_pass":
            return len(self.groups)
        return min(1 + max(step, 0) // self.steps_per_view, len(self.groups))

    def active_views(self, step: int) -> tuple[str, ...]:
        """Auxiliary keys enabled at ``step``, nearest group first."""
        return tuple(key for group in self.groups[: self.num_active_groups(step)] for key in group)

    def __repr__(self) -> str:
        return (
            f"ViewCurriculum(mode={self.mode!r}, steps_per_view={self.steps_per_view}, groups={self.groups})"
        )
