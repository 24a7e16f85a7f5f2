"""GridVectorEnv: B episodes as tensors, the same episodes as GridNavEnv step by step."""

import numpy as np
import pytest
import torch
from conftest import make_grid

from gridnav.data.dataset import write_grid
from gridnav.env import GridNavEnv, GridVectorEnv, load_environments
from gridnav.env.rewards import Rewards
from gridnav.errors import GridnavError


@pytest.fixture
def rooms(tmp_path):
    paths = []
    for seed, name, views in ((0, "left", 1), (1, "right", 3)):
        path = tmp_path / f"{name}.h5"
        write_grid(path, make_grid(views=views, size=8, seed=seed, name=name))
        paths.append(path)
    return paths


@pytest.mark.parametrize("shaping", [0.0, 0.1])
def test_every_step_matches_gridnavenv_on_the_same_episodes(rooms, shaping):
    rewards = Rewards(shaping=shaping)
    environments = load_environments(rooms, image_size=8)
    vec = GridVectorEnv(environments=environments, num_envs=6, max_steps=12, rewards=rewards)
    singles = [GridNavEnv(environments=environments, max_steps=12, rewards=rewards) for _ in range(6)]
    obs, info = vec.reset(seed=3)

    def mirror(j, info):  # the same episode in GridNavEnv: its start, target and room
        return singles[j].reset(seed=j, options={"env_index": int(info["env_index"][j]),
                                                 "start": int(info["state"][j]), "target": int(info["target"][j])})

    for j in range(6):
        mirror(j, info)
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(200):
        actions = rng.integers(0, 4, 6)
        obs, reward, terminated, truncated, infos = vec.step(actions)
        for j in range(6):
            o, r, term, trunc, i = singles[j].step(int(actions[j]))
            assert abs(float(reward[j]) - r) < 1e-6 and bool(terminated[j]) == term and bool(truncated[j]) == trunc
            final = infos["final_info"] if (term or trunc) else infos
            for key in ("env_index", "collisions", "steps", "shortest_path", "state", "target"):
                assert int(final[key][j]) == i[key], key
            env = environments[i["env_index"]]
            shown = (infos["final_obs"] if term or trunc else obs)["current"][j].numpy()
            candidates = env.views[i["state"], np.flatnonzero(env.valid[i["state"]])]
            assert any(np.array_equal(shown, c) for c in candidates)  # a valid view of the state
            if len(candidates) == 1:
                np.testing.assert_array_equal(shown, o["current"])
            if term or trunc:
                episodes += 1
                mirror(j, infos)  # the new episode, started in the same step
            np.testing.assert_array_equal(obs["target"][j].numpy(),
                                          environments[int(infos["env_index"][j])].views[int(infos["target"][j]), 0])
    assert episodes > 20


def test_episodes_are_drawn_as_gridnavenv_draws_them(rooms):
    environments = load_environments(rooms, image_size=8, targets=[[3, 9], None])
    vec = GridVectorEnv(environments=environments, num_envs=512, max_steps=5)
    _, info = vec.reset(seed=1)
    env_index, target, state = (info[k].numpy() for k in ("env_index", "target", "state"))
    assert set(target[env_index == 0]) == {3, 9}  # a room's fixed targets
    assert 0.4 < (env_index == 0).mean() < 0.6  # rooms uniformly
    for e, t, s in zip(env_index, target, state):
        assert environments[e].shortest_path[s, t] > 0  # a start that reaches the target, never the target
    # seeded: the same episodes again
    _, again = vec.reset(seed=1)
    assert all(torch.equal(info[k], again[k]) for k in ("env_index", "target", "state"))
    _, fixed = vec.reset(options={"env_index": 1, "start": 0, "target": 5})
    assert set(fixed["env_index"].tolist()) == {1} and set(fixed["state"].tolist()) == {0}


def test_max_distance_limits_the_starts_per_environment(rooms):
    environments = load_environments(rooms, image_size=8)
    vec = GridVectorEnv(environments=environments, num_envs=256, max_steps=3)
    vec.max_distance = [1, 4]
    _, info = vec.reset(seed=0)
    first = {0: [], 1: []}
    for _ in range(10):  # starts at reset and at the autoresets
        for e, d in zip(info["env_index"].tolist(), info["shortest_path"].tolist()):
            first[e].append(d)
        _, _, _, _, info = vec.step(torch.randint(0, 4, (256,)))
    assert set(first[0]) == {1} and set(first[1]) == {1, 2, 3, 4}
    vec.max_distance = 2  # one limit for every environment
    _, info = vec.reset(seed=1)
    assert set(info["shortest_path"].tolist()) == {1, 2}
    vec.max_distance = None
    _, info = vec.reset(seed=1)
    assert info["shortest_path"].max() > 4
    for bad in ([1, 2, 3], 0):
        vec.max_distance = bad
        with pytest.raises(GridnavError, match="max_distance must be one limit"):
            vec.reset(seed=0)


def test_bad_actions_devices_and_options_are_refused(rooms):
    vec = GridVectorEnv(rooms, num_envs=4, image_size=8)
    with pytest.raises(GridnavError, match="call reset"):
        vec.step([0, 0, 0, 0])
    vec.reset(seed=0)
    with pytest.raises(GridnavError, match=r"actions must be in 0\.\.3"):
        vec.step([0, 4, 0, 0])
    if not torch.cuda.is_available():
        with pytest.raises(GridnavError, match="no CUDA device"):
            GridVectorEnv(rooms, num_envs=4, image_size=8, device="cuda")
    with pytest.raises(GridnavError, match="not a device"):
        GridVectorEnv(rooms, num_envs=4, image_size=8, device="tpu:x")


def test_optimal_actions_match_the_environments(rooms):
    from gridnav.env import optimal_actions

    environments = load_environments(rooms, image_size=8)
    vec = GridVectorEnv(environments=environments, num_envs=64)
    _, info = vec.reset(seed=5)
    expected = np.stack([optimal_actions(environments[e], s, t) for e, s, t in
                         zip(*(info[k].numpy() for k in ("env_index", "state", "target")))])
    np.testing.assert_array_equal(vec.optimal_actions().numpy(), expected)
