"""How far inside the model's bounds the subproblems keep their solutions, and the iterate.

Every bound the model checks is tightened by `SCASettings.relative_margin` in the subproblems,
so that a solution (accurate to Clarabel's tolerances) never lands on the wrong side of it.
Where the iterate itself is closer to a bound than that (a heuristic start flying at V_max, or a
transmission the last solve left exactly at R_min^sec with margin), the bound is relaxed to the
iterate's own value so that the iterate stays feasible, and by `ROOM` of the margin further: an
iterate exactly on a bound that nothing can move it away from (a user at P_max already) leaves
the subproblem without an interior point, on which Clarabel stalls short of optimality.
"""

ROOM = 0.1
