"""The ``lpaf`` policy. Importing this package registers, with lerobot:

- the config class ``LpafConfig`` under the policy type ``lpaf`` (``--policy.type=lpaf``); lerobot finds
  ``LpafPolicy`` and ``make_lpaf_pre_post_processors`` in the sibling ``modeling_lpaf`` / ``processor_lpaf``
  modules by naming convention;
- the processor step ``lpaf_task_tokenizer`` (rebuilt from a saved ``policy_preprocessor.json``).
"""

from .configuration_lpaf import LpafConfig
from .modeling_lpaf import LpafPolicy
from .processor_lpaf import LpafTaskTokenizerStep, make_lpaf_pre_post_processors

__all__ = ["LpafConfig", "LpafPolicy", "LpafTaskTokenizerStep", "make_lpaf_pre_post_processors"]
