# Progress of a running design optimisation, published once per iteration.

std_msgs/Header header

# Iterations completed so far, and planned (0: not known in advance, a search that stops
# on convergence; episodes_total is then its cap).
uint32 iteration
uint32 iterations_total
# Episodes (design evaluations) completed so far, and planned.
uint32 episodes_done
uint32 episodes_total
# Objective being maximised: eta_paper | eta_froude | speed.
string objective
# Best objective value found so far [-, or m/s for speed].
float64 best_objective
# Design that achieved best_objective.
Design best_design
