"""THETA's two networks, built from torchvision (training side: this module needs torch).

- The classifier: torchvision ``mobilenet_v2`` with a 9-channel first convolution (three RGB views, stack_views'
  layout) and logits shaped (batch, 15, 10): 15 joints x 10 angle bins (paper, Sec. III-C); or, beyond the
  paper, the same network shared by the three views with their features fused before the last layer, or the
  paper's network with a stem of its own for each view.
- The segmenter: binary hand / background. ``deeplabv3_resnet50`` as in the paper, or ``lraspp_mobilenet_v3_large``,
  the light variant fit for real time on a CPU, or LR-ASPP on ``mobilenet_v3_small`` (``lraspp-small``), lighter
  still: torchvision builds LR-ASPP only on the large backbone, Howard et al. (2019, "Searching for MobileNetV3",
  Sec. 6.3) pair it with both. All output (batch, 2, H, W) logits for RGB input normalised with
  ImageNet's mean and standard deviation (SEGMENTER_MEAN / SEGMENTER_STD), as torchvision's weights expect.

No weights are downloaded: a model starts from scratch, or from a local file of torchvision's weights with
:func:`load_pretrained`, which also freezes the early layers as the paper does.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from theta_sim.errors import ThetaSimError
from theta_sim.joints import NUM_BINS, NUM_JOINTS
from theta_sim.perception.architectures import FUSIONS, SEGMENTERS, require

VIEW_CHANNELS = 9


class AngleClassifier(nn.Module):
    """MobileNetV2 on the 9-channel views -> (batch, 15, 10) bin logits.

    ``fusion`` says where the three views meet:
    - ``stack`` (the paper's): one network whose first convolution takes all 9 channels at once, so the three
      views are mixed pixel by pixel although they are not aligned (each sees the hand from another side);
    - ``views``: one shared 3-channel MobileNetV2 runs on each view, and the three pooled feature vectors are
      concatenated before the linear layer, so every view keeps its own features up to the end;
    - ``stem``: the paper's network, but each view has a stem of its own (first convolution and first block, as
      grouped convolutions with one group per view, each as wide as a single image's stem), so the views meet at
      the second block's expansion instead of being mixed pixel by pixel at the input (at width 0.75 the stacked
      network has 24 channels there for all three views, this one 24 for each).
    The input is the same 9-channel tensor in every case, so the policy's interface does not change.

    ``keypoints`` > 0 adds, for training only, a read-out of that many 3-D hand keypoints from the pooled features
    (beyond the paper: TrainConfig.keypoint_loss). ``heatmaps`` > 0 adds, for training only, a read-out of that
    many keypoint heat maps per view from the stride-8 and stride-16 features (TrainConfig.heatmap_loss,
    theta_sim.perception.heatmaps).
    """

    def __init__(self, width_mult: float = 1.0, dropout: float = 0.2, fusion: str = "stack",
                 keypoints: int = 0, heatmaps: int = 0) -> None:
        super().__init__()
        from torchvision.models import mobilenet_v2

        require("fusion", fusion, FUSIONS)
        self.width_mult, self.fusion = width_mult, fusion
        net = mobilenet_v2(weights=None, num_classes=NUM_JOINTS * NUM_BINS, width_mult=width_mult, dropout=dropout)
        if fusion == "stack":
            first = net.features[0][0]
            net.features[0][0] = nn.Conv2d(VIEW_CHANNELS, first.out_channels, first.kernel_size, first.stride,
                                           first.padding, bias=False)
        elif fusion == "stem":
            _give_each_view_a_stem(net)
        else:
            views = VIEW_CHANNELS // 3
            net.classifier[-1] = nn.Linear(views * net.last_channel, NUM_JOINTS * NUM_BINS)
        self.net = net
        # training only: a linear read-out of the same pooled features, so the features must also place the hand's
        # keypoints; inference (and the ONNX export) never runs it
        self.keypoints = nn.Linear(net.classifier[-1].in_features, 3 * keypoints) if keypoints else None
        self.heatmaps = None
        if heatmaps:
            fine, coarse = (net.features[i].out_channels for i in HEATMAP_TAPS)
            maps = heatmaps if fusion == "views" else 3 * heatmaps  # a shared network sees one view at a time
            self.heatmaps = _HeatmapHead(fine, coarse, maps)

    def forward(self, views: torch.Tensor, with_keypoints: bool = False, with_heatmaps: bool = False):
        """(batch, 15, 10) bin logits; with ``with_keypoints`` and / or ``with_heatmaps`` a tuple of the logits and
        the (batch, keypoints, 3) read-out and / or the (batch, 3 views, keypoints, h, w) heat-map logits, in that
        order (DDP needs everything from one forward call)."""
        batch = views.shape[0]
        if self.fusion == "views":
            views = views.reshape(batch * 3, 3, views.shape[2], views.shape[3])
        if with_heatmaps:
            if self.heatmaps is None:
                raise ThetaSimError("this classifier was built without a heat-map read-out")
            features, taps = _features_and_taps(self.net.features, views, HEATMAP_TAPS)
            maps = self.heatmaps(*taps)
            maps = maps.view(batch, 3, -1, *maps.shape[2:])
        else:
            features = self.net.features(views)
        pooled = nn.functional.adaptive_avg_pool2d(features, 1).reshape(batch, -1)  # "views": side by side
        logits = self.net.classifier(pooled).view(batch, NUM_JOINTS, NUM_BINS)
        if not (with_keypoints or with_heatmaps):
            return logits
        extras = (logits,)
        if with_keypoints:
            if self.keypoints is None:
                raise ThetaSimError("this classifier was built without a keypoint read-out")
            extras += (self.keypoints(pooled).view(batch, -1, 3),)
        return extras + (maps,) if with_heatmaps else extras


# MobileNetV2's blocks whose outputs the heat maps read: the last at output stride 8 and the last at 16 (Sandler et
# al. 2018, Table 2: blocks 4-6 at stride 8, 7-13 at 16); at a 96x96 input, 12x12 and 6x6 maps
HEATMAP_TAPS = (6, 13)


def _features_and_taps(blocks: nn.Sequential, image: torch.Tensor, taps: tuple[int, ...]):
    """``blocks``' output and, in ``taps``' order, the outputs of the blocks they name."""
    found = {}
    for index, block in enumerate(blocks):
        image = block(image)
        if index in taps:
            found[index] = image
    return image, [found[index] for index in taps]


class _HeatmapHead(nn.Module):
    """Heat-map logits at the fine features' resolution: the coarse features scaled up and joined to the fine,
    a 3x3 convolution, then one 1x1 output channel per map."""

    def __init__(self, fine: int, coarse: int, maps: int, hidden: int = 64) -> None:
        super().__init__()
        from torchvision.ops.misc import Conv2dNormActivation

        self.mix = Conv2dNormActivation(fine + coarse, hidden, kernel_size=3, activation_layer=nn.ReLU6)
        self.out = nn.Conv2d(hidden, maps, 1)

    def forward(self, fine: torch.Tensor, coarse: torch.Tensor) -> torch.Tensor:
        coarse = nn.functional.interpolate(coarse, size=fine.shape[2:], mode="bilinear", align_corners=False)
        return self.out(self.mix(torch.cat([fine, coarse], dim=1)))


def _give_each_view_a_stem(net: nn.Module) -> None:
    """Replace MobileNetV2's first convolution and first block by three of each, one per view, as grouped
    convolutions (groups = 3, in stack_views' channel order), each as wide as the single-image network's; the
    second block's expansion then reads all three stems and keeps the single-image network's hidden width."""
    from torchvision.models.mobilenetv2 import InvertedResidual
    from torchvision.ops.misc import Conv2dNormActivation

    views = VIEW_CHANNELS // 3
    first, block = net.features[0][0], net.features[1]
    stem, mid = first.out_channels, block.out_channels
    second = net.features[2]
    net.features[0] = Conv2dNormActivation(VIEW_CHANNELS, views * stem, stride=first.stride[0], groups=views,
                                           norm_layer=nn.BatchNorm2d, activation_layer=nn.ReLU6)
    # the first block has no expansion: a depthwise 3x3 and a linear pointwise projection (Sandler et al. 2018,
    # Table 2, t = 1), here the projection grouped by view
    net.features[1] = nn.Sequential(
        Conv2dNormActivation(views * stem, views * stem, stride=1, groups=views * stem, norm_layer=nn.BatchNorm2d,
                             activation_layer=nn.ReLU6),
        nn.Conv2d(views * stem, views * mid, 1, groups=views, bias=False), nn.BatchNorm2d(views * mid))
    hidden = second.conv[0][0].out_channels  # what the single-image network expands its stem's output to
    net.features[2] = InvertedResidual(views * mid, second.out_channels, second.stride, hidden / (views * mid))


class Segmenter(nn.Module):
    """A torchvision segmentation model returning only its (batch, 2, H, W) logits (ONNX wants a tensor out)."""

    def __init__(self, kind: str = "lraspp") -> None:
        super().__init__()
        from torchvision.models import segmentation

        require("segmenter", kind, SEGMENTERS)
        self.kind = kind
        if kind == "lraspp-small":
            self.net = _lraspp_small(num_classes=2)
        else:
            build = {"lraspp": segmentation.lraspp_mobilenet_v3_large,
                     "deeplabv3": segmentation.deeplabv3_resnet50}[kind]
            extra = {"aux_loss": False} if kind == "deeplabv3" else {}
            self.net = build(weights=None, weights_backbone=None, num_classes=2, **extra)
        # torchvision's MobileNetV3 keeps BatchNorm running statistics with momentum 0.01, tuned for ImageNet's
        # long schedules; in a few hundred steps from scratch they stay near their initial values and the model in
        # eval mode predicts no hand at all (measured: IoU 0.81 in train mode, 0.0 in eval after one epoch).
        for module in self.net.modules():
            if isinstance(module, nn.BatchNorm2d):
                module.momentum = 0.1

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.net(image)["out"]

    def early_layer_prefixes(self) -> tuple[str, ...]:
        """Parameter-name prefixes of the backbone's layers up to the first at output stride 8: the early layers
        that the paper freezes when it starts from pretrained weights (Sec. III-B). For ResNet-50 that is its stem,
        layer1 and layer2 (DeepLabV3 dilates the rest, which stays at stride 8); for MobileNetV3-Large the blocks
        up to torchvision's low-level tap for LR-ASPP. Found with a probe in eval mode, so the BatchNorm
        statistics stay untouched."""
        prefixes = []
        for name, stride, _ in _output_strides(self.net.backbone):
            prefixes.append(f"net.backbone.{name}.")
            if stride >= 8:
                break
        return tuple(prefixes)


def _output_strides(layers: nn.Module) -> list[tuple[str, int, int]]:
    """(name, output stride, channels) after each child of ``layers``, run in order on a 64x64 probe in eval mode
    (so the BatchNorm statistics stay untouched)."""
    probe, found, was_training = torch.zeros(1, 3, 64, 64), [], layers.training
    layers.eval()
    with torch.no_grad():
        for name, layer in layers.named_children():
            probe = layer(probe)
            found.append((name, 64 // probe.shape[2], probe.shape[1]))
    layers.train(was_training)
    return found


class _LowAndHigh(nn.Sequential):
    """A backbone's blocks in order, returning what LR-ASPP reads: block ``low``'s output and the last block's.
    The blocks keep torchvision's names (``0``, ``1``, ...) as in its own LR-ASPP, so weights and freezing address
    them alike."""

    def __init__(self, blocks: nn.Sequential, low: int) -> None:
        super().__init__(*blocks)
        self.low = low

    def forward(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        high, (low,) = _features_and_taps(self, image, (self.low,))
        return {"low": low, "high": high}


def _lraspp_small(num_classes: int) -> nn.Module:
    """LR-ASPP on MobileNetV3-Small, built like torchvision's on the large one: the last stage dilated (output
    stride 16, not 32) for the high branch, a block at stride 8 for the low branch. The low branch reads the last
    block at stride 8 (block 3), where torchvision's rule would take the stage's first (block 2): both give 24
    channels, and the shipped segmenter was trained with block 3."""
    from torchvision.models import mobilenet_v3_small
    from torchvision.models.segmentation import LRASPP

    blocks = mobilenet_v3_small(weights=None, dilated=True).features
    strides = _output_strides(blocks)
    at_8 = [(int(name), channels) for name, stride, channels in strides if stride == 8]
    if not at_8:
        raise ThetaSimError("MobileNetV3-Small has no block at output stride 8 (torchvision changed it?)")
    low, low_channels = at_8[-1]
    return LRASPP(_LowAndHigh(blocks, low), low_channels, strides[-1][2], num_classes)


def load_pretrained(model: nn.Module, path: Path, freeze_prefixes: tuple[str, ...] = ()) -> list[str]:
    """Load a local state-dict file into ``model`` where names and shapes match (the rest keep their init), then
    freeze the loaded parameters whose names start with one of ``freeze_prefixes`` (one that kept its init is left
    to learn). Returns the names loaded.

    torchvision's files are keyed by the bare model (``features.0.0.weight``); ours wrap it in ``net.``, so both
    spellings are accepted, and a classification network's names for a segmenter's backbone
    (``net.backbone.0.0.weight``). A first convolution of another channel count (3 for ImageNet) is skipped, not
    forced.
    """
    import pickle

    try:
        state = torch.load(Path(path), map_location="cpu", weights_only=True)  # tensors only: never run a pickle
    except (OSError, RuntimeError, ValueError, pickle.UnpicklingError) as error:
        raise ThetaSimError(f"cannot read pretrained weights {path}: {error}") from None
    if not isinstance(state, dict):
        raise ThetaSimError(f"{path} is not a state dict of tensors")
    own = model.state_dict()
    loaded = {}
    for name, tensor in state.items():
        # a classification backbone's weights (ImageNet's MobileNetV3 ``features.*``, ResNet-50's ``layer1.*``)
        # also fit a segmenter's backbone
        for candidate in (name, f"net.{name}", f"net.backbone.{name.removeprefix('features.')}"):
            if candidate in own and own[candidate].shape == tensor.shape:
                loaded[candidate] = tensor
    if not loaded:
        raise ThetaSimError(f"{path}: no tensor matches this model's names and shapes (is it the right model?)")
    model.load_state_dict(loaded, strict=False)
    for name, parameter in model.named_parameters():
        # only what the file set: a layer that kept its random init (the 9-channel first convolution, a view's
        # own stem) must still learn
        if name in loaded and any(name.startswith(prefix) for prefix in freeze_prefixes):
            parameter.requires_grad_(False)
    return sorted(loaded)
