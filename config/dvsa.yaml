# The emulated actuator and its graph: ROS 2 parameter file (ros2 run ... --ros-args --params-file).
# One schema: dvsa_sim.model.ActuatorParams (physics) and the nodes' declared parameters.
# The paper prints no numbers; these are the assumed true values (see DESIGN.md, "The model").
/**:
  ros__parameters:
    # Physical model, read by the plant (truth) and by the controllers (nominal estimates, unless
    # an identified parameter file from the identifier is loaded after this one).
    gear_ratio: 4.0          # N, planetary stages [-]
    k0: 7.16                 # smallest spring [N*m/rad]; 7*K0*N gives 35 N*m at 10 deg
    motor_inertia: 0.005     # I_m [kg*m^2]
    load_inertia: 0.02       # I_L [kg*m^2]
    motor_damping: 0.05      # B_m [N*m*s/rad]
    load_damping: 0.1        # B_L [N*m*s/rad]
    torque_limit: 35.0       # saturation of T_in and T_ext [N*m]
    backlash: 0.0            # dead-zone half-width [rad]; 0 = linear, exact ZOH stepping
    # Non-ideal effects of the plant (the truth only; controllers never read them), all off here;
    # config/profiles/realistic.yaml turns them on. With all off the plant steps by exact ZOH.
    coulomb_friction: [0.0, 0.0]  # Coulomb friction with stiction [motor, load] [N*m], >= 0
    gear_efficiency: 1.0     # eta of each planetary stage, by direction of power flow, in (0, 1]
    torque_lag: 0.0          # first-order time constant of T_in [s], >= 0
    torque_delay_steps: 0    # transport delay of both torques [whole steps], 0..10000
    encoder_counts: 0        # angle sensors quantized to 2*pi/counts (0: ideal)
    angle_noise: 0.0         # white noise on each measured angle [rad] (0: none)
    # plant (and initial_bits for clutch_manager). Kept under /** on purpose: rclpy lets a
    # node-specific section beat a command-line "-p mode:=lockstep", which would surprise users.
    mode: realtime           # realtime | lockstep
    dt: 0.001                # step [s] (1 kHz)
    initial_bits: 0          # clutches engaged at start until clutch_state says otherwise
    command_timeout: 0.05    # a command older than this [s, graph time] is replaced by zero torque
    lockstep_timeout: 1.0    # lockstep: wall seconds to wait for a command before saying so
    max_catch_up: 200        # realtime: late steps run back-to-back at most; beyond, time is skipped
    backlash_substeps: 20
    # recorder. Chunk compression of the MCAP bag, as rosbag2's MCAP storage presets of the same
    # names: none (chunks as they are), zstd_fast (zstd level -5), zstd_small (zstd level 19: the
    # smallest bags, by far the most CPU). Any MCAP reader, rosbags and `dvsa analyze` read all three;
    # sqlite3 storage takes none only. Sizes and CPU per choice: bench/bench_recording.py.
    compression: none
    flush_period: 0.5        # s between chunk closes (a SIGKILL loses at most this); a chunk compresses alone
