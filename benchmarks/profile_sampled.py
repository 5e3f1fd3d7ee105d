"""Where the sampled kernel's time goes: ``perf`` samples by compiled function and by libm
routine, on the realistic workload of ``benchmarks/bench.py``.

numba's machine code has no symbols that ``perf`` can read, so the child process writes
``/tmp/perf-<pid>.map`` (the format of ``perf``'s JIT maps: start, size, name) from the
LLVM modules of every kernel it compiled, each function's address from its library. It
compiles in a fresh ``NUMBA_CACHE_DIR`` (a kernel loaded from the cache has no module to
read names from); functions numba inlined are counted in their caller. Only the samples
of the timed passes count (their ``CLOCK_MONOTONIC`` window, which ``perf record -k
CLOCK_MONOTONIC`` shares).

Usage: ``python benchmarks/profile_sampled.py [--previous] [--passes N]``; ``--previous``
profiles the previous engine (``bench.PREVIOUS_ENGINE``, extracted by ``git archive``).
Needs ``perf`` (Debian's ``linux-perf``); software clock sampling works on a VM without
hardware counters.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import bench  # this script's folder: python benchmarks/profile_sampled.py

ROOT = Path(__file__).resolve().parent.parent

#: The child (after bench.CASES_FROM_SPEC): one untimed pass over the cases, ``passes``
#: timed ones (argv[2]), then the perf map.
CHILD = """
import gc, os, time
from numba.core.registry import CPUDispatcher

def one_pass():
    for lo in range(0, len(CASES), 64):
        chunk = CASES[lo:lo + 64]
        engines.summarize_chunk(engines.simulate_chunk(chunk, "numba"), chunk, "numba")

one_pass()
passes = int(sys.argv[2])
start, c0 = time.clock_gettime(time.CLOCK_MONOTONIC), time.process_time()
for _ in range(passes):
    one_pass()
cpu, end = time.process_time() - c0, time.clock_gettime(time.CLOCK_MONOTONIC)
entries = set()
for obj in gc.get_objects():
    if isinstance(obj, CPUDispatcher):
        for cres in obj.overloads.values():
            module = getattr(cres.library, "_final_module", None)
            for fn in (module.functions if module is not None else ()):
                if not fn.is_declaration:
                    address = cres.library.get_pointer_to_function(fn.name)
                    if address:
                        entries.add((address, fn.name))
entries = sorted(entries)
with open(f"/tmp/perf-{os.getpid()}.map", "w") as out:
    for k, (address, name) in enumerate(entries):
        size = entries[k + 1][0] - address if k + 1 < len(entries) else 1 << 16
        out.write(f"{address:x} {min(size, 1 << 20):x} {name}\\n")
print(json.dumps({"start": start, "end": end, "ms_per_case": 1e3 * cpu / passes / len(CASES)}))
"""


def short_name(symbol: str) -> str:
    """``bikepark.sim.engines.numba.exact.spectral_piece`` from numba's mangled name
    (Itanium nested names: a length before each part)."""
    if not symbol.startswith("_ZN"):
        return symbol
    parts, k = [], 3
    while k < len(symbol) and symbol[k].isdigit():
        j = k
        while symbol[j].isdigit():
            j += 1
        n = int(symbol[k:j])
        parts.append(symbol[j:j + n])
        k = j + n
    return ".".join(p for p in parts if p != "cpython") or symbol


def profile(tree: Path, passes: int) -> tuple[dict, list[tuple[float, str]]]:
    """The child's timing and the shares of the window's samples [%] by symbol."""
    with tempfile.TemporaryDirectory(prefix="bikepark-profile-") as d:
        data = Path(d) / "perf.data"
        env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_CACHE_DIR=str(Path(d) / "cache"))
        child = bench.CASES_FROM_SPEC + CHILD
        run = subprocess.run(["perf", "record", "-q", "-k", "CLOCK_MONOTONIC", "-F", "4000",
                              "-o", str(data), sys.executable, "-c", child,
                              json.dumps(bench.realistic_spec()), str(passes)],
                             env=env, cwd=tree, capture_output=True, text=True, check=True)
        timing = json.loads(run.stdout.strip().splitlines()[-1])
        window = f"{timing['start']:.6f},{timing['end']:.6f}"
        report = subprocess.run(["perf", "report", "-i", str(data), "--no-children",
                                 "--sort", "sym", "-F", "overhead,sym", "--time", window],
                                capture_output=True, text=True, check=True).stdout
    shares = []
    for row in report.splitlines():
        m = re.match(r"\s*([\d.]+)%\s+\[.\]\s+(\S+)", row)
        if m:
            shares.append((float(m.group(1)), short_name(m.group(2))))
    return timing, shares


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--previous", action="store_true",
                    help="profile the previous engine (bench.PREVIOUS_ENGINE)")
    ap.add_argument("--passes", type=int, default=6, help="timed passes over the workload")
    args = ap.parse_args(argv)
    if shutil.which("perf") is None:
        print("profile_sampled: perf not found (Debian: apt install linux-perf)",
              file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="bikepark-previous-") as d:
        tree = bench.extract_package(bench.PREVIOUS_ENGINE, Path(d)) if args.previous else ROOT
        timing, shares = profile(tree, args.passes)
    label = f"git {bench.PREVIOUS_ENGINE}" if args.previous else "this tree"
    print(f"{label}: {timing['ms_per_case']:.3f} ms CPU a case (the timed passes); "
          "share of their samples:")
    for share, name in sorted(shares, reverse=True):
        if share >= 0.3:
            print(f"  {share:5.1f}%  {name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
