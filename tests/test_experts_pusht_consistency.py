"""PushTExpert's consistency options (travel_cost, switch_margin_px): issue 23, pusht3d_diagnosis.md section 7."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from lerobot_lpaf.envs import PUSHT3D_ID
from lerobot_lpaf.envs.experts import PushTExpert
from lerobot_lpaf.envs.pusht3d import rotation_px

# A gym-pusht state [agent_x, agent_y, block_x, block_y, angle] (found by a random search) where the default
# planner's first push flips to the other side of the T when the block moves 1 px along x.
STATE = np.array([301.924, 253.8, 182.709, 284.747, -1.143])
NUDGED = STATE + np.array([0.0, 0.0, 1.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def env():
    env = gym.make(PUSHT3D_ID, obs_type="state")
    yield env
    env.close()


def first_push(env: gym.Env, expert: PushTExpert, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(world direction (2,), end point (2,) px) of the first push ``expert`` plans from ``state``."""
    env.reset(seed=0, options={"reset_to_state": state})
    expert.reset(env)
    targets = expert._plan(env.unwrapped)
    assert expert._last_dir_block is not None, "the planner found no push"
    return rotation_px(env.unwrapped.block_pose()[2]) @ expert._last_dir_block, np.asarray(targets[-1])


def test_default_planner_flips_between_nearly_identical_states(env):
    (dir_a, end_a), (dir_b, end_b) = (first_push(env, PushTExpert(), s) for s in (STATE, NUDGED))
    assert dir_a @ dir_b < 0 and np.linalg.norm(end_a - end_b) > 40


def test_travel_cost_keeps_the_same_push_between_nearly_identical_states(env):
    (dir_a, end_a), (dir_b, end_b) = (
        first_push(env, PushTExpert(travel_cost=0.1), s) for s in (STATE, NUDGED)
    )
    assert dir_a @ dir_b > 0.99 and np.linalg.norm(end_a - end_b) < 5


def second_plan_start(env: gym.Env, expert: PushTExpert) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """From ``STATE``: (pusher (2,), first push's world direction (2,), first action of the second plan (2,))."""
    env.reset(seed=0, options={"reset_to_state": STATE})
    expert.reset(env)
    action = expert.act(env)
    first_dir_block = expert._last_dir_block
    while expert.n_plans < 2:  # execute the first plan; stop at the first action of the second
        env.step(action)
        action = expert.act(env)
    pusher = env.unwrapped.sim.pusher_px()
    return pusher, rotation_px(env.unwrapped.block_pose()[2]) @ first_dir_block, action


def test_switch_margin_continues_the_previous_push_without_walking(env):
    """After its first push the committed expert pushes on from where the pusher stands (one push step along
    the same direction on the T); the default expert walks to a new push."""
    pusher, direction, action = second_plan_start(env, PushTExpert(switch_margin_px=100.0))
    np.testing.assert_allclose(action, pusher + 12.5 * direction, atol=1.0)
    pusher, direction, action = second_plan_start(env, PushTExpert())
    assert np.linalg.norm(action - (pusher + 12.5 * direction)) > 5.0


def test_options_reject_negative_values():
    with pytest.raises(ValueError, match="travel_cost"):
        PushTExpert(travel_cost=-1.0)
