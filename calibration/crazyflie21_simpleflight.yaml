# The Crazyflie 2.1 exactly as the SimpleFlight training simulator models it
# (thu-uav/SimpleFlight; facts in ../shared/reference/SIMPLEFLIGHT.md).
# Derived: per-motor full thrust KF = k_f * max_rotor_speed^2 = 0.1260 N,
# moment KM = k_m * max_rotor_speed^2 = 3.88e-3 N m, collective thrust range
# 0 .. 0.5038 N (thrust-to-weight 1.60), hover at 62.5 % command.
name: crazyflie21_simpleflight
description: SimpleFlight training model of the Crazyflie 2.1 (rate PID at 100 Hz as in training)
mass: 0.0321
inertia: [1.4e-05, 1.4e-05, 2.17e-05]
arm_length: 0.043
rotor_angles_deg: [45.0, 135.0, 225.0, 315.0]
rotor_directions: [-1, 1, -1, 1]
k_f: 2.350347298350041e-08
k_m: 7.24e-10
max_rotor_speed: 2315.0
motor_time_constant: 0.025
thrust_map: {kind: simpleflight}
battery: {nominal_voltage: 4.0, voltage_range: [3.0, 4.35]}
rate_controller:
  kind: crazyflie_pid
  rate_hz: 100.0
  kp: [250.0, 250.0, 120.0]
  ki: [500.0, 500.0, 16.7]
  kd: [2.5, 2.5, 0.0]
  i_limit: [33.3, 33.3, 166.7]
  output_limit: 32767.0
effects: {}
provenance:
  all: {source: "thu-uav/SimpleFlight training configuration (reference/SIMPLEFLIGHT.md)", date: "2025", method: "copied"}
