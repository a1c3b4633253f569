# One logarithmic-decrement experiment (paper section 3).
std_msgs/Header header
# "motor" (load clamped, identifies I_m, B_m) or "load" (motor clamped, identifies I_L, B_L)
string side
uint8 bits
float64 k_eq
# Estimator that produced the numbers ("log_decrement", "sine_fit" or "coulomb_fit")
string method
# Initial deflection of the released joint [rad]
float64 initial_condition
float64 damped_period
float64 damped_frequency
float64 natural_frequency
float64 damping_ratio
float64 log_decrement
uint32 cycles
# Identified inertia [kg*m^2] and damping [N*m*s/rad]
float64 inertia
float64 damping
# Relative errors against the configured truth; NaN when no truth is known
float64 inertia_error
float64 damping_error
# False when the experiment failed; message says why
bool success
string message
# coulomb_fit only (NaN for the other estimators): Coulomb friction F_c [N*m], its relative error,
# and the half-widths of the 95 % confidence intervals of I, B and F_c (same units)
float64 coulomb_friction
float64 coulomb_friction_error
float64 inertia_ci
float64 damping_ci
float64 coulomb_friction_ci
