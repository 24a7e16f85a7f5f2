"""MERLIN's and the baseline's forward passes, and MERLIN's gradient routing."""

import pytest
import torch

from merlin.models import Merlin, Zhu2017, room_loss


def batch(n=6, size=40, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(n, 3, size, size, generator=g), torch.rand(n, 3, size, size, generator=g)


def test_merlin_outputs():
    torch.manual_seed(0)
    model = Merlin(n_experts=3, n_rooms=4, image_size=40, feature_dim=64, hidden=32)
    out = model(*batch())
    assert out["policy"].shape == (6, 4) and out["value"].shape == (6,)
    assert out["weights"].shape == (6, 3) and out["room_logits"].shape == (6, 4)
    torch.testing.assert_close(out["policy"].sum(1), torch.ones(6))
    torch.testing.assert_close(out["weights"].sum(1), torch.ones(6))


def _grads(module):
    return [p.grad for p in module.parameters()]


def _touched(module) -> bool:
    return any(g is not None and g.abs().sum() > 0 for g in _grads(module))


def test_rl_loss_never_reaches_the_room_classifier():
    torch.manual_seed(0)
    model = Merlin(n_experts=2, n_rooms=3, image_size=40, feature_dim=64, hidden=32)
    out = model(*batch())
    actions = torch.tensor([0, 1, 2, 3, 0, 1])
    returns = torch.randn(6)
    advantage = returns - out["value"].detach()
    log_prob = torch.log(out["policy"].gather(1, actions[:, None]).squeeze(1))
    entropy = -(out["policy"] * torch.log(out["policy"])).sum(1)
    loss = -(log_prob * advantage).mean() + 0.5 * (returns - out["value"]).pow(2).mean() - 0.01 * entropy.mean()
    loss.backward()
    assert not _touched(model.room_classifier)
    assert _touched(model.extractor) and _touched(model.attention)
    assert all(_touched(e) for e in model.experts)


@pytest.mark.parametrize("kind", ["paper", "cross_entropy"])
def test_room_loss_reaches_only_the_classifier_and_the_extractor(kind):
    torch.manual_seed(0)
    model = Merlin(n_experts=2, n_rooms=3, image_size=40, feature_dim=64, hidden=32)
    out = model(*batch())
    room_loss(out["room_logits"], torch.tensor([0, 1, 2, 0, 1, 2]), kind).backward()
    assert _touched(model.room_classifier) and _touched(model.extractor)
    for part in (model.attention, *model.experts, *model.expert_policy, *model.expert_value):
        assert not _touched(part)


def test_paper_room_loss_value():
    logits = torch.tensor([[0.0, 0.0], [10.0, -10.0]])
    # uniform over two rooms: 1 - 0.5; confident and right: about 0
    torch.testing.assert_close(room_loss(logits, torch.tensor([1, 0])), torch.tensor((0.5 + 0.0) / 2), atol=1e-6,
                               rtol=0)


def test_zhu2017_heads():
    torch.manual_seed(0)
    joint = Zhu2017(heads=1, image_size=40, feature_dim=64)
    out = joint(*batch())
    assert out["policy"].shape == (6, 4) and out["value"].shape == (6,)
    oracle = Zhu2017(heads=3, image_size=40, feature_dim=64)
    env = torch.tensor([0, 1, 2, 0, 1, 2])
    out = oracle(*batch(), env_index=env)
    torch.testing.assert_close(out["policy"].sum(1), torch.ones(6))
    out["value"][env == 1].sum().backward()
    assert _touched(oracle.hidden[1]) and not _touched(oracle.hidden[0]) and not _touched(oracle.hidden[2])
    with pytest.raises(ValueError, match="env_index"):
        oracle(*batch())


def test_too_small_images_are_refused():
    with pytest.raises(ValueError, match="at least 36"):
        Merlin(n_experts=1, n_rooms=1, image_size=32)


def test_zhu2017_ablation_variants_keep_the_default_layout_and_route_the_room_loss():
    from merlin.config import TrainConfig
    from merlin.learner import actor_critic_loss

    torch.manual_seed(0)
    default = Zhu2017(heads=1, image_size=40, feature_dim=64)
    # the default has the layout of every checkpoint saved before the variants existed
    assert sorted({k.split(".")[0] for k in default.state_dict()}) == [
        "extractor", "fusion", "hidden", "policy_head", "siamese", "value_head"]
    variant = Zhu2017(heads=1, image_size=40, feature_dim=64, width=48, norm=True, n_rooms=3)
    current, target = batch()
    out = variant(current, target)
    assert out["room_logits"].shape == (6, 3) and variant.fusion[0].in_features == 96
    # the target code stands in for the target image, normalised like the current branch
    torch.testing.assert_close(variant(current, target_code=variant.encode_target(target[:1]))["policy"],
                               variant(current, target[:1].expand_as(target))["policy"])
    config = TrainConfig(model="zhu2017", room_weight=0.0, imitation=0.0)
    rooms = torch.tensor([0, 1, 2, 0, 1, 2])
    rl, _ = actor_critic_loss(variant, config, current, target, torch.tensor([0, 1, 2, 3, 0, 1]), rooms, torch.randn(6))
    rl.backward()
    assert not _touched(variant.room_classifier)  # the RL loss never reaches the room classifier
    variant.zero_grad()
    room_loss(variant(current, target)["room_logits"], rooms).backward()
    assert _touched(variant.room_classifier) and _touched(variant.siamese) and _touched(variant.extractor)
    assert not any(_touched(m) for m in (variant.fusion, variant.hidden, variant.policy_head, variant.value_head))


def test_merlin_without_layernorm_feeds_the_extractor_outputs_as_they_are():
    torch.manual_seed(0)
    model = Merlin(n_experts=2, n_rooms=2, image_size=40, feature_dim=64, hidden=32, norm=False)
    current, target = batch()
    f = model.features(current, target)
    torch.testing.assert_close(f, torch.cat([model.extractor(current), model.extractor(target)], 1))
    assert not any(isinstance(m, torch.nn.LayerNorm) for m in model.modules())
    normed = Merlin(n_experts=2, n_rooms=2, image_size=40, feature_dim=64, hidden=32)
    half = normed.features(current, target)[:, :64]  # the paper's: each branch standardised over its units
    torch.testing.assert_close(half.mean(1), torch.zeros(6), atol=1e-5, rtol=0)
    # the state dict keeps its keys but for the norms' weights, so a checkpoint is refused rather than misread
    assert {k for k in normed.state_dict()} - {k for k in model.state_dict()} == {
        "norm_current.weight", "norm_current.bias", "norm_target.weight", "norm_target.bias"}


def test_zhu2017_predictor_on_the_branches_is_trained_by_its_loss_below_the_fusion():
    from merlin.models import action_loss

    torch.manual_seed(0)
    model = Zhu2017(heads=1, image_size=40, feature_dim=64, width=48, norm=True, aux_actions=True,
                    aux_input="siamese")
    assert model.action_predictor[0].in_features == 96  # both branches, 48 units each
    current, target = batch()
    optimal = torch.zeros(6, 4, dtype=torch.bool)
    optimal[:, 1] = True
    action_loss(model(current, target)["action_logits"], optimal).sum().backward()
    assert _touched(model.action_predictor) and _touched(model.siamese) and _touched(model.extractor)
    assert not any(_touched(m) for m in (model.fusion, model.hidden, model.policy_head, model.value_head))
    fused = Zhu2017(heads=1, image_size=40, feature_dim=64, width=48, aux_actions=True)
    assert fused.action_predictor[0].in_features == 48
    action_loss(fused(current, target)["action_logits"], optimal).sum().backward()
    assert _touched(fused.fusion)  # the default reads the fused layer
    with pytest.raises(ValueError, match="aux_input"):
        Zhu2017(aux_input="both")


def test_both_models_take_the_extractors_outputs_in_place_of_the_views():
    """extracted=True (the imitation loop runs the CNN once over a batch's distinct views):
    the same outputs and the same gradients as the views themselves."""
    torch.manual_seed(0)
    for model in (Merlin(n_experts=2, n_rooms=3, image_size=40, feature_dim=64, hidden=32, aux_actions=True),
                  Zhu2017(heads=1, image_size=40, feature_dim=64, width=48, norm=True, n_rooms=3)):
        current, target = batch()
        direct = model(current, target)
        model.zero_grad()
        direct["policy"][:, 0].sum().backward()
        expected = [p.grad.clone() for p in model.extractor.parameters()]
        model.zero_grad()
        codes = model.extractor(torch.cat([current, target]))
        via = model(codes[:len(current)], codes[len(current):], extracted=True)
        for key in direct:
            torch.testing.assert_close(via[key], direct[key])
        via["policy"][:, 0].sum().backward()
        for got, want in zip((p.grad for p in model.extractor.parameters()), expected):
            torch.testing.assert_close(got, want)
