"""The cost of ``dsmp ingest`` on large CSVs: throughput and peak memory, end to end.

Generates demonstration CSVs of 10k, 100k and 1e6 rows (columns ``demo,t,x,y,z,qw,qx,qy,qz``,
100 Hz, a smooth reach with a turn and a slow sway, :data:`ROWS_PER_DEMO` rows per
demonstration), and 1e6 rows in one demonstration (``--long``: the case whose derivative
windows once took O(samples x window) memory), in a temporary folder, runs ``dsmp ingest`` on
each as a subprocess and prints

* rows/s: rows over the wall time of the whole command (interpreter start-up included) and
  over the time beyond a 30-row ingest (the start-up, measured first);
* peak RSS of the subprocess (``os.wait4``) over the CSV's size, raw and beyond the 30-row
  ingest's peak.

Budgets (:data:`MIN_ROWS_PER_S`, :data:`MAX_MEMORY_RATIO`): at least 100,000 rows/s beyond
start-up, and peak RSS at most 20x the CSV's size beyond start-up (for the 1e6-row file also
without subtracting anything).  Exits 1 when one is missed.

    python bench/ingest_cost.py [--rows 10000 100000 1000000] [--long 1000000] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROWS = (10_000, 100_000, 1_000_000)
LONG = (1_000_000,)  # rows of the one-demonstration files
ROWS_PER_DEMO = 2_000  # 20 s at 100 Hz
RATE = 100.0  # Hz
MIN_ROWS_PER_S = 100_000.0
MAX_MEMORY_RATIO = 20.0
HEADER = "demo,t,x,y,z,qw,qx,qy,qz"


def demo_table(k: int, n: int) -> np.ndarray:
    """Demonstration ``k``: ``n`` samples at 100 Hz of a reach towards (0.4, 0, 0.2) m with a
    sideways bend and a 5 cm sway of period 10 s (a long one keeps moving), turning 0.8 rad
    about a tilted axis; columns ``t,x,y,z,qw,qx,qy,qz``."""
    t = np.arange(n) / RATE
    s = t / t[-1]
    ease = 10 * s**3 - 15 * s**4 + 6 * s**5
    target = np.array([0.4, 0.0, 0.2])
    start = target + np.array([0.15, 0.1 * np.sin(k), 0.1 + 0.02 * np.cos(3 * k)])
    pos = target + (1 - ease)[:, None] * (start - target)
    pos[:, 1] += 0.05 * np.sin(np.pi * ease)
    pos[:, 2] += 0.05 * np.sin(2 * np.pi * t / 10.0)
    axis = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
    angle = 0.8 * (1 - ease) + 0.3
    quat = np.column_stack([np.cos(angle / 2), np.sin(angle / 2)[:, None] * axis])
    return np.column_stack([t, pos, quat])


def write_csv(path: Path, rows: int, rows_per_demo: int = ROWS_PER_DEMO) -> None:
    """A CSV of ``rows`` samples, demonstrations of ``rows_per_demo`` rows (``demo`` column)."""
    with open(path, "w", encoding="utf-8") as f:
        f.write(HEADER + "\n")
        done, k = 0, 0
        while done < rows:
            n = min(rows_per_demo, rows - done)
            n = max(n, 50)
            table = demo_table(k, n)
            lines = np.char.mod("%.6f", table)
            f.write("\n".join(f"{k + 1}," + ",".join(r) for r in lines) + "\n")
            done += n
            k += 1


def run_ingest(csv: Path, out: Path) -> tuple[float, int, str]:
    """Wall time (s), peak RSS (bytes) and stderr of ``dsmp ingest CSV -o OUT``."""
    log = out.with_suffix(".log")
    argv = [sys.executable, "-m", "dsmp", "ingest", str(csv), "-o", str(out), "--force"]
    with open(log, "wb") as err:
        start = time.perf_counter()
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    text = log.read_text(encoding="utf-8", errors="replace")
    if proc.returncode != 0:
        raise SystemExit(f"error: dsmp ingest {csv.name} failed ({proc.returncode}): {text}")
    return wall, usage.ru_maxrss * 1024, text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", type=int, nargs="*", default=list(ROWS),
                        help="Rows of files holding demonstrations of 2000 rows.")
    parser.add_argument("--long", type=int, nargs="*", default=list(LONG),
                        help="Rows of files holding one demonstration each.")
    parser.add_argument("--keep", type=Path, default=None,
                        help="Write the CSVs here (kept) instead of a temporary folder.")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        small = folder / "rows_30.csv"
        write_csv(small, 30, 30)
        base_wall, base_rss, _ = run_ingest(small, folder / "rows_30.h5")
        print(f"start-up (30-row ingest): {base_wall:.2f} s, peak RSS {base_rss / 2**20:.0f} MiB")
        print(f"{'rows':>9} {'demos':>5} {'CSV MiB':>8} {'wall s':>7} {'rows/s':>9} "
              f"{'rows/s*':>9} {'RSS MiB':>8} {'RSS/CSV':>8} {'RSS*/CSV':>8}")
        missed = []
        cases = [(r, ROWS_PER_DEMO) for r in args.rows] + [(r, r) for r in args.long]
        for rows, per_demo in cases:
            csv = folder / f"rows_{rows}_{per_demo}.csv"
            write_csv(csv, rows, per_demo)
            demos = -(-rows // per_demo)
            size = csv.stat().st_size
            wall, rss, _ = run_ingest(csv, csv.with_suffix(".h5"))
            rate = rows / wall
            net_rate = rows / max(wall - base_wall, 1e-3)
            ratio = rss / size
            net_ratio = max(rss - base_rss, 0) / size
            print(f"{rows:>9} {demos:>5} {size / 2**20:>8.1f} {wall:>7.2f} {rate:>9.0f} "
                  f"{net_rate:>9.0f} {rss / 2**20:>8.0f} {ratio:>8.1f} {net_ratio:>8.1f}")
            label = f"{rows} rows in {demos} demos"
            if net_rate < MIN_ROWS_PER_S:
                missed.append(f"{label}: {net_rate:.0f} rows/s beyond start-up "
                              f"< {MIN_ROWS_PER_S:.0f}")
            if net_ratio > MAX_MEMORY_RATIO or (rows >= 1_000_000 and ratio > MAX_MEMORY_RATIO):
                missed.append(f"{label}: peak RSS {ratio:.1f}x ({net_ratio:.1f}x beyond "
                              f"start-up) the CSV size > {MAX_MEMORY_RATIO:g}x")
        print("(* beyond the 30-row ingest: start-up time and memory subtracted)")
    for line in missed:
        print(f"budget missed: {line}", file=sys.stderr)
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
