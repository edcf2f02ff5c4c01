"""Multi-view data for LPAF: camera metadata of a dataset, camera roles, the per-stage view selection and the
auxiliary-view curriculum. These are plain classes used by the ``lpaf`` policy's training ``forward`` (see
:mod:`lerobot_lpaf.multiview.transform` for why this is not a processor step), so nothing here needs
registering with lerobot."""

from .camera_meta import (
    CAMERA_META_FILE,
    CameraStreamMeta,
    read_camera_meta,
    read_episode_appearances,
    read_episode_camera_poses,
    write_camera_meta,
)
from .curriculum import ViewCurriculum, angular_distance
from .transform import CameraRoles, MultiviewTransform, ViewSelection, resolve_camera_roles, view_generator

__all__ = [
    "CAMERA_META_FILE",
    "CameraRoles",
    "CameraStreamMeta",
    "MultiviewTransform",
    "ViewCurriculum",
    "ViewSelection",
    "angular_distance",
    "read_camera_meta",
    "read_episode_appearances",
    "read_episode_camera_poses",
    "resolve_camera_roles",
    "view_generator",
    "write_camera_meta",
]
