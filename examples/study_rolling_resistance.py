"""A parameter study with the library API: rolling resistance against speed for two loads, beside the
Kelvin-Voigt thin-layer estimate. Serial here; pass a ``dask.distributed.Client`` to run it on Dask.

Run: ``python examples/study_rolling_resistance.py`` (writes ``out/rolling_resistance/``).
"""
from pathlib import Path

from softroll.study import Study, run


def main(out: Path = Path("out/rolling_resistance"), client=None) -> object:
    study = Study("rolling_resistance", vary={"duration": (0.5, 1.0), "mass": (2.0, 5.0)},
                  fixed={"stop_time": 1.2})                     # X_T = 0.1 m: mean speeds 0.2 and 0.1 m/s
    table = run(study, client)
    for row in table.rows:
        print(f"m = {row['mass']:g} kg, X_T/T = {row['mean_speed']:.2f} m/s: rolling resistance "
              f"{row['rolling_resistance']:.3f} N (Kelvin-Voigt {row['kelvin_voigt_resistance']:.3f} N)")
    print(f"written: {table.write(out)['md']}")
    return table


if __name__ == "__main__":
    main()
