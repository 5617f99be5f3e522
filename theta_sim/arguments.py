"""Parsers of command-line values that several commands and scripts/ share: image sizes, counts. A bad value is
one clear line (CommandError, or argparse's own message), never a traceback."""

from __future__ import annotations

import argparse

from theta_sim.errors import CommandError


def parse_size(text: str) -> tuple[int, int]:
    """(width, height) of a WxH image size such as 640x480."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise CommandError(f"--size must look like 640x480, got {text!r}") from None
    if not (16 <= width <= 1920 and 16 <= height <= 1080):
        raise CommandError(f"--size {text}: width and height must lie in 16..1920 and 16..1080")
    return width, height


def at_least_one(text: str) -> int:
    """argparse type: a whole number >= 1 (a count of samples)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not at least 1")
    return value
