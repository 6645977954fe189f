# Your robot, end to end: a UR5 (example-robot-data's URDF, as it ships) in a campaign.
# drake-fdi campaign ur5_campaign.yaml --out ur5 (see docs/your_robot.md)
runs: 200
nominal_share: 0.5
faults: {efficiency: [0.1, 0.1]}   # a 10 % loss of efficiency on one joint
actuators: []                      # any of the six
onset: [3.0, 8.0]
deadline: 1.0
seed: 16
commissioning:
  prior_mass_error: 0.05           # the URDF's inertias taken 5 % off,
  prior_friction_error: 0.2        # the friction 20 % off: what identification corrects
  identification:                  # a nominal run of the robot's own motion (the base's)
    seed: 101
  calibration: {seed: 300}         # 3 more (seeds 300-302) set the thresholds (1 % false alarms)
base:
  duration: 10.0
  robot:
    model: ur5_robot.urdf          # relative to this file
    q0: {shoulder_lift_joint: -1.2, elbow_joint: 1.4, wrist_1_joint: -1.6, wrist_2_joint: -1.5}
  trajectory: !Waypoints           # joint positions (rad), a smooth spline through them
    times: [0.0, 2.5, 5.0, 7.5, 10.0]
    positions:
      - [0.0, -1.2, 1.4, -1.6, -1.5, 0.0]
      - [0.6, -0.8, 1.0, -1.2, -1.0, 0.8]
      - [-0.4, -1.5, 1.8, -1.9, -1.9, -0.6]
      - [0.5, -0.9, 1.1, -1.3, -1.2, 0.5]
      - [0.0, -1.2, 1.4, -1.6, -1.5, 0.0]
  controller: !InverseDynamicsGains {kp: [400.0], kd: [40.0]}
  friction: {coulomb: [1.0], viscous: [0.5]}
  sensing:                         # 1 kHz, 2^18-tick encoders, 0.1 N m torque noise
    rate: 1000.0
    ticks_per_revolution: 262144
    position_noise: 1.0e-05
    torque_noise: 0.1
    controller_cutoff: 100.0
    monitor_cutoff: 10.0
  monitor:
    isolator: {horizon: 2.0}
    observe: true                  # the momentum observer beside the energy residual
