"""Benchmark: `softroll table1` on the default mesh (target: under 10 s). Prints the wall time."""
import time

from softroll.table1 import run_table1
from softroll.softlayer import LayerParameters


def main() -> None:
    start = time.perf_counter()
    result = run_table1()
    wall = time.perf_counter() - start
    layer = LayerParameters()
    print(f"table1 (nx = {layer.nx}, ny = {layer.ny}, 10 weights): {wall:.3f} s wall "
          f"(target < 10 s); max rel. err {result.max_rel_err*100:.2f} %, RMS {result.rms_rel_err*100:.2f} %")


if __name__ == "__main__":
    main()
