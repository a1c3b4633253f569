# Internal state of the emulated actuator at one plant step.
std_msgs/Header header
uint8 bits
# bits*K0 [N*m/rad]
float64 k_eq
# theta_m - theta_L [rad]
float64 deflection
# Spring torque N*sum(2^n*K0*dz(delta - phi_n)) [N*m]
float64 spring_torque
# Rest deflection phi_n of each spring, recorded when it engaged (paper eq. 3) [rad]
float64[3] engage_deflection
bool motor_clamped
bool load_clamped
# True while the command watchdog holds the torques at zero.
bool watchdog_tripped
# Plant step index since start (or the last reset of the step counter).
uint64 step
# Realtime mode: steps run late so far, steps skipped past the catch-up limit.
uint64 late_steps
uint64 skipped_steps
# Inputs refused so far: torque_command (NaN, inf, wrong length, unknown joint names) and
# clutch_state (bits outside 0..7, schedule stamps and bits that do not pair up or are unsorted).
uint64 rejected_commands
