"""The px4_msgs message definitions a simulated PX4 flight is written with (ROS 2 ``.msg`` text).

PX4's ROS 2 bridge (uXRCE-DDS) publishes uORB topics as px4_msgs types under
``/fmu/out/<topic>``; ``ros2 bag record`` embeds these definitions in the bag,
so ingest decodes them like any custom type. The texts below are the PX4 v1.14
``msg/*.msg`` files with their comments shortened (fields, types and order as
PX4 has them; ``timestamp`` is µs since boot). Frames: positions and velocities
in the local NED frame, ``q`` (w, x, y, z) the rotation from the FRD body frame
to NED; ``roll_body``/``pitch_body`` the Euler angles of the setpoint in NED.
"""

from __future__ import annotations

VEHICLE_LOCAL_POSITION = """\
uint64 timestamp          # time since system start (microseconds)
uint64 timestamp_sample   # the timestamp of the raw data (microseconds)
bool xy_valid
bool z_valid
bool v_xy_valid
bool v_z_valid
float32 x                 # North position in the NED earth-fixed frame [m]
float32 y                 # East position [m]
float32 z                 # Down position (negative altitude) [m]
float32[2] delta_xy
uint8 xy_reset_counter
float32 delta_z
uint8 z_reset_counter
float32 vx                # North velocity [m/s]
float32 vy                # East velocity [m/s]
float32 vz                # Down velocity [m/s]
float32 z_deriv
float32[2] delta_vxy
uint8 vxy_reset_counter
float32 delta_vz
uint8 vz_reset_counter
float32 ax
float32 ay
float32 az
float32 heading           # Euler yaw angle relative to NED [rad]
float32 delta_heading
uint8 heading_reset_counter
bool heading_good_for_control
bool xy_global
bool z_global
uint64 ref_timestamp
float64 ref_lat
float64 ref_lon
float32 ref_alt
float32 dist_bottom
bool dist_bottom_valid
uint8 dist_bottom_sensor_bitfield
uint8 DIST_BOTTOM_SENSOR_NONE = 0
uint8 DIST_BOTTOM_SENSOR_RANGE = 1
uint8 DIST_BOTTOM_SENSOR_FLOW = 2
float32 eph
float32 epv
float32 evh
float32 evv
bool dead_reckoning
float32 vxy_max
float32 vz_max
float32 hagl_min
float32 hagl_max
"""

VEHICLE_ATTITUDE = """\
uint64 timestamp          # time since system start (microseconds)
uint64 timestamp_sample   # the timestamp of the raw data (microseconds)
float32[4] q              # quaternion (w, x, y, z): rotation from the FRD body frame to the NED earth frame
float32[4] delta_q_reset
uint8 quat_reset_counter
"""

VEHICLE_ATTITUDE_SETPOINT = """\
uint64 timestamp          # time since system start (microseconds)
float32 roll_body         # body angle in NED frame [rad]
float32 pitch_body        # body angle in NED frame [rad]
float32 yaw_body          # body angle in NED frame [rad]
float32 yaw_sp_move_rate
float32[4] q_d            # desired quaternion (w, x, y, z)
float32[3] thrust_body    # normalized thrust command in body FRD frame [-1, 1]
bool reset_integral
bool fw_control_yaw_wheel
"""

VEHICLE_ODOMETRY = """\
uint64 timestamp          # time since system start (microseconds)
uint64 timestamp_sample
uint8 POSE_FRAME_UNKNOWN = 0
uint8 POSE_FRAME_NED = 1
uint8 POSE_FRAME_FRD = 2
uint8 pose_frame
float32[3] position       # position [m] in pose_frame
float32[4] q              # quaternion (w, x, y, z): FRD body to pose_frame
uint8 VELOCITY_FRAME_UNKNOWN = 0
uint8 VELOCITY_FRAME_NED = 1
uint8 VELOCITY_FRAME_FRD = 2
uint8 VELOCITY_FRAME_BODY_FRD = 3
uint8 velocity_frame
float32[3] velocity       # velocity [m/s] in velocity_frame
float32[3] angular_velocity
float32[3] position_variance
float32[3] orientation_variance
float32[3] velocity_variance
uint8 reset_counter
int8 quality
"""

VEHICLE_LAND_DETECTED = """\
uint64 timestamp          # time since system start (microseconds)
bool freefall             # true if vehicle is currently in free-fall
bool ground_contact       # true if vehicle has ground contact but is not landed (1. stage)
bool maybe_landed         # true if the vehicle might have landed (2. stage)
bool landed               # true if vehicle is currently landed on the ground (3. stage)
bool in_ground_effect
bool in_descend
bool has_low_throttle
bool vertical_movement
bool horizontal_movement
bool rotational_movement
bool close_to_ground_or_skipped_check
bool at_rest
"""

#: uORB topic name -> (px4_msgs type, definition)
PX4_TYPES: dict[str, tuple[str, str]] = {
    "vehicle_local_position": ("px4_msgs/msg/VehicleLocalPosition", VEHICLE_LOCAL_POSITION),
    "vehicle_attitude": ("px4_msgs/msg/VehicleAttitude", VEHICLE_ATTITUDE),
    "vehicle_attitude_setpoint": ("px4_msgs/msg/VehicleAttitudeSetpoint", VEHICLE_ATTITUDE_SETPOINT),
    "vehicle_odometry": ("px4_msgs/msg/VehicleOdometry", VEHICLE_ODOMETRY),
    "vehicle_land_detected": ("px4_msgs/msg/VehicleLandDetected", VEHICLE_LAND_DETECTED),
}


def px4_type(topic: str) -> tuple[str, str] | None:
    """(type, definition) of a PX4 topic named ``vehicle_attitude`` or ``/fmu/out/vehicle_attitude``
    (any namespace; a ``_v1`` suffix of newer PX4 releases is accepted), else None."""
    base = topic.rstrip("/").rsplit("/", 1)[-1]
    if base.endswith("_v1"):
        base = base[:-3]
    return PX4_TYPES.get(base)
