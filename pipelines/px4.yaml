# tbmpc pipeline config: a PX4 multirotor (ULog, or px4_msgs in a ROS 2 bag), tau = 0.05 s.
# U is the attitude set-point's tilt in radians (vehicle_attitude_setpoint roll_body / pitch_body).
# `tbmpc inspect LOG --write-config my.yaml` starts from this file and replaces log:, constraints:
# and the alpha/beta grid with what the log shows.
# Unknown keys are rejected; every key below is documented in README.md.

name: px4                 # name of the pipeline (used for build folders and reports)
tau: 0.05                 # sampling period of the model and controller [s]

log:
  frame: ned              # PX4: NED world, FRD body, converted to ENU / FLU on ingest
  position: {topic: vehicle_local_position, x: x, y: y, z: z}
  velocity: {topic: vehicle_local_position, x: vx, y: vy, z: vz}   # PX4's estimate; omit to differentiate x, y
  attitude: {topic: vehicle_attitude, q: q}
  command:                # forward needs a nose-down (negative FRD) pitch, left a left-down roll
    topic: vehicle_attitude_setpoint
    x: -pitch_body
    y: -roll_body
    scale: 1.0            # U = the tilt set-point [rad]
  # control_yaw: 0.0      # [rad] the control frame: the ENU world axes turned by this; states, inputs,
  #                       # waypoints and constraints are all in it
  # airborne: {min_height: 0.15, margin: 1.0, max_climb: 0.3}   # ground and takeoff/landing flags

axes: [x, y]              # horizontal axes to identify and control (identical, decoupled)

controller:
  # the paper's closed loop with U in radians: its K times 0.52 rad per unit command, its R over
  # 0.52^2; A + B K must be Schur for the model identified (tbmpc sets checks it)
  K: [-0.26, -0.21, -0.52]
  N: 30                   # prediction horizon [steps]
  Q: [0.8, 1.2, 1.0]      # diagonal state weight
  R: 18.5                 # input weight [1/rad^2]

constraints:              # X and U, in the control frame (tbmpc inspect writes them from the log)
  position: [-5.0, 5.0]   # flight zone [m]
  velocity: 2.0           # |v| bound [m/s]
  angle: 0.35             # |tilt| bound [rad]
  input: 0.35             # |U| bound [rad]: the tilt set-point

identification:
  alpha: 0.99             # upper bound on a_v in (12)
  beta: 0.9               # upper bound on a_phi in (12)
  sweep:                  # grid for tbmpc sweep-alpha-beta: [lo, hi, count]
    alpha: [0.9, 0.99, 10]
    beta: [0.81, 0.99, 10]
  # W = conv of the residuals, inflated by the smallest scaled box (theta * residual std per state)
  # whose leave-one-log-out coverage reaches this fraction (tbmpc hull --coverage): the hull of a
  # finite sample misses rarer realisations (gusts, estimator jumps of vehicle_local_position).
  coverage: 0.999

sets:
  epsilon: 1.0e-4         # mRPI outer approximation accuracy (inf-norm, scaled states)

simulate:                 # the flight simulator of `tbmpc simulate` and of tbmpc run's validation flight
  euler_angle_max: 1.0    # tilt reference per unit U [rad]: 1, so U is the tilt set-point in radians
  tilt_bandwidth: 6.0     # PX4's attitude loop [1/s]
  delay: [0.0, 0.01]      # the set-point is the onboard attitude controller's input: no radio link
  hover_start: 0.0        # no hover phase before the first waypoint
  hover_interval: 0.0
