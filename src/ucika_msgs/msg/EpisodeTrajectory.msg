# Sampled trajectory of one episode as parallel arrays: element i of every
# array belongs to time_s[i]. Empty arrays when no trajectory was requested.

# Sampling period of the arrays below [s].
float64 sample_period_s

# Simulation time [s].
float64[] time_s
# Body position in the world frame [m].
float64[] x_m
float64[] y_m
# Body velocity in the world frame [m/s].
float64[] vx_mps
float64[] vy_mps
# Body heading psi [rad], counter-clockwise from the world X axis: 0 unless the model is planar.
float64[] heading_rad
# Tail joint angle theta2 [rad] and its rate [rad/s].
float64[] tail_angle_rad
float64[] tail_velocity_rad_s
# Hydrodynamic force on the caudal fin in the world frame [N].
float64[] fin_force_x_n
float64[] fin_force_y_n
# Torque applied by the tail motor at the joint [N m].
float64[] joint_torque_nm
