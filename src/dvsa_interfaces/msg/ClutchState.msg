# The clutch configuration the plant applies (published transient-local by clutch_manager).
# Time at which this configuration takes effect on the graph clock.
builtin_interfaces/Time stamp
# Engaged springs as a 3-bit integer 0..7 (bit n engages spring n, stiffness 2^n*K0).
uint8 bits
bool[3] engaged
# Equivalent spring stiffness bits*K0 before the gear ratio [N*m/rad].
float64 k_eq
# Switches still to come, on the graph clock, strictly increasing: at schedule_stamps[i] the
# bits become schedule_bits[i]. Each message replaces the previous plan entirely.
builtin_interfaces/Time[] schedule_stamps
uint8[] schedule_bits
