# Result of simulating one design for one episode.

# Episode status codes.
uint8 STATUS_OK=0
# The design violates a bound or a geometric constraint; not simulated.
uint8 STATUS_INVALID_DESIGN=1
# The integration diverged (step size collapse, state out of range).
uint8 STATUS_DIVERGED=2
# A NaN or infinity appeared in the state or in a metric.
uint8 STATUS_NON_FINITE=3
# The worker evaluating the episode crashed or timed out.
uint8 STATUS_WORKER_FAILED=4
# The request itself was invalid (duration, steady window, objective, ...); not simulated.
uint8 STATUS_INVALID_REQUEST=5
# The episode ran but its metrics are physically impossible (an efficiency above 1, a non-finite
# electrical power): motor parameters no real motor has. Its metrics are NaN, as for every failure.
uint8 STATUS_UNPHYSICAL=6

# The design that was simulated.
Design design
# Simulated time [s].
float64 duration_s
# Start of the averaging window (steady swimming) [s].
float64 steady_start_s
# "window" or "periodic" (the request's episode_mode); the rest of this block is the periodic mode's.
string episode_mode
# Tail periods the periodic solve integrated (its fallback's included); 0 in the window mode.
uint32 periodic_periods
# The solve did not converge and time-marching from the launch took over.
bool periodic_fallback
# The periodic state holds to the solve's tolerances (false only where the fallback ran out of time).
bool periodic_converged

# Mean forward speed over the averaging window [m/s].
float64 mean_speed_mps
# Mean thrust FCx of the caudal fin over the whole episode [N].
float64 mean_thrust_n
# The paper's efficiency with T = 1 N m: mean FCx * mean speed / mean |dtheta2| [N m/rad].
float64 eta_paper
# Froude efficiency: mean(FCx dx1) / mean(tau dtheta2) over the averaging window [-].
float64 eta_froude
# Froude efficiency without crediting negative (regenerated) motor power [-].
float64 eta_froude_no_regen
# Mean mechanical power tau dtheta2 of the tail motor over the averaging window [W].
float64 mean_motor_power_w
# Strouhal number 2 f h / U, h = l2 sin(A) the lateral half-excursion of the fin point [-].
float64 strouhal
# Mean speed divided by the body length [body lengths/s].
float64 speed_body_lengths_per_s
# When the cycle-averaged speed first stays within 5% of its final value [s].
float64 time_to_steady_s
# Mean lateral offset of the body over the averaging window [m].
float64 y_offset_m
# Standard deviation of the lateral position over the averaging window [m].
float64 y_fluctuation_m
# The physical model's metrics (NaN where the episode's model has no motor):
# Counted electrical power: positive part, regeneration, hotel load [W].
float64 mean_electrical_power_w
# Thrust power over counted electrical power [-].
float64 eta_electrical
# Cost of transport P_el / (m g U) [-].
float64 cost_of_transport
# Cost of transport P_el / (m U) [J/(kg m)].
float64 cost_of_transport_j_per_kg_m
# Energy per metre swum P_el / U [J/m].
float64 energy_per_metre_j_per_m
# Achieved tail amplitude: sqrt(2) RMS of theta2 about its mean [rad].
float64 tail_amplitude_rad
# RMS of commanded minus achieved tail angle [rad].
float64 tracking_error_rms_rad
# Tracking error over the commanded amplitude [-].
float64 tracking_error_ratio
# Share of the window with the voltage at the supply [-].
float64 voltage_saturation_fraction
# Share of the window with the current at the driver's limit [-].
float64 current_saturation_fraction
# Largest |current| over the episode [A].
float64 peak_current_a
# RMS current over the window [A].
float64 rms_current_a
# RMS current over the continuous rating [-].
float64 rms_current_ratio
# Strouhal number at the fin's trailing edge 2 f (l2 + 2 CC) sin(A) / U [-].
float64 strouhal_trailing_edge
# (mean thrust power - mean drag power) / mean drag power over the window [-].
float64 power_balance_error
# The planar model's metrics (NaN where the model holds the heading), over the averaging window:
# The stroke's yaw: sqrt(2) RMS of the yaw rate about its mean over 2 pi f (a steady turn aside) [rad].
float64 yaw_amplitude_rad
# Mean heading [rad].
float64 mean_heading_rad
# Change of heading over the window's length [rad/s]; > 0 counter-clockwise.
float64 turn_rate_rad_s
# Mean speed along the path, turning or not [m/s].
float64 path_speed_mps
# path_speed_mps / |turn_rate_rad_s| [m]; inf for no turn.
float64 turning_radius_m
# Peak-to-peak lateral excursion of the head, 2 sqrt(2) RMS of its Y [m].
float64 head_excursion_m
# The same for the fin's trailing edge, the recoil included [m].
float64 tail_tip_excursion_m
# tail_tip_excursion_m over the body length (swimming fish: about 0.2) [-].
float64 tail_tip_excursion_body_lengths
# Value of the requested objective in its own sense (cost_of_transport: smaller is better); NaN when status != STATUS_OK.
float64 objective_value

# One of the STATUS_* constants above.
uint8 status
# Human-readable reason when status != STATUS_OK; empty otherwise.
string message
