"""Independent reference for the maximum-volume inscribed ellipsoid (MVIE).

Reads a JSON list of polytopes ``[{"A": [[...], ...], "b": [...]}, ...]`` from
standard input, each the set ``{x : A x <= b}``, and solves for each

    maximise  log det C   s.t.  ||C a_i|| + a_i . d <= b_i,  C symmetric PSD

with CVXPY (Clarabel as the conic solver). Prints a JSON list
``[{"status": ..., "log_det": ..., "C": [[...]], "d": [...]}, ...]`` in the same
order. ``log_det`` is recomputed from the returned ``C`` with numpy.
"""

import json
import sys

import cvxpy as cp
import numpy as np


def mvie(a: np.ndarray, b: np.ndarray) -> dict:
    n = a.shape[1]
    c = cp.Variable((n, n), PSD=True)
    d = cp.Variable(n)
    constraints = [cp.norm(c @ a[i], 2) + a[i] @ d <= b[i] for i in range(a.shape[0])]
    problem = cp.Problem(cp.Maximize(cp.log_det(c)), constraints)
    # Clarabel at its default tolerances (gap and feasibility 1e-8): cvxpy models
    # log_det through exponential and PSD cones, and much tighter settings end as
    # "optimal_inaccurate" without a better answer.
    problem.solve(solver=cp.CLARABEL, max_iter=500)
    if c.value is None:
        return {"status": problem.status, "log_det": None, "C": None, "d": None}
    cv = 0.5 * (c.value + c.value.T)
    sign, log_det = np.linalg.slogdet(cv)
    return {
        "status": problem.status,
        "log_det": float(log_det) if sign > 0 else None,
        "C": cv.tolist(),
        "d": d.value.tolist(),
    }


def main() -> None:
    problems = json.load(sys.stdin)
    out = [mvie(np.asarray(p["A"], dtype=float), np.asarray(p["b"], dtype=float)) for p in problems]
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
