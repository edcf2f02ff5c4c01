"""Camera roles, the auxiliary-view curriculum and the per-stage view selection."""

from __future__ import annotations

import pytest
import torch

from lerobot_lpaf.multiview import (
    CameraStreamMeta,
    MultiviewTransform,
    ViewCurriculum,
    angular_distance,
    read_camera_meta,
    resolve_camera_roles,
    view_generator,
)

REF = "observation.images.global"
P45, M45, P90, M90 = (f"observation.images.global_{s}" for s in ("p45", "m45", "p90", "m90"))
WRIST = "observation.images.wrist"
AUX = (P90, M45, P45, M90)  # deliberately not in distance order
ANGLES = (90.0, -45.0, 45.0, -90.0)


def test_angular_distance_wraps():
    assert angular_distance(45, 0) == 45 and angular_distance(-45, 0) == 45
    assert angular_distance(170, -170) == 20
    assert angular_distance(90, 45) == 45


def test_progressive_curriculum_adds_45_before_90():
    cur = ViewCurriculum(AUX, ANGLES, 0.0, "progressive", steps_per_view=10)
    assert cur.groups == [(M45, P45), (P90, M90)]
    assert set(cur.active_views(0)) == {P45, M45}
    assert set(cur.active_views(9)) == {P45, M45}
    assert set(cur.active_views(10)) == {P45, M45, P90, M90}
    assert set(cur.active_views(10_000)) == set(AUX)


def test_one_pass_curriculum_has_everything_from_step_0():
    cur = ViewCurriculum(AUX, ANGLES, 0.0, "one_pass", steps_per_view=10)
    assert set(cur.active_views(0)) == set(AUX)


def test_curriculum_relative_to_reference_angle_and_unknown_last():
    cur = ViewCurriculum(("a", "b", "c"), (90.0, None, 0.0), 90.0, "progressive", steps_per_view=1)
    assert cur.groups == [("a",), ("c",), ("b",)]
    assert cur.active_views(0) == ("a",) and cur.active_views(2) == ("a", "c", "b")
    with pytest.raises(ValueError, match="curriculum must be one of"):
        ViewCurriculum(("a",), (1.0,), 0.0, "sometimes", 1)


def test_roles_from_camera_meta_and_fallbacks(mv_root):
    keys = [P45, REF, M45, P90, M90, WRIST]
    roles = resolve_camera_roles(keys, read_camera_meta(mv_root))
    assert roles.reference == REF and roles.wrist == (WRIST,)
    assert set(roles.auxiliary) == {P45, M45, P90, M90}
    assert dict(zip(roles.auxiliary, roles.auxiliary_angles, strict=True))[M90] == -90.0
    # No metadata: first image = reference, every other image is an extra (wrist-like) view.
    plain = resolve_camera_roles(["observation.images.top", WRIST], {})
    assert plain.reference == "observation.images.top" and plain.auxiliary == () and plain.wrist == (WRIST,)
    # Config values win over metadata.
    cfg_roles = resolve_camera_roles(
        keys,
        read_camera_meta(mv_root),
        reference=P45,
        auxiliary=[REF],
        auxiliary_angles=[-45.0],
        reference_angle=45.0,
    )
    assert cfg_roles.reference == P45 and cfg_roles.auxiliary == (REF,) and cfg_roles.reference_angle == 45.0
    with pytest.raises(ValueError, match="more than one role"):
        resolve_camera_roles(keys, {}, reference=REF, auxiliary=[P45], wrist=[P45])
    with pytest.raises(
        ValueError, match=r"auxiliary camera keys \['observation.images.nope'\] are not image"
    ):
        resolve_camera_roles(keys, {}, auxiliary=["observation.images.nope"])


def test_read_camera_meta_rejects_bad_role(tmp_path):
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "lpaf_cameras.json").write_text('{"observation.images.x": {"role": "side"}}')
    with pytest.raises(ValueError, match="camera role must be one of"):
        read_camera_meta(tmp_path)
    assert CameraStreamMeta(role="reference").azimuth_deg is None


def test_per_episode_streams_in_roles_and_curriculum():
    """A stream drawn per episode (lpaf-record --aux-camera NAME:az=lo..hi) is in CameraRoles.per_episode and
    counts in the curriculum at the azimuth of its range farthest from the reference."""

    def drawn(lo: float, hi: float) -> CameraStreamMeta:
        return CameraStreamMeta("auxiliary", per_episode_pose=True, ranges={"azimuth_deg": [lo, hi]})

    assert drawn(-30.0, 60.0).curriculum_azimuth(0.0) == 60.0
    assert drawn(-90.0, 90.0).curriculum_azimuth(10.0) == -90.0  # 100 deg from the reference
    assert drawn(100.0, 300.0).curriculum_azimuth(0.0) == 180.0  # the range holds the opposite side
    assert drawn(-200.0, -170.0).curriculum_azimuth(0.0) == -180.0
    assert CameraStreamMeta("auxiliary", 45.0).curriculum_azimuth(0.0) == 45.0
    only_el = CameraStreamMeta("auxiliary", 20.0, per_episode_pose=True, ranges={"elevation_deg": [35, 75]})
    assert only_el.curriculum_azimuth(0.0) == 20.0
    with pytest.raises(ValueError, match="needs ranges exactly when"):
        CameraStreamMeta("auxiliary", per_episode_pose=True)

    orbit = "observation.images.global_orbit"
    meta = {REF: CameraStreamMeta("reference", 0.0), P45: CameraStreamMeta("auxiliary", 45.0)}
    meta[orbit] = drawn(-30.0, 60.0)
    roles = resolve_camera_roles([REF, P45, orbit], meta)
    assert roles.auxiliary == (P45, orbit) and roles.per_episode == (orbit,)
    assert roles.auxiliary_angles == (45.0, 60.0)
    assert ViewCurriculum(roles.auxiliary, roles.auxiliary_angles, 0.0, "progressive", 10).groups == [
        (P45,),
        (orbit,),
    ]


def _batch(bsize=64, size=8):
    # Each stream is a constant image holding its own id, so the chosen view can be read back.
    keys = (REF, *AUX, WRIST)
    return {k: torch.full((bsize, 3, size, size), float(i)) for i, k in enumerate(keys)}


def _transform(stage, mode="progressive", view_mixing=False, ref_prob=0.25):
    roles = resolve_camera_roles([REF, *AUX, WRIST], {}, auxiliary=list(AUX), auxiliary_angles=list(ANGLES))
    cur = ViewCurriculum(roles.auxiliary, roles.auxiliary_angles, 0.0, mode, steps_per_view=5)
    return MultiviewTransform(roles, stage, cur, view_mixing=view_mixing, reference_pair_prob=ref_prob)


def _picked_keys(sel, batch):
    ids = sel.inputs[:, 0, 0, 0].long().tolist()
    keys = list(batch)
    return [keys[i] for i in ids]


def test_action_stage_uses_reference_only():
    batch = {REF: torch.zeros(4, 3, 8, 8), WRIST: torch.ones(4, 3, 8, 8)}  # no auxiliary streams needed
    sel = _transform("action").select(batch, 0, view_generator(0, "action", 0))
    assert torch.equal(sel.inputs, batch[REF]) and sel.keys == (REF,)


def test_view_mixing_draws_every_global_stream():
    batch = _batch(256)
    sel = _transform("action", view_mixing=True).select(batch, 0, view_generator(0, "action", 0))
    assert set(_picked_keys(sel, batch)) == {REF, *AUX}


def test_fusion_stage_follows_curriculum_and_reference_share():
    batch = _batch(400)
    tf = _transform("fusion", ref_prob=0.25)
    early = _picked_keys(tf.select(batch, 0, view_generator(0, "fusion", 0)), batch)
    assert set(early) == {REF, P45, M45}
    assert 0.15 < early.count(REF) / len(early) < 0.35
    late = _picked_keys(tf.select(batch, 5, view_generator(0, "fusion", 5)), batch)
    assert set(late) == {REF, *AUX}
    all_ref = _transform("fusion", ref_prob=1.0).select(batch, 0, view_generator(0, "fusion", 0))
    assert torch.equal(all_ref.inputs, all_ref.reference)
    one_pass = _transform("joint", mode="one_pass", ref_prob=0.0)
    assert set(_picked_keys(one_pass.select(batch, 0, view_generator(0, "joint", 0)), batch)) == set(AUX)


def test_view_choice_is_reproducible():
    batch = _batch(32)
    tf = _transform("fusion")
    a = tf.select(batch, 7, view_generator(3, "fusion", 7)).view_index
    b = tf.select(batch, 7, view_generator(3, "fusion", 7)).view_index
    c = tf.select(batch, 8, view_generator(3, "fusion", 8)).view_index
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_transform_errors():
    batch = _batch(4)
    del batch[P90]
    with pytest.raises(
        KeyError, match=r"needs the global camera streams .*missing \['observation.images.global_p90'\]"
    ):
        _transform("fusion").select(batch, 0, view_generator(0, "fusion", 0))
    batch = _batch(4)
    batch[P45] = torch.zeros(4, 3, 16, 16)
    with pytest.raises(ValueError, match="same image size"):
        _transform("joint").select(batch, 0, view_generator(0, "joint", 0))
    roles = resolve_camera_roles([REF, WRIST], {})
    with pytest.raises(ValueError, match="no auxiliary global camera is known"):
        MultiviewTransform(roles, "fusion", ViewCurriculum((), (), 0.0, "progressive", 1))
