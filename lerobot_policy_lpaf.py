"""Discovery module for the ``lerobot_policy_lpaf`` distribution.

lerobot imports every installed distribution whose name starts with ``lerobot_policy_`` under exactly that
name (``lerobot.utils.import_utils.register_third_party_plugins``). Importing :mod:`lerobot_lpaf` registers
the ``lpaf`` policy type, its processor steps and the ``pusht3d`` / ``buttons3d`` env types.
"""

import lerobot_lpaf  # noqa: F401
