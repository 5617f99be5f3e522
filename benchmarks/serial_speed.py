"""Serial link speed: host encode time per frame, and commands per second and command-to-ACK latency through the
real firmware running in simavr at 115200 baud, against the link's own limit (bits per round trip / baud rate).

Run: ``.venv/bin/python benchmarks/serial_speed.py`` (builds the firmware with make first); writes its section of
docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import os
import select
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from report import BENCHMARKS_MD, machine_line, write_section  # noqa: E402

from theta_sim.actuation import dexhand_v1, protocols  # noqa: E402
from theta_sim.actuation.registry import create_hand  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
HOST, ELF = ROOT / "firmware/build/theta_sim_host", ROOT / "firmware/build/theta_hand.elf"
BAUD = 115200
BITS_PER_BYTE = 10  # 8N1: start bit, 8 data bits, stop bit
COMMAND_BYTES = protocols.HEADER_LEN + protocols.COMMAND_PAYLOAD_LEN + protocols.CRC_LEN
ACK_BYTES = protocols.HEADER_LEN + protocols.ACK_PAYLOAD_LEN + protocols.CRC_LEN


def encode_time_us(encode, repeats: int = 20000) -> float:
    runs = []
    for _ in range(5):
        start = time.perf_counter()
        for i in range(repeats):
            encode(i)
        runs.append((time.perf_counter() - start) / repeats * 1e6)
    return statistics.median(runs)


def start_simulated_mega() -> tuple[subprocess.Popen, str]:
    subprocess.run(["make", "-C", str(ROOT / "firmware")], check=True, capture_output=True)
    process = subprocess.Popen([str(HOST), "-w", str(ELF)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               stderr=subprocess.DEVNULL)
    out = b""
    while b"\n" not in out.partition(b"PTY ")[2]:
        if not select.select([process.stdout], [], [], 20)[0]:
            raise SystemExit(f"theta_sim_host printed no PTY line: {out!r}")
        out += os.read(process.stdout.fileno(), 4096)
    process.stdin.write(b"go\n")
    process.stdin.flush()
    return process, out.partition(b"PTY ")[2].split()[0].decode()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--commands", type=int, default=300, help="commands sent through the simulated firmware")
    parser.add_argument("--out", type=Path, default=BENCHMARKS_MD, help="markdown file to update")
    args = parser.parse_args()

    targets = [90.0] * 15
    theta_us = encode_time_us(lambda i: protocols.encode_command(i & 0xFF, targets))
    mapping = dexhand_v1.load_stock_mapping()
    stock_us = encode_time_us(lambda i: dexhand_v1.encode(targets, mapping))
    process, port = start_simulated_mega()
    try:
        with create_hand("serial", device_id="sim", port=port, ack_timeout_s=2.0) as hand:
            latencies = []
            start = time.perf_counter()
            for i in range(args.commands):
                began = time.perf_counter()
                hand.send([90.0 + (i % 90)] * 15)
                latencies.append((time.perf_counter() - began) * 1e3)
            rate = args.commands / (time.perf_counter() - start)
    finally:
        process.terminate()
        process.wait(timeout=10)
    link_limit = BAUD / BITS_PER_BYTE / (COMMAND_BYTES + ACK_BYTES)
    wire_ms = (COMMAND_BYTES + ACK_BYTES) * BITS_PER_BYTE / BAUD * 1e3
    body = (f"## Serial link: theta protocol through the firmware in simavr\n\n"
            f"{machine_line(('pyserial',))}\n\n"
            f"Encode, median of 5 x 20000 frames: theta COMMAND {theta_us:.1f} us, stock dexhand-v1 frame "
            f"{stock_us:.1f} us. Through the simulated Mega (simavr, paced to real time, UART at {BAUD} baud): "
            f"{args.commands} `SerialHand.send()` calls, each waiting for its ACK.\n\n"
            "| measure | value |\n|---|---:|\n"
            f"| commands per second | {rate:.0f} |\n"
            f"| link limit, {COMMAND_BYTES}-byte COMMAND + {ACK_BYTES}-byte ACK per round trip | {link_limit:.0f} |\n"
            f"| ratio to the link limit | {rate / link_limit:.2f} |\n"
            f"| command-to-ACK latency, median | {statistics.median(latencies):.1f} ms |\n"
            f"| command-to-ACK latency, 95th percentile | {sorted(latencies)[int(0.95 * len(latencies))]:.1f} ms |\n"
            f"| bytes on the wire alone | {wire_ms:.1f} ms |\n")
    print(body)
    print(f"wrote {write_section('serial', body, args.out)}")


if __name__ == "__main__":
    main()
