# tbmpc pipeline config: the AR.Drone 2.0 setup of the paper
# (Parrot AR.Drone 2.0 in an OptiTrack room, ROS, tau = 0.05 s).
# Unknown keys are rejected; every key below is documented in README.md.

name: ardrone2            # name of the pipeline (used for build folders and reports)
tau: 0.05                 # sampling period of the model and controller [s]

log:
  pose:                   # motion-capture pose (PoseStamped, TransformStamped or Odometry)
    topic: /vrpn_client_node/ardrone/pose
    up_axis: z            # which mocap axis points up (vrpn passes raw coordinates through)
  command:                # commands sent to the drone; dotted field paths, '-' prefix negates
    topic: /cmd_vel
    x: linear.x           # +linear.x: pitch reference (forward)
    y: linear.y           # +linear.y: roll reference (left)
    scale: 1.0            # multiply commands by this to get U in [-1, 1]
  # more log keys (defaults shown; see tbmpc_cli/config.py LogConfig, PoseTopic):
  # velocity: {topic: /vrpn_client_node/ardrone/twist}  # world-frame TwistStamped instead of differentiating
  # time: header          # header stamps where a message has one, else log time; or: log
  # gap: 0.25             # [s] a longer gap in any stream starts a new segment
  # smoothing: 0.06       # [s] half-width h of the centred local quadratic (Savitzky-Golay) fit
  # exclude_auto_hover: true   # all-zero Twist = AR.Drone auto-hover: flagged, not identified from
  # pose: {signs: [1, 1, 1], max_speed: 5.0, frozen_samples: 12}  # axis signs, glitch speed [m/s], frozen run

axes: [x, y]              # horizontal axes to identify and control (identical, decoupled)

controller:
  K: [-0.5, -0.4, -1.0]   # state feedback of law (6); A + B K must be Schur
  N: 30                   # prediction horizon of QP (10) [steps]
  Q: [0.8, 1.2, 1.0]      # diagonal state weight of (10)
  R: 5.0                  # input weight of (10)

constraints:              # X and U of (3)
  position: [-0.6, 1.8]   # flight zone [m]
  velocity: 1.0           # |v| bound [m/s]
  angle: 0.3              # |tilt| bound [rad]
  input: 0.56             # |U| bound (fraction of euler_angle_max)

identification:
  alpha: 0.97             # upper bound on a_v in (12)
  beta: 0.97              # upper bound on a_phi in (12)
  sweep:                  # grid for tbmpc sweep-alpha-beta: [lo, hi, count]
    alpha: [0.90, 0.99, 10]
    beta: [0.90, 0.99, 10]
  # W = conv of the residuals, inflated by the smallest scaled box (theta * residual std per state)
  # whose leave-one-log-out coverage reaches this fraction (tbmpc hull --coverage): the hull of a
  # finite sample misses rarer realisations, chiefly the residual of a large input step held back
  # by the 20-80 ms WiFi delay. tbmpc hull states the coverage it reaches and the margin it chose.
  coverage: 0.999
  # explicit overrides instead (set inflate or coverage, not both):
  # inflate: [2.0e-4, 2.0e-3, 2.0e-3]   # a hand-set box margin [position, velocity, tilt]
  # trim_quantile: 0.0                   # drop this fraction of the most extreme residuals first

sets:
  epsilon: 1.0e-4         # mRPI outer approximation accuracy (inf-norm, scaled states)

# simulate: (optional) the flight simulator of `tbmpc simulate`; every key has a
# physically argued default (tbmpc_cli/core/config.py: SimulateConfig), e.g.
#   euler_angle_max: 0.52   # G: tilt per unit U [rad] (firmware maximum)
#   tilt_bandwidth: 2.0     # C: attitude loop [1/s]
#   drag_linear: 0.6        # d1 [1/s];  drag_quadratic: 0.1  # d2 [1/m]
#   gust_sigma: 0.03        # clipped Ornstein-Uhlenbeck gusts [m/s^2] (gust_max: 0.09, gust_time: 1.5)
#   delay: [0.02, 0.08]     # WiFi command delay [s]
#   mocap_rate: 120.0       # mocap_noise: 0.0001 m, mocap_angle_noise: 0.0007 rad, mocap_drop: 0.01
#   yaw: 0.0                # initial heading [rad] (tbmpc simulate --yaw)
#   real-flight traps, all off by default (README: simulate:): yaw_rate / yaw_period / yaw_turns (yaw
#   while moving), ground: {enabled, before, after, tilt} (tilted on the ground, takeoff, landing),
#   height_drift (EKF), altitude_steps (mid-flight climbs), tilt_bias (hover trim), wind, attitude_lag
#   waypoints: [[0, 0], [0.3, 0.1], ...]   # identification schedule (waypoint_hold: 5 s)
#   excitation: 0.02        # random binary excitation on U
