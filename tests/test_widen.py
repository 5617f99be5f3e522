"""A narrower classifier carried into a wider one that computes the same function (Net2WiderNet)."""

from __future__ import annotations

import pytest
import torch

from theta_sim.errors import ThetaSimError
from theta_sim.perception.models import AngleClassifier
from theta_sim.perception.widen import widen_classifier


def _trained_looking(width: float) -> AngleClassifier:
    """A classifier whose batch norms are not at their initial identity, as a trained one's are not."""
    model = AngleClassifier(width)
    generator = torch.Generator().manual_seed(3)
    for module in model.modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            for name, low, high in (("running_mean", -0.5, 0.5), ("running_var", 0.5, 2.0), ("weight", 0.5, 1.5),
                                    ("bias", -0.2, 0.2)):
                tensor = getattr(module, name)
                tensor.data = low + (high - low) * torch.rand(tensor.shape, generator=generator)
    return model


@pytest.fixture(scope="module")
def narrow():
    torch.manual_seed(0)
    return _trained_looking(0.5)


def _run(model, views, train):
    model.train(train)
    torch.manual_seed(7)  # the same dropout mask for both networks (the last features are 1280 wide in both)
    with torch.no_grad():
        return model(views)


@pytest.mark.parametrize("new_channels", ["copy", "fresh"])
def test_the_wider_classifier_computes_what_the_narrower_did(narrow, new_channels):
    views = torch.rand(4, 9, 64, 64)
    wide = AngleClassifier(1.0)
    widen_classifier(narrow, wide, noise=0, new_channels=new_channels)
    assert sum(p.numel() for p in wide.parameters()) > 1.3 * sum(p.numel() for p in narrow.parameters())
    for train in (False, True):  # eval mode, and train mode with each batch's own statistics
        expected = _run(narrow, views, train)
        assert torch.allclose(_run(wide, views, train), expected, atol=1e-4 * float(expected.abs().max()))


def test_the_copies_get_noise_that_moves_the_output_only_a_little(narrow):
    views = torch.rand(4, 9, 64, 64)
    wide = AngleClassifier(1.0)
    widen_classifier(narrow, wide, seed=1, noise=1e-2, new_channels="copy")
    expected, got = _run(narrow, views, False), _run(wide, views, False)
    difference = float((got - expected).abs().max())
    assert 0 < difference < 0.05 * float(expected.abs().max())
    # the stem's first filters are the narrower network's (16), the rest copies with noise: none identical to
    # another
    stem, original = (model.net.features[0][0].weight.detach().flatten(1) for model in (wide, narrow))
    assert len(stem) > len(original) and torch.equal(stem[:len(original)], original)
    distances = torch.cdist(stem, stem) + torch.eye(len(stem)) * 1e9
    assert float(distances.min()) > 0


def test_fresh_channels_are_the_wider_networks_own_and_read_with_zero_weights(narrow):
    wide = AngleClassifier(1.0)
    initial = wide.net.features[0][0].weight.detach().clone()
    widen_classifier(narrow, wide, new_channels="fresh")
    stem, original = wide.net.features[0][0].weight, narrow.net.features[0][0].weight
    assert torch.equal(stem[:len(original)], original) and torch.equal(stem[len(original):], initial[len(original):])
    # block 1 (no expansion) projects the stem: its old outputs read the new stem channels with zero weights
    projection = wide.net.features[1].conv[1].weight
    old_out = narrow.net.features[1].conv[1].weight.shape[0]
    assert torch.count_nonzero(projection[:old_out, len(original):]) == 0


def test_only_a_stacked_classifier_is_widened_and_only_to_more_channels(narrow):
    with pytest.raises(ThetaSimError, match="can only be widened"):
        widen_classifier(narrow, AngleClassifier(0.35))
    with pytest.raises(ThetaSimError, match="stacked"):
        widen_classifier(narrow, AngleClassifier(1.0, fusion="views"))
    with pytest.raises(ThetaSimError, match="way to make new channels"):
        widen_classifier(narrow, AngleClassifier(1.0), new_channels="random")
