"""Physics speed of the twin's scene: steps per second and real-time factor, bare MuJoCo against the SimHand path.

Baseline: a bare ``mujoco.mj_step`` loop on scene.xml with the servos holding a fist. Measured against it:
SimHand driven through the actuator interface, a new gesture command every 20 ms (50 Hz, THETA's camera rate is
30 fps) and stepped in between, so the interface's validation and servo mapping show up in the ratio.
Run: ``.venv/bin/python benchmarks/physics_speed.py [--repeats N] [--seconds S]``; writes docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import mujoco  # noqa: E402
from report import BENCHMARKS_MD, machine_line, median_rate, write_section  # noqa: E402

from theta_sim.actuation.sim import SimHand  # noqa: E402
from theta_sim.gestures import load_gestures  # noqa: E402

COMMAND_PERIOD_S = 0.02


def bare_steps(model, data, steps: int):
    def work() -> int:
        mujoco.mj_step(model, data, nstep=steps)
        return steps
    return work


def interface_steps(hand: SimHand, commands: list, steps: int):
    per_command = int(round(COMMAND_PERIOD_S / hand.model.opt.timestep))

    def work() -> int:
        done = 0
        for i in range(steps // per_command):
            hand.send(commands[i % len(commands)])
            hand.step(COMMAND_PERIOD_S)
            done += per_command
        return done
    return work


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=7, help="runs per measurement; the median is reported")
    parser.add_argument("--seconds", type=float, default=4.0, help="simulated seconds per run")
    parser.add_argument("--out", type=Path, default=BENCHMARKS_MD, help="markdown file to update (default %(default)s)")
    args = parser.parse_args()

    commands = [g.angles for g in load_gestures()]
    with SimHand() as hand:
        hand.send([90.0] * 15)
        steps = int(args.seconds / hand.model.opt.timestep)
        timestep = hand.model.opt.timestep
        bare, _ = median_rate(bare_steps(hand.model, hand.data, steps), args.repeats)
        # What the hand's contacts between its own parts cost: the same loop with contact detection off.
        hand.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        no_contacts, _ = median_rate(bare_steps(hand.model, hand.data, steps), args.repeats)
        hand.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        hand.reset()
        via_interface, _ = median_rate(interface_steps(hand, commands, steps), args.repeats)
        sizes = f"{hand.model.nbody - 1} bodies, {hand.model.njnt} joints, {hand.model.ntendon} tendons, {hand.model.nu} actuators"

    rows = [("bare `mj_step` (baseline)", bare), ("bare `mj_step`, contact detection off", no_contacts),
            ("SimHand, new command every 20 ms", via_interface)]
    table = "\n".join(f"| {name} | {rate:,.0f} | {rate * timestep:,.0f}x | {rate / bare:.2f} |" for name, rate in rows)
    body = (f"## Physics: steps per second of `assets/dexhand/scene.xml`\n\n"
            f"{machine_line(('mujoco', 'numpy'))}\n\n"
            f"Scene: {sizes}; timestep {timestep * 1000:g} ms, implicitfast. Median of {args.repeats} runs of "
            f"{args.seconds:g} simulated s each, one thread. The servos hold a fist; the fingers, thumb and palm "
            f"collide with each other, and the second row shows what detecting those contacts costs.\n\n"
            "| loop | steps/s | real-time factor | ratio to baseline |\n|---|---:|---:|---:|\n" + table + "\n")
    path = write_section("physics", body, args.out)
    print(body)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
