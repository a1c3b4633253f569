# Control scenarios of the paper's Section 5 (dvsa scenario NAME; dvsa paper runs the `paper` list).
# Waypoints: {time: s from the start of the trajectory, motor_deg: deg, load_deg: deg}, optionally
# motor_velocity_deg_s and load_velocity_deg_s (deg/s, default 0); consecutive waypoints are joined
# by cubics (paper 5.2). At least one waypoint, as on the reference topic: a first waypoint later
# than 0 is reached by a cubic from the measured state (docs/topics.md, "reference").
# Two sets (DESIGN.md, "Scenarios"): paper-* moves both joints on the same 0 -> 10 deg cubic, as the
# paper's text reads; deflection-* moves the load to 5 deg only, so the springs carry tens of N*m.
defaults:
  mode: lockstep
  duration: 3.5          # s of graph time recorded (the move takes 3 s, then 0.5 s of hold)

scenarios:
  paper-lqr-bits7:
    section: "5.2.1"
    description: LQR, all clutches engaged (K_eq = 7 K0) the entire time
    controller: lqr
    stiffness: {bits: 7}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 3.0, motor_deg: 10.0, load_deg: 10.0}
  paper-lqr-switching:
    section: "5.2.2"
    description: LQR, bits 2 on [0,1), 5 on [1,2), 7 on [2,3] while moving
    controller: lqr
    stiffness: {bits: 2, schedule: [[1.0, 5], [2.0, 7]]}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 3.0, motor_deg: 10.0, load_deg: 10.0}
  paper-ctc-bits7:
    section: "5.3.1"
    description: CTC, all clutches engaged (K_eq = 7 K0) the entire time
    controller: ctc
    stiffness: {bits: 7}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 3.0, motor_deg: 10.0, load_deg: 10.0}
  paper-ctc-switching:
    section: "5.3.2"
    description: CTC, bits 2 on [0,1), 5 on [1,2), 7 on [2,3] while moving
    controller: ctc
    stiffness: {bits: 2, schedule: [[1.0, 5], [2.0, 7]]}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 3.0, motor_deg: 10.0, load_deg: 10.0}
  deflection-lqr-bits7:
    section: "5.2.1"
    description: LQR, bits 7, motor to 10 deg and load to 5 deg (springs loaded)
    controller: lqr
    stiffness: {bits: 7}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 3.0, motor_deg: 10.0, load_deg: 5.0}
  deflection-lqr-switching:
    section: "5.2.2"
    description: LQR, bits 2 -> 5 -> 7 at 1 s and 2 s, motor to 10 deg and load to 5 deg
    controller: lqr
    stiffness: {bits: 2, schedule: [[1.0, 5], [2.0, 7]]}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 3.0, motor_deg: 10.0, load_deg: 5.0}
  deflection-ctc-bits7:
    section: "5.3.1"
    description: CTC, bits 7, motor to 10 deg and load to 5 deg (springs loaded)
    controller: ctc
    stiffness: {bits: 7}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 3.0, motor_deg: 10.0, load_deg: 5.0}
  deflection-ctc-switching:
    section: "5.3.2"
    description: CTC, bits 2 -> 5 -> 7 at 1 s and 2 s, motor to 10 deg and load to 5 deg
    controller: ctc
    stiffness: {bits: 2, schedule: [[1.0, 5], [2.0, 7]]}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 3.0, motor_deg: 10.0, load_deg: 5.0}
  paper-mpc-bits7:
    section: "5.2.1"
    description: MPC (OSQP, 20-step preview), all clutches engaged (K_eq = 7 K0) the entire time
    controller: mpc
    stiffness: {bits: 7}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 3.0, motor_deg: 10.0, load_deg: 10.0}
  paper-mpc-switching:
    section: "5.2.2"
    description: MPC, bits 2 on [0,1), 5 on [1,2), 7 on [2,3] while moving
    controller: mpc
    stiffness: {bits: 2, schedule: [[1.0, 5], [2.0, 7]]}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 3.0, motor_deg: 10.0, load_deg: 10.0}
  deflection-mpc-bits7:
    section: "5.2.1"
    description: MPC, bits 7, motor to 10 deg and load to 5 deg (springs loaded)
    controller: mpc
    stiffness: {bits: 7}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 3.0, motor_deg: 10.0, load_deg: 5.0}
  deflection-mpc-switching:
    section: "5.2.2"
    description: MPC, bits 2 -> 5 -> 7 at 1 s and 2 s, motor to 10 deg and load to 5 deg
    controller: mpc
    stiffness: {bits: 2, schedule: [[1.0, 5], [2.0, 7]]}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 3.0, motor_deg: 10.0, load_deg: 5.0}
  # saturation-*: the torque limit binds. Both joints 0 -> 90 deg in 65 ms: the cubic's peak
  # acceleration 6 * 90 deg / (65 ms)^2 = 2230 rad/s^2 asks CTC for 47.7 N*m on the load (> 35).
  saturation-lqr-bits7:
    description: LQR, bits 7, both joints 0 -> 90 deg in 65 ms (CTC would need 47.7 N*m; limit 35)
    controller: lqr
    duration: 1.0
    stiffness: {bits: 7}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 0.065, motor_deg: 90.0, load_deg: 90.0}
  saturation-ctc-bits7:
    description: CTC, bits 7, both joints 0 -> 90 deg in 65 ms (CTC would need 47.7 N*m; limit 35)
    controller: ctc
    duration: 1.0
    stiffness: {bits: 7}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 0.065, motor_deg: 90.0, load_deg: 90.0}
  saturation-mpc-bits7:
    description: MPC, bits 7, both joints 0 -> 90 deg in 65 ms (CTC would need 47.7 N*m; limit 35)
    controller: mpc
    duration: 1.0
    stiffness: {bits: 7}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 0.065, motor_deg: 90.0, load_deg: 90.0}
  smoke:
    description: a short lockstep LQR move for tests (0.5 s)
    controller: lqr
    duration: 0.6
    stiffness: {bits: 7}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 0.5, motor_deg: 2.0, load_deg: 2.0}

paper: [paper-lqr-bits7, paper-lqr-switching, paper-ctc-bits7, paper-ctc-switching, paper-mpc-bits7, paper-mpc-switching,
        deflection-lqr-bits7, deflection-lqr-switching, deflection-ctc-bits7, deflection-ctc-switching,
        deflection-mpc-bits7, deflection-mpc-switching, saturation-lqr-bits7, saturation-ctc-bits7, saturation-mpc-bits7]
