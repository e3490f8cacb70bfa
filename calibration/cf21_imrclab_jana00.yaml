# cf21_imrclab_jana00: cf21_imrclab_v1 + rotor_drag fitted by `sfdeploy model add` on jana00.usd
# (provenance below; check it with: sfdeploy model check ../shared/reference/imrclab/flights/jana00.usd --vehicle calibration/cf21_imrclab_jana00.yaml)
# made as docs/tutorial.md steps 3-4 do: sfdeploy model add motor_asymmetry --log ../shared/reference/imrclab/flights/jana00.usd
#   --vehicle calibration/cf21_imrclab.yaml -o cf21_imrclab_v1.yaml, then model add rotor_drag --vehicle cf21_imrclab_v1.yaml
name: cf21_imrclab_jana00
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
effects:
  motor_asymmetry:
    scale: [1.0272824094670385, 0.917800661422439, 0.9626877149309906, 1.0721694629755902]
  rotor_drag: {k_d: 1.7383320002400957e-06}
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
  effects.motor_asymmetry: {source: ../shared/reference/imrclab/flights/jana00.usd, date: '2026-12-15',
    method: 'sfdeploy model add motor_asymmetry (alone): least squares on the force/torque residual of
      the first 60% of the log; held-out roll/pitch torque error 0.000944 -> 0.000384 (59% lower)'}
  effects.rotor_drag: {source: ../shared/reference/imrclab/flights/jana00.usd, date: '2026-12-15', method: 'sfdeploy
      model add rotor_drag (alone): least squares on the force/torque residual of the first 60% of the
      log; held-out horizontal force error 0.0102 -> 0.00512 (50% lower)'}
