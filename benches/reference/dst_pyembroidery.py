"""pyembroidery 1.5.1 on the pattern `cargo bench --bench export` writes
(target/bench-1m.dst): the time to read it and to write the same pattern
back as DST, best of RUNS (default 3), interpreter start excluded.

    target/oracle-venv/bin/python benches/reference/dst_pyembroidery.py target/bench-1m.dst [RUNS]
"""
import os
import sys
import tempfile
import time

import pyembroidery


def main():
    path = sys.argv[1]
    runs = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    read_best = write_best = float("inf")
    pattern = None
    for _ in range(runs):
        t0 = time.perf_counter()
        pattern = pyembroidery.read_dst(path)
        read_best = min(read_best, time.perf_counter() - t0)
    stitches = sum(1 for s in pattern.stitches if s[2] == pyembroidery.STITCH)
    out = os.path.join(tempfile.mkdtemp(), "out.dst")
    for _ in range(runs):
        t0 = time.perf_counter()
        pyembroidery.write_dst(pattern, out)
        write_best = min(write_best, time.perf_counter() - t0)
    print(f"stitches {stitches}")
    print(f"pyembroidery_read_s {read_best:.3f}")
    print(f"pyembroidery_write_s {write_best:.3f}")


if __name__ == "__main__":
    main()
