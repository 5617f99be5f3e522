"""The architectures a policy can be built from, by name, and the segmenter's input normalisation: here without
torch, so the CLI and live inference can name them without importing it (perception.models builds them)."""

from theta_sim.errors import ThetaSimError

SEGMENTERS = ("lraspp", "lraspp-small", "deeplabv3")  # LR-ASPP on MobileNetV3-Large / -Small; the paper's ResNet-50
FUSIONS = ("stack", "views", "stem")  # where the three views meet: the paper's 9-channel input, one network per
# view joined at the end, or a stem per view joined at the second block

# ImageNet's per-channel mean and standard deviation, what torchvision's segmentation weights expect.
SEGMENTER_MEAN = (0.485, 0.456, 0.406)
SEGMENTER_STD = (0.229, 0.224, 0.225)

# how a classifier widened from a narrower policy makes its extra channels (theta_sim.perception.widen)
NEW_CHANNELS = ("copy", "fresh")


def require(what: str, name: str, choices: tuple[str, ...]) -> None:
    """Raise a ThetaSimError naming the choices unless ``name`` is one of them (``what``: "segmenter", "fusion")."""
    if name not in choices:
        raise ThetaSimError(f"unknown {what} {name!r}; choose one of {', '.join(choices)}")
