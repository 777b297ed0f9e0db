# Physics beyond the paper an episode includes. The defaults are the paper's
# model (every option off); the "physical" preset of ucika_sim.model_options
# turns them all on (profile 0.03, cross-flow 1.2, peduncle 1.2, Helmbold,
# mid-chord, motor); its "planar" preset adds the body's yaw.

# Fin profile drag coefficient C_D0 [-]; 0 = off.
float64 fin_profile_drag_coefficient 0.0
# Fin cross-flow drag coefficient C_Dn [-]; 0 = off.
float64 fin_crossflow_drag_coefficient 0.0
# Peduncle cross-flow drag coefficient C_Dp [-]; 0 = off.
float64 peduncle_drag_coefficient 0.0
# Peduncle height facing the cross-flow h_p [m].
float64 peduncle_height_m 0.025
# true: Helmbold's low-aspect-ratio lift slope instead of 2 pi.
bool helmbold_lift_slope false
# true: fin forces at mid-chord (l2 + CC) instead of at the peduncle's end (l2).
bool fin_force_at_mid_chord false
# Factor on the body's X drag [-].
float64 body_drag_factor 1.0
# kinematic (tail angle imposed, the paper) | motor (driven by the DC gearmotor).
string tail_model "kinematic"
# true: the planar model (beyond the paper): the body yaws, with Lamb's added mass of the body and
# the tail rod's own inertia.
bool body_yaw false
# Tail bias theta0 [rad], within +/-30 deg; planar model only: theta_cmd = theta0 - A sin(2 pi f t),
# > 0 turns the body clockwise.
float64 tail_bias_rad 0.0
