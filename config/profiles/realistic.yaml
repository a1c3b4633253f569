# The `realistic` profile: the ideal plant of config/dvsa.yaml plus the non-ideal effects of a real
# actuator of this size (I_m 0.005, I_L 0.02 kg*m^2, 35 N*m, two planetary stages, 1 kHz drive).
# Load after config/dvsa.yaml:  --params-file config/dvsa.yaml --params-file config/profiles/realistic.yaml
# The paper gives none of these numbers: each is an ASSUMPTION, stated with its reasoning, for
# rehearsing the hardware (the parameters: dvsa_sim.model.PlantEffects; sensors: dvsa_sim.plant.Sensor).
/**:
  ros__parameters:
    # Coulomb friction [motor, load] N*m, with stiction (static = sliding level). Motor side: a
    # brushed DC motor with its first planetary stage and the clutch bearings, ~0.6 % of the
    # 35 N*m rating (catalogue no-load friction of such gearmotors is 0.5-2 % of rated torque);
    # load side: the second stage's output bearings, about half that.
    coulomb_friction: [0.2, 0.1]
    # Efficiency of each planetary stage, applied by the direction of power flow (tau*eta when
    # the spring drives a joint, tau/eta when the joint drives the spring); catalogue values for
    # one stage are 0.90-0.97. Motor to load through both stages: 0.95**2 = 0.90.
    gear_efficiency: 0.95
    # First-order lag of the motor torque [s]: a current-controlled DC drive whose torque loop
    # closes at ~160 Hz (armature L/R of a motor this size is a few ms, the loop speeds it up).
    torque_lag: 0.001
    # One step (1 ms) of transport delay on both torques: command -> PWM update at the next tick.
    torque_delay_steps: 1
    # Sensors: a 4096-count (12-bit) encoder per joint, 1.53e-3 rad per count ...
    encoder_counts: 4096
    # ... plus white noise on each sampled angle [rad] (~0.13 count rms: sampling jitter, vibration).
    angle_noise: 0.0002
    # Gear backlash [rad] stays 0 in this profile: the identification targets assume no dead zone.
    # Set e.g. 0.002 (0.1 deg at the output) to rehearse backlash; the plant handles it with the
    # other effects (gap edges become events).
    backlash: 0.0
# The controllers are designed for the drive's delay, as they would be on this hardware: the one
# step of transport delay plus the torque lag make the commands land ~1-2 steps late. The default
# lockstep LQR design (no delay, Q 1e6/1e10) then oscillates at the limit (measured, paper-lqr-bits7:
# 1.58 deg RMS on the motor, 34.6 N*m peak, 852 J); designed for 1 step with the realtime weights
# it tracks to 0.08 deg with 0.55 N*m. CTC has no delay parameter (no integrator to destabilize).
/**/lqr_controller:
  ros__parameters:
    delay_steps: 1
    Q: [1.0e5, 10.0, 1.0e5, 10.0, 1.0e9, 1.0e9]
/**/mpc_controller:
  ros__parameters:
    delay_steps: 1
