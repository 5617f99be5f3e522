"""Parsers of command-line values shared by theta-sim's commands and scripts/: image sizes, shards, counts. A bad
value is one clear line (CommandError, or argparse's own message), never a traceback."""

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


def parse_shard(text: str) -> tuple[int, int]:
    """(part, parts) of an I/N shard such as 0/4."""
    try:
        part, parts = (int(v) for v in text.split("/"))
    except ValueError:
        raise CommandError(f"--shard must look like I/N (e.g. 0/4), got {text!r}") from None
    if not (parts >= 1 and 0 <= part < parts):
        raise CommandError(f"--shard {text}: need 0 <= I < N")
    return part, parts


def at_least_one(text: str) -> int:
    """argparse type: a whole number >= 1 (a count of samples)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not at least 1")
    return value
