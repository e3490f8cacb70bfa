# The SimpleFlight Crazyflie with k_f 30 % above crazyflie21_simpleflight.yaml (thrust map scaled with it):
# the 'true' vehicle of the selective-DR experiment (Table IV of the SimpleFlight paper). Fly a policy trained
# for the nominal model on it with
#   sfdeploy eval --vehicle calibration/crazyflie21_simpleflight_kf130.yaml \
#       --calibration calibration/crazyflie21_simpleflight.yaml --policy policies/NAME
name: crazyflie21_simpleflight_kf130
description: SimpleFlight Crazyflie 2.1 with k_f +30 % (DR experiment's true vehicle; thrust 1.3x the nominal model's)
mass: 0.0321
inertia: [1.4e-05, 1.4e-05, 2.17e-05]
arm_length: 0.043
rotor_angles_deg: [45.0, 135.0, 225.0, 315.0]
rotor_directions: [-1, 1, -1, 1]
k_f: 3.0554514878550536e-08
k_m: 7.24e-10
max_rotor_speed: 2315.0
motor_time_constant: 0.025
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
effects: {}
provenance:
  all: {source: thu-uav/SimpleFlight training configuration (reference/SIMPLEFLIGHT.md), date: '2025',
    method: copied}
