# Written by: sfdeploy calibrate thrust-stand ../shared/reference/imrclab/thrust_stand/cf21_eckart1.csv --mass 0.0347 --out calibration/cf21_imrclab.yaml --from calibration/crazyflie21_simpleflight.yaml
# Source: ../shared/reference/imrclab/thrust_stand/cf21_eckart1.csv (thrust stand, 2026-12-13)
name: cf21_imrclab
description: crazyflie21_simpleflight with k_f, thrust_map, mass fitted by sfdeploy calibrate
mass: 0.0347
inertia: [1.4e-05, 1.4e-05, 2.17e-05]
arm_length: 0.043
rotor_angles_deg: [45.0, 135.0, 225.0, 315.0]
rotor_directions: [-1, 1, -1, 1]
k_f: 2.019755083806994e-08
k_m: 7.24e-10
max_rotor_speed: 3304.2165092858227
motor_time_constant: 0.025
thrust_map:
  kind: cubic_vmotor
  coeffs: [0.0, 0.026265865676286367, -0.005293664902045501, 0.0031273271922777394]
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
effects: {}
provenance:
  all: {source: thu-uav/SimpleFlight training configuration (reference/SIMPLEFLIGHT.md), date: '2025',
    method: copied}
  k_f: {source: ../shared/reference/imrclab/thrust_stand/cf21_eckart1.csv, date: '2026-12-13', method: 'thrust
      stand: T = k_f sum omega^2', value: 2.019755083806994e-08, std: 5.362570616472291e-11}
  thrust_map:
    source: ../shared/reference/imrclab/thrust_stand/cf21_eckart1.csv
    date: '2026-12-13'
    method: 'thrust stand: cubic_vmotor thrust map per motor, selected by 5-fold held-out RMS'
    value:
      kind: cubic_vmotor
      coeffs: [0.0, 0.026265865676286367, -0.005293664902045501, 0.0031273271922777394]
  mass: {source: command line, date: '2026-12-13', method: given}
