"""merlin.policy: a trained policy acting on camera images, as a robot would call it."""

import cv2
import numpy as np
import pytest
import torch
from conftest import make_grid

from gridnav.data.dataset import load_grid, write_grid
from gridnav.env import load_environments
from gridnav.errors import GridnavError
from merlin.config import TrainConfig
from merlin.models import build_model, images
from merlin.policy import Policy


def _policy(model="merlin", rooms=2, **options):
    config = TrainConfig(data=[f"r{i}.h5" for i in range(rooms)], image_size=40, feature_dim=32, hidden=16,
                         model=model, **options)
    torch.manual_seed(0)
    return build_model(config, rooms), config


def test_act_is_the_models_policy_on_views_prepared_as_in_training(tmp_path):
    path = tmp_path / "g.h5"
    write_grid(path, make_grid(np.ones((3, 3), bool), views=1, size=64, seed=0))
    model, config = _policy()
    policy = Policy(model, config, greedy=True)
    (env,) = load_environments([str(path)], image_size=40)
    grid_views = load_grid(path).rgb
    current, target = grid_views[3, 0], grid_views[7, 0]  # 64x64, as stored
    decision = policy.act(current, target)
    with torch.no_grad():  # the same views, resized by the environment's loader
        out = model(images(env.views[3, 0][None]), target=images(env.views[7, 0][None]))
    np.testing.assert_allclose(decision.probabilities, out["policy"][0].numpy(), rtol=1e-6)
    assert decision.index == int(out["policy"][0].argmax()) and decision.action in (
        "forward", "backward", "turn_left", "turn_right")
    assert decision.attention.shape == (2,) and decision.attention.sum() == pytest.approx(1, abs=1e-6)
    assert decision.room in (0, 1) and decision.room_probabilities.sum() == pytest.approx(1, abs=1e-6)


def test_a_camera_image_of_another_aspect_is_centre_cropped_then_resized():
    model, config = _policy()
    policy = Policy(model, config)
    camera = np.random.default_rng(0).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    expected = cv2.resize(np.ascontiguousarray(camera[:, 40:280]), (40, 40), interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(policy.prepare(camera), expected)


def test_sampled_actions_are_seeded_and_follow_the_probabilities():
    model, config = _policy()
    rng = np.random.default_rng(1)
    current, target = (rng.integers(0, 256, (40, 40, 3), dtype=np.uint8) for _ in range(2))
    first, second = Policy(model, config, seed=5), Policy(model, config, seed=5)
    assert [first.act(current, target).index for _ in range(20)] == [second.act(current, target).index
                                                                       for _ in range(20)]
    with torch.no_grad():  # experts that all want (0.55, 0.25, 0.15, 0.05), so frequencies can tell them apart
        for head in model.expert_policy:
            head.weight.zero_()
            head.bias.copy_(torch.log(torch.tensor([0.55, 0.25, 0.15, 0.05])))
    policy, draws = Policy(model, config, seed=3), 600
    counts = np.bincount([policy.act(current, target).index for _ in range(draws)], minlength=4) / draws
    p = policy.act(current, target).probabilities
    assert (np.abs(counts - p) < 4 * np.sqrt(p * (1 - p) / draws)).all(), (counts, p)  # 4 standard errors
    assert p.max() - p.min() > 4 * np.sqrt(0.25 / draws)  # probabilities that the counts can tell apart


def test_inputs_it_cannot_use_and_runs_that_need_the_room_are_refused():
    model, config = _policy()
    policy = Policy(model, config)
    good = np.zeros((40, 40, 3), np.uint8)
    for bad, found in ((np.zeros((40, 40, 3), np.float32), "float32"), (np.zeros((40, 40), np.uint8), "(40, 40)"),
                       (np.zeros((40, 40, 4), np.uint8), "(40, 40, 4)")):
        with pytest.raises(GridnavError, match=r"uint8 RGB array of shape \(H, W, 3\).*" + found.replace("(", r"\(")
                           .replace(")", r"\)")):
            policy.act(bad, good)
    zhu, zhu_config = _policy("zhu2017", zhu_heads="per-env")
    with pytest.raises(GridnavError, match="pass env_index"):
        Policy(zhu, zhu_config)
    assert Policy(zhu, zhu_config, env_index=1).act(good, good).attention is None


@pytest.mark.slow
def test_load_a_trained_run(tmp_path):
    from merlin.trainer import train

    path = tmp_path / "g.h5"
    write_grid(path, make_grid(np.ones((2, 2), bool), views=1, size=40, seed=0))
    run = tmp_path / "run"
    train(TrainConfig(data=[str(path)], steps=200, workers=1, envs_per_worker=2, image_size=40, feature_dim=32,
                      hidden=16, max_steps=10, pretrain_samples=0), run, progress=False, echo=lambda *_: None)
    policy = Policy.load(run, greedy=True)
    view = np.zeros((40, 40, 3), np.uint8)
    assert policy.size == 40 and policy.act(view, view).room == 0


@pytest.mark.slow
def test_a_trained_runs_targets_are_the_ones_it_was_trained_toward(target_run):
    policy = Policy.load(target_run[0])
    assert policy.run_targets() == [3] and policy.run_targets(0) == [3]


def test_run_targets_are_the_configured_targets_per_environment():
    config = TrainConfig(data=["a.h5", "b.h5"], image_size=40, feature_dim=32, hidden=16, targets=[[1, 2], None])
    two = Policy(build_model(config, 2), config)
    assert two.run_targets(0) == [1, 2] and two.run_targets(1) is None
    with pytest.raises(GridnavError, match="pass env_index"):
        two.run_targets()
    anywhere = TrainConfig(data=["a.h5"], image_size=40, feature_dim=32, hidden=16)
    assert Policy(build_model(anywhere, 1), anywhere).run_targets() is None
