"""Cost of one gradient on SteamCondenser (issue 4): linearization + adjoint vs one simulation.

Run: ``python benchmarks/gradient.py``. Prints best-of-3 wall times in one process:
one plain simulation; a simulation with in-loop Jacobians for each adjoint mode plus the adjoint
solve; and a central finite-difference gradient over every input sample (extrapolated from 20
samples, as the full one would take thousands of simulations).
"""

from __future__ import annotations

import time

from _common import best_of, sc_problem

from fmu_falsifier.gradients import gradient
from fmu_falsifier.stl import robustness


def main() -> None:
    problem = sc_problem()
    cand = problem.nominal()
    f = problem.requirement.formula
    sim = best_of(lambda: robustness(f, problem.simulate(cand)), 3)

    def grad(linearize, mode, stride):
        tr = problem.simulate(cand, linearize=linearize, stride=stride)
        gradient(tr, robustness(f, tr), mode=mode)

    print("SteamCondenser, 35 s on a 0.01 s grid (3501 input samples), best of 3")
    print(f"{'one simulation + robustness':52s} {sim * 1e3:8.1f} ms   1.00 sim")
    for label, lin, mode, stride in (("continuous, Jacobians every 10th grid point", "grid", "continuous", 10),
                                     ("continuous, Jacobians at every grid point", "grid", "continuous", 1),
                                     ("discrete (exact), Jacobians at every RK4 stage", "stages", "discrete", 1)):
        t_all = best_of(lambda a=lin, b=mode, c=stride: grad(a, b, c), 3)
        extra = t_all - sim
        print(f"{'simulation + ' + label:52s} {t_all * 1e3:8.1f} ms   linearization+adjoint = "
              f"{extra / sim:.2f} sim")
    n = problem.inputs.shape[1]
    t0 = time.perf_counter()
    for _ in range(20):
        problem.simulate(cand)
        problem.simulate(cand)
    fd20 = time.perf_counter() - t0
    fd = fd20 / 20 * n
    print(f"{'central finite differences, all ' + str(n) + ' samples (extrapolated)':52s} {fd:8.1f} s    "
          f"= {fd / sim:.0f} sim")


if __name__ == "__main__":
    main()
