"""Case 2 with the library API: the three FMUs co-simulated by the master, checked against the monolithic
reference of the same physics.

Run: ``python examples/case2_cosim.py`` (builds the FMUs into softroll's user cache folder first if they are stale).
"""
from softroll import RollConfig, compare, run_cosim, run_reference


def main(stop_time: float = 0.5) -> dict:
    config = RollConfig(stop_time=stop_time)           # Case 2, shortened: the disc accelerates
    cosim = run_cosim(config, "gauss-seidel")           # the FMUs, Gauss-Seidel at the default 1.25 ms
    reference = run_reference(config)                   # layer, disc and controller in one BDF2 scheme
    errors = compare(cosim, reference)
    print(f"{stop_time:g} s of Case 2: {cosim.cosim.macro_steps} macro steps in {cosim.wall_s:.2f} s wall")
    print(f"final x: co-simulation {cosim.series['x'][-1]:.6f} m, reference {reference.series['x'][-1]:.6f} m")
    for name, value in errors.items():
        print(f"  {name:18s} " + ("at rest" if value is None else f"{value * 100:8.4f} %"))
    return errors


if __name__ == "__main__":
    main()
