# The hidden "true" vehicle of docs/closed_loop.md (the user does not know it; only the simulator flies it):
# the SimpleFlight Crazyflie with mass +8 %, k_f -5 %, motor time constant 40 ms, rotor drag and induced inflow.
name: closed_loop_truth
description: 'the ''true'' vehicle of docs/closed_loop.md: the SimpleFlight Crazyflie with mass +8 %,
  k_f -5 %, motor time constant 40 ms, rotor drag and induced inflow'
mass: 0.034668
inertia: [1.4e-05, 1.4e-05, 2.17e-05]
arm_length: 0.043
rotor_angles_deg: [45.0, 135.0, 225.0, 315.0]
rotor_directions: [-1, 1, -1, 1]
k_f: 2.232829933432539e-08
k_m: 7.24e-10
max_rotor_speed: 2315.0
motor_time_constant: 0.04
thrust_map: {kind: simpleflight}
battery:
  nominal_voltage: 4.0
  voltage_range: [3.0, 4.35]
rate_controller:
  kind: crazyflie_pid
  rate_hz: 100.0
  kp: [250.0, 250.0, 120.0]
  ki: [500.0, 500.0, 16.7]
  kd: [2.5, 2.5, 0.0]
  i_limit: [33.3, 33.3, 166.7]
  output_limit: 32767.0
effects:
  rotor_drag: {k_d: 1.8e-06}
  induced_inflow: {k_z: 7.55e-07}
provenance:
  all: {source: thu-uav/SimpleFlight training configuration (reference/SIMPLEFLIGHT.md), date: '2025',
    method: copied}
