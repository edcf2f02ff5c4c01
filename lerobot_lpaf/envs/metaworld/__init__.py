"""MetaWorld v3 tasks with a moved global camera (LeRobot env type ``metaworld_mv``; issue 25).

- :mod:`.tasks`: the task names and their instructions, and the MetaWorld task env built through our
  ``reset_mocap_welds`` subclass (metaworld 3.0.0 on MuJoCo >= 3.17; no patch of metaworld).
- :mod:`.env`: the gymnasium env (``lerobot_lpaf/MetaWorldMV-v0``): our camera rig as the global camera,
  MetaWorld's ``gripperPOV`` as the wrist camera, hand position and gripper opening as the state.
- :mod:`.expert`: MetaWorld's scripted policy of the task, as our experts' ``reset(env)`` / ``act(env)``.
- :mod:`.config`: the LeRobot ``EnvConfig`` (``--env.type=metaworld_mv``).

Importing this package or :mod:`.config` does not import metaworld or mujoco: metaworld is an optional
dependency (``pip install -e '.[metaworld]'``), imported when an env is built.
"""
