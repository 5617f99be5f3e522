"""A trained 9-channel MobileNetV2 classifier carried into a wider one that computes the same function, so that
training can go on with more capacity from where the narrower network stopped instead of from scratch.

This is Chen, Goodfellow and Shlens (2016, "Net2Net: Accelerating learning via knowledge transfer", Sec. 2.2,
Net2WiderNet). Every group of channels that one layer writes and others read (a block's hidden width, a stage's
residual stream) grows from n to m channels: channel j of the wider group is a copy of channel g(j) of the narrower
one (g(j) = j for j < n, a random channel for the rest). Each layer writing the group copies that channel's filter,
bias and batch norm; each layer reading it divides the weights it gives a channel by how many copies that channel
has, so their sum is unchanged. ReLU6 acts on each channel alone and a depthwise filter reads only its own channel,
so copies stay copies through both, and a residual stream keeps one mapping for all the blocks that add to it.
In train mode the copies' batch statistics are the same as the original's, so the function is preserved there too.

Copies would get identical gradients and never part, so the new filters get a little noise (``noise`` times the
layer's weight spread), which changes the function by about that much (Net2Net's noise, its Sec. 2.2). With Adam
that was not enough here: after an epoch the copies of theta-crop's classifier were still within about 1 % of their
originals. So there is a second way, ``new_channels="fresh"`` (the default): the extra channels keep the wider
network's own random initialisation, and every layer reads them with zero weights to begin with, which preserves the
function as exactly and leaves nothing tied (the zero weights get gradients at once, from the fresh channels'
activations).
"""

from __future__ import annotations

import torch
from torch import nn

from theta_sim.errors import ThetaSimError
from theta_sim.perception.architectures import NEW_CHANNELS, require


def widen_classifier(narrow: nn.Module, wide: nn.Module, seed: int = 0, noise: float = 1e-2,
                     new_channels: str = "fresh") -> None:
    """Set ``wide`` (an AngleClassifier with ``fusion="stack"``, at least as wide as ``narrow`` in every layer) to
    compute what ``narrow`` computes: its extra channels its own random ones read with zero weights
    (``"fresh"``, ``wide`` as built), or copies of ``narrow``'s plus ``noise`` (``"copy"``; ``seed`` picks the
    channels copied and the noise). Both models are left in the mode they
    were in."""
    require("way to make new channels", new_channels, NEW_CHANNELS)
    for model in (narrow, wide):
        if getattr(model, "fusion", None) != "stack":
            raise ThetaSimError("only the paper's stacked 9-channel classifier can be widened (fusion 'stack')")
    generator = torch.Generator().manual_seed(seed)
    fresh = new_channels == "fresh"
    source, target = narrow.net.features, wide.net.features
    if len(source) != len(target):
        raise ThetaSimError(f"the classifiers have {len(source)} and {len(target)} feature blocks")
    with torch.no_grad():
        # the first convolution reads the 9 input channels as they are
        channels = _Mapping.identity(source[0][0].in_channels, fresh)
        for old, new in zip(source, target):
            if hasattr(old, "use_res_connect"):
                channels = _widen_block(old, new, channels, generator, noise)
            else:  # the stem (block 0) and the last 1x1 convolution: convolution, batch norm, ReLU6
                out = _Mapping.grown(old[0].out_channels, new[0].out_channels, generator, fresh)
                _copy_convolution(old[0], new[0], channels, out, generator, noise)
                _copy_norm(old[1], new[1], out)
                channels = out
        old_linear, new_linear = narrow.net.classifier[-1], wide.net.classifier[-1]
        _copy_linear(old_linear, new_linear, channels)


class _Mapping:
    """Which narrower channel each channel of a wider group copies, and how many copies each narrower one has; with
    ``fresh``, the extra channels copy none (the layers reading the group give them zero weights)."""

    def __init__(self, source: torch.Tensor, narrow: int, fresh: bool) -> None:
        self.source, self.fresh = source, fresh
        self.copies = torch.ones(narrow) if fresh else torch.bincount(source, minlength=narrow).float()

    @classmethod
    def identity(cls, channels: int, fresh: bool) -> _Mapping:
        return cls(torch.arange(channels), channels, fresh)

    @classmethod
    def grown(cls, narrow: int, wide: int, generator: torch.Generator, fresh: bool) -> _Mapping:
        if wide < narrow:
            raise ThetaSimError(f"a layer has {narrow} channels in the trained classifier and {wide} in the new one: "
                                "a classifier can only be widened")
        extra = torch.randint(0, narrow, (wide - narrow,), generator=generator)
        return cls(torch.cat([torch.arange(narrow), extra]), narrow, fresh)

    @property
    def new(self) -> torch.Tensor:
        """Which of the wider group's channels are copies (not the originals)."""
        return torch.arange(len(self.source)) >= len(self.copies)


def _widen_block(old: nn.Module, new: nn.Module, channels: _Mapping, generator: torch.Generator,
                 noise: float) -> _Mapping:
    """One InvertedResidual: [1x1 expansion (absent when t = 1)], 3x3 depthwise, 1x1 linear projection, batch norm.
    Returns the mapping of its output channels."""
    old_layers, new_layers = list(old.conv), list(new.conv)
    if len(old_layers) != len(new_layers):
        raise ThetaSimError("the classifiers' blocks are built differently")
    hidden = channels
    if len(old_layers) == 4:  # expansion first
        hidden = _Mapping.grown(old_layers[0][0].out_channels, new_layers[0][0].out_channels, generator,
                                channels.fresh)
        _copy_convolution(old_layers[0][0], new_layers[0][0], channels, hidden, generator, noise)
        _copy_norm(old_layers[0][1], new_layers[0][1], hidden)
        old_layers, new_layers = old_layers[1:], new_layers[1:]
    depthwise_old, depthwise_new = old_layers[0][0], new_layers[0][0]
    if hidden.fresh:
        depthwise_new.weight[:len(hidden.copies)] = depthwise_old.weight
    else:
        new_weight = depthwise_old.weight[hidden.source].clone()
        depthwise_new.weight.copy_(_with_noise(new_weight, hidden.new, generator, noise))
    _copy_norm(old_layers[0][1], new_layers[0][1], hidden)
    # a block that adds its input to its output must keep its input's mapping, for the sum to be a copy too
    out = channels if old.use_res_connect else \
        _Mapping.grown(old_layers[1].out_channels, new_layers[1].out_channels, generator, channels.fresh)
    _copy_convolution(old_layers[1], new_layers[1], hidden, out, generator, noise)
    _copy_norm(old_layers[2], new_layers[2], out)
    return out


def _copy_convolution(old: nn.Conv2d, new: nn.Conv2d, inputs: _Mapping, outputs: _Mapping,
                      generator: torch.Generator, noise: float) -> None:
    """A dense convolution: the new filter j is old filter g_out(j), reading input channel i as old input g_in(i)
    divided by that channel's copies."""
    if old.groups != 1 or new.groups != 1:
        raise ThetaSimError("a grouped convolution where a dense one was expected")
    if new.in_channels != len(inputs.source) or new.out_channels != len(outputs.source):
        raise ThetaSimError(f"a convolution of the new classifier is {new.in_channels} -> {new.out_channels} channels, "
                            f"not {len(inputs.source)} -> {len(outputs.source)}: built at another width?")
    if outputs.fresh:  # the old filters in place, the new ones as initialised; no old channel reads a new one
        narrow_out, narrow_in = old.weight.shape[:2]
        new.weight[:narrow_out, :narrow_in] = old.weight
        new.weight[:narrow_out, narrow_in:] = 0
    else:
        weight = old.weight[outputs.source][:, inputs.source] / inputs.copies[inputs.source].view(1, -1, 1, 1)
        new.weight.copy_(_with_noise(weight, outputs.new, generator, noise))
    if old.bias is not None and outputs.fresh:
        new.bias[:len(old.bias)] = old.bias
    elif old.bias is not None:
        new.bias.copy_(old.bias[outputs.source])


def _copy_norm(old: nn.BatchNorm2d, new: nn.BatchNorm2d, outputs: _Mapping) -> None:
    for name in ("weight", "bias", "running_mean", "running_var"):
        if outputs.fresh:  # the new channels keep their initial scale, shift and statistics
            getattr(new, name)[:len(outputs.copies)] = getattr(old, name)
        else:
            getattr(new, name).copy_(getattr(old, name)[outputs.source])


def _copy_linear(old: nn.Linear, new: nn.Linear, inputs: _Mapping) -> None:
    if old.out_features != new.out_features or new.in_features != len(inputs.source):
        raise ThetaSimError(f"the classifiers' last layers differ: {old.in_features} -> {old.out_features} and "
                            f"{new.in_features} -> {new.out_features}")
    if inputs.fresh:
        new.weight[:, :old.in_features] = old.weight
        new.weight[:, old.in_features:] = 0
    else:
        new.weight.copy_(old.weight[:, inputs.source] / inputs.copies[inputs.source].view(1, -1))
    new.bias.copy_(old.bias)


def _with_noise(weight: torch.Tensor, copied: torch.Tensor, generator: torch.Generator,
                noise: float) -> torch.Tensor:
    """``weight`` with Gaussian noise of ``noise`` x its spread on the filters of the copied channels."""
    if noise == 0 or not copied.any():
        return weight
    spread = weight.std() if weight.numel() > 1 else weight.abs().mean()
    jitter = torch.randn(weight[copied].shape, generator=generator) * spread * noise
    weight = weight.clone()
    weight[copied] += jitter
    return weight
