"""The README as a newcomer follows it: its Python snippet runs, and every shell command that needs no hardware runs
without an error, taken from the README itself (a changed README is tested as written)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
# Commands the suite cannot run, and why; every other command of the README is run.
CANNOT_RUN = {
    "/dev/ttyACM0": "needs a real hand on a serial port",
    "$SLURM_ARRAY_TASK_ID": "needs a Slurm cluster",
    "/scratch/part-": "needs a Slurm cluster",
    "make test": "is this suite",
    "~/dexhand_description": "needs the DexHand's URDF package, not ours to ship (tests/test_part_meshes.py builds one)",
    "out/dexhand-meshes/scene.xml": "needs the model the command before it writes from that package",
}


def code_blocks(language: str) -> list[str]:
    """The README's fenced blocks of ``language``, indentation of list items removed."""
    blocks = re.findall(rf"^( *)```{language}\n(.*?)^\1```", README.read_text(), re.MULTILINE | re.DOTALL)
    return [re.sub(rf"^{indent}", "", body, flags=re.MULTILINE) for indent, body in blocks]


def commands(block: str) -> list[str]:
    """A block's commands, continuation lines joined."""
    joined = re.sub(r"\\\n\s*", " ", block)
    return [line for line in joined.splitlines() if line.strip() and not line.lstrip().startswith("#")]


def runnable(block: str) -> list[str]:
    return [c for c in commands(block) if not any(pattern in c for pattern in CANNOT_RUN)]


def test_every_readme_command_is_either_run_or_named_as_needing_hardware():
    every = [c for block in code_blocks("bash") for c in commands(block)]
    skipped = [c for c in every if c not in [r for block in code_blocks("bash") for r in runnable(block)]]
    assert len(every) > 20 and all(any(p in c for p in CANNOT_RUN) for c in skipped)
    assert len(skipped) <= 7, f"most README commands should run without hardware; skipped: {skipped}"


@pytest.fixture(scope="module")
def checkout(tmp_path_factory):
    """A folder that looks like a fresh checkout (the repository's files linked in), where data/ and out/ do not
    exist yet, so the README's commands write there and not into the real checkout."""
    folder = tmp_path_factory.mktemp("newcomer")
    for entry in ROOT.iterdir():
        if entry.name not in {"data", "out", ".git", ".pytest_cache"}:
            (folder / entry.name).symlink_to(entry)
    return folder


def test_the_readmes_shell_commands_run_as_written(checkout):
    # `make demo` reinstalls the venv when it is older than pyproject.toml / constraints.txt, and from this folder
    # that would point the venv's scripts here; `make test` always brings it up to date first.
    stamp = subprocess.run("cat pyproject.toml constraints.txt | cksum", shell=True, cwd=ROOT, capture_output=True,
                           text=True, check=True).stdout.split()[0]
    assert (ROOT / ".venv" / f".installed-{stamp}").exists(), \
        "the venv is older than pyproject.toml or constraints.txt: run the suite with `make test`"
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    for number, block in enumerate(code_blocks("bash")):
        lines = runnable(block)
        if not lines:
            continue
        # One shell per block, as a user types it: background jobs live until the block ends, then are stopped.
        script = "set -e\n" + "\n".join(lines) + "\nkill $(jobs -p) 2>/dev/null || true\n"
        result = subprocess.run(["bash", "-c", script], cwd=checkout, env=env, capture_output=True, text=True,
                                timeout=900)
        assert result.returncode == 0, (f"README bash block {number + 1} failed:\n{script}\n"
                                        f"stdout: {result.stdout[-1500:]}\nstderr: {result.stderr[-3000:]}")


def test_the_readmes_python_snippet_runs_as_written(checkout):
    (snippet,) = code_blocks("python")
    result = subprocess.run([sys.executable, "-c", snippet], cwd=checkout,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
