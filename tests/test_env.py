import numpy as np
import pytest
from conftest import make_grid
from gymnasium.utils.env_checker import check_env

from gridnav.data.dataset import write_grid
from gridnav.data.schema import BACKWARD, TURN_LEFT
from gridnav.env import GridNavEnv, Rewards
from gridnav.errors import GridnavError


@pytest.fixture
def two_files(tmp_path):
    paths = []
    for seed, name in ((0, "a"), (1, "b")):
        path = tmp_path / f"{name}.h5"
        write_grid(path, make_grid(views=3, size=12, seed=seed, name=name))
        paths.append(path)
    return paths


def test_check_env(two_files):
    env = GridNavEnv(two_files, image_size=16)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs["current"].shape == (16, 16, 3) and obs["target"].dtype == np.uint8
    assert info["shortest_path"] > 0 and info["env_name"] in ("a", "b")


def test_reward_accounting_on_a_hand_worked_episode(two_files):
    rewards = Rewards(p_stp=0.01, p_cr=0.1, r_ter=10.0, p_ter=1.0)
    env = GridNavEnv(two_files[:1], image_size=8, rewards=rewards, targets=[[1]])
    # the L-room: state 0 is cell (0, 0) facing +x, the target state 1 is the same cell facing +y
    _obs, info = env.reset(seed=3, options={"start": 0})  # start where the hand-worked episode starts
    assert info["state"] == 0 and info["target"] == 1 and info["shortest_path"] == 1
    _, r, terminated, truncated, info = env.step(BACKWARD)   # a wall behind: collision
    assert r == pytest.approx(-0.01 - 0.1) and not terminated and info["collisions"] == 1 and info["state"] == 0
    _, r, terminated, truncated, info = env.step(TURN_LEFT)  # faces +y: the target
    assert r == pytest.approx(-0.01 + 10.0) and terminated and not truncated and info["steps"] == 2


def test_truncation_pays_the_time_penalty(two_files):
    env = GridNavEnv(two_files[:1], image_size=8, max_steps=3, targets=[[1]])
    env.reset(seed=0, options={"start": 0})  # (0, 0) facing +x, a wall behind: backing up never moves
    results = [env.step(BACKWARD) for _ in range(3)]
    assert [r[3] for r in results] == [False, False, True] and not any(r[2] for r in results)
    assert sum(r[1] for r in results) == pytest.approx(-3 * 0.01 - 3 * 0.1 - 1.0)
    assert results[-1][4]["collisions"] == 3


def test_views_are_drawn_among_valid_ones(two_files):
    env = GridNavEnv(two_files[:1], image_size=12)
    _, info = env.reset(seed=1)
    data = env.environments[0]
    seen = set()
    for _ in range(60):
        obs, _, terminated, truncated, info = env.step(TURN_LEFT)
        if terminated or truncated:
            break
        match = [k for k in range(data.views.shape[1]) if (data.views[info["state"], k] == obs["current"]).all()]
        assert match and data.valid[info["state"], match[0]]
        seen.add(match[0])
        np.testing.assert_array_equal(obs["target"], data.views[info["target"], 0])
    assert len(seen) >= 2


def test_starts_reach_the_target(two_files):
    env = GridNavEnv(two_files, image_size=8)
    for seed in range(20):
        _, info = env.reset(seed=seed, options={"env_index": seed % 2})
        assert info["env_index"] == seed % 2 and info["shortest_path"] >= 1


def test_max_distance_draws_starts_near_the_target_uniformly(two_files):
    env = GridNavEnv(two_files, image_size=8)
    room = env.environments[0]
    for limit in (1, 3):
        seen = []
        for seed in range(300):
            _, info = env.reset(seed=seed, options={"env_index": 0, "max_distance": limit})
            seen.append(info["shortest_path"])
            assert 1 <= info["shortest_path"] <= limit
        assert set(seen) == set(range(1, limit + 1))  # every distance the limit allows
    # uniform over the states within the limit: a fixed target's starts, counted
    target = 5
    d = room.shortest_path[:, target]
    allowed = np.flatnonzero((d > 0) & (d <= 3))
    starts = [env.reset(seed=s, options={"env_index": 0, "target": target, "max_distance": 3})[1]["state"]
              for s in range(40 * len(allowed))]
    counts = np.bincount(starts, minlength=len(d))
    assert set(np.flatnonzero(counts)) == set(allowed)
    assert counts[allowed].min() > 0.4 * counts[allowed].mean()
    with pytest.raises(GridnavError, match="max_distance must be at least 1"):
        env.reset(options={"max_distance": 0})


def test_bad_input(tmp_path, two_files):
    with pytest.raises(GridnavError, match="no grid file"):
        GridNavEnv([])
    single = tmp_path / "one.h5"
    write_grid(single, make_grid(free=np.ones((1, 1), bool)))
    env = GridNavEnv([single])  # one cell still has four states
    assert env.environments[0].views.shape[0] == 4
    with pytest.raises(GridnavError, match="targets must be states"):
        GridNavEnv(two_files[:1], targets=[[999]])


def test_files_of_different_image_sizes_are_resized(tmp_path):
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    write_grid(a, make_grid(size=12, seed=0, name="a"))
    write_grid(b, make_grid(size=20, seed=1, name="b"))
    env = GridNavEnv([a, b], image_size=16)
    assert [e.views.shape[2:] for e in env.environments] == [(16, 16, 3), (16, 16, 3)]


def test_a_file_with_a_single_state_is_refused(tmp_path):
    from gridnav.data.dataset import Camera, GridWriter

    path = tmp_path / "one.h5"
    with GridWriter(path, env_name="one", source="sim", grid_step_m=0.5, cell=[[0, 0]], rotation=[0],
                    pose=[[0, 0, 0]], next_state=[[-1, -1, 0, 0]], camera=Camera.pinhole(8, 8, 60, 0.2),
                    num_views=1) as w:
        w.write_views(0, np.zeros((1, 1, 8, 8, 3), np.uint8), np.zeros((1, 1, 3)))
    with pytest.raises(GridnavError, match="only 1 state"):
        GridNavEnv([path])


def test_potential_based_shaping_adds_the_discounted_potential_difference(two_files):
    """Over any episode the shaped rewards add Σ γ^t F_t = w·d(start) − γ^T·w·d(end) to the
    paper's (Ng et al. 1999), whatever the actions, blocked moves included."""
    w, gamma = 0.1, 0.9
    plain = GridNavEnv(two_files[:1], image_size=8, max_steps=40)
    shaped = GridNavEnv(environments=plain.environments, max_steps=40, rewards=Rewards(shaping=w, gamma=gamma))
    actions = np.random.default_rng(0).integers(4, size=40)
    for seed in range(5):
        _, info = plain.reset(seed=seed)
        _, shaped_info = shaped.reset(seed=seed)
        assert shaped_info["state"] == info["state"] and shaped_info["target"] == info["target"]
        distance = plain.environments[0].shortest_path[:, info["target"]]
        start, difference, t = info["state"], 0.0, 0
        for t, action in enumerate(actions):
            *_, r, term, trunc, info = plain.step(action)
            *_, r_shaped, _, _, _ = shaped.step(action)
            difference += gamma**t * (r_shaped - r)
            if term or trunc:
                break
        assert difference == pytest.approx(w * distance[start] - gamma ** (t + 1) * w * distance[info["state"]])


def test_optimal_actions_are_the_steps_along_a_shortest_path(two_files):
    from gridnav.env import optimal_actions

    env = GridNavEnv(two_files[:1], image_size=8).environments[0]
    n = len(env.next_state)
    states, targets = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    mask = optimal_actions(env, states, targets)
    assert mask.shape == (n, n, 4)
    for s, g in np.ndindex(n, n):
        d = env.shortest_path[s, g]
        expected = [a for a in range(4) if env.next_state[s, a] >= 0 and d > 0
                    and env.shortest_path[env.next_state[s, a], g] == d - 1]
        assert np.flatnonzero(mask[s, g]).tolist() == expected
        assert (d <= 0) or expected  # every state that reaches its target has a next-best action
