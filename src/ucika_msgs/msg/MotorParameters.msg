# The tail's brushed DC gearmotor, its driver and its position servo.
# Defaults: the stand-in 12 V 37 mm catalogue gearmotor (see docs/physical_model.md).
# The gear ratio is part of the Design.

# Armature resistance R [ohm].
float64 resistance_ohm 2.18
# Torque constant k_t [N m/A].
float64 torque_constant_nm_per_a 0.0110
# Back-EMF constant k_e [V s/rad].
float64 back_emf_constant_v_s_per_rad 0.0110
# No-load current i0 [A] (friction torque k_t i0 tanh(omega_m / friction_speed_rad_s)).
float64 no_load_current_a 0.2
# Rotor speed scale of the friction torque [rad/s].
float64 friction_speed_rad_s 5.0
# Rotor inertia J_m [kg m^2].
float64 rotor_inertia_kg_m2 0.000004
# Gearbox efficiency [-]; 0 = the catalogue's value for the gear ratio.
float64 gearbox_efficiency 0.0
# Supply voltage V_s [V].
float64 supply_voltage_v 12.0
# Driver current limit [A].
float64 peak_current_a 2.75
# Continuous current rating [A].
float64 continuous_current_a 1.4
# Share of negative electrical power returned to the supply [-].
float64 regeneration_efficiency 0.0
# Electronics hotel load [W].
float64 hotel_power_w 0.0
# Servo natural frequency as a multiple of the tail frequency [-].
float64 servo_bandwidth_ratio 5.0
# Lowest servo natural frequency [Hz].
float64 servo_min_bandwidth_hz 5.0
# Servo damping ratio [-].
float64 servo_damping_ratio 0.8
