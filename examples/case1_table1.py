"""Case 1 of the paper with the library API: Table I (the disc pressed into the layer by ten weights).

Run: ``python examples/case1_table1.py``. Prints the table and returns the result for the tests.
"""
from softroll import Table1Config, run_table1
from softroll.table1 import format_table1


def main() -> object:
    result = run_table1(Table1Config())          # the paper's layer, R = 0.05 m, the fitted width b
    print(format_table1(result))
    worst = max(result.rows[1:], key=lambda row: abs(row.rel_err))
    print(f"largest difference from the paper: {worst.rel_err * 100:+.2f} % at {worst.force_N:.2f} N")
    return result


if __name__ == "__main__":
    main()
