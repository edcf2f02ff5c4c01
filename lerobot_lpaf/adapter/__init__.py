"""The ``lpaf_adapter`` policy: an LPAF fusion module inserted into a policy you already have (ACT, Diffusion
Policy, SmolVLA, pi0, pi0.5). Importing this package registers, with lerobot:

- the config class ``LpafAdapterConfig`` under the policy type ``lpaf_adapter`` (``--policy.type=lpaf_adapter``);
  lerobot finds ``LpafAdapterPolicy`` and ``make_lpaf_adapter_pre_post_processors`` (and its ``_from_pretrained``
  variant) in the sibling ``modeling_lpaf_adapter`` / ``processor_lpaf_adapter`` modules by naming convention.
"""

from .configuration_lpaf_adapter import SUPPORTED_BASE_TYPES, LpafAdapterConfig
from .modeling_lpaf_adapter import LpafAdapterPolicy
from .processor_lpaf_adapter import make_lpaf_adapter_pre_post_processors

__all__ = [
    "SUPPORTED_BASE_TYPES",
    "LpafAdapterConfig",
    "LpafAdapterPolicy",
    "make_lpaf_adapter_pre_post_processors",
]
