# The Air: a 250 mm PX4 quadrotor carrying an Nvidia Orin companion computer.
#
# Where each value comes from (also in `provenance` below, which load_vehicle keeps):
# - mass 1.2 kg, 4S battery with a 13.2 V low-voltage limit, and the thrust model
#   F = K1 V^K2 (K3 u^2 + (1 - K3) u) N for the whole vehicle with K1 = 0.7583, K2 = 1.6942,
#   K3 = 0.6786 (= THR_MDL_FAC): ZJU-FAST-Lab/Fast-Drone-250 (a 250 mm PX4 quadrotor with an
#   onboard Nvidia computer), src/realflight_modules/px4ctrl/config/ctrl_param_fpv.yaml.
#   Per motor the coefficient is K1 / 4 = 0.189575. Cross-check: at 15.2 V full thrust is
#   76.2 N (thrust/weight 6.5) and hover needs u = 0.30, the file's hover_percentage 0.30.
# - arm 0.125 m: a "250 mm" frame is 250 mm motor to motor across the diagonal.
# - rotor order, angles and spin: PX4's quadrotor X (motor 1 front right CCW, 2 rear left
#   CCW, 3 front left CW, 4 rear right CW); angles counter-clockwise from body x (FLU),
#   direction +1 = counter-clockwise seen from above.
# - rate controller: PX4 defaults (reference/PX4.md): MC_ROLLRATE_P/I/D 0.15/0.2/0.003
#   (pitch the same), MC_YAWRATE_P/I/D 0.2/0.1/0, MC_*R_INT_LIM 0.3, MC_*RATE_K 1, torque
#   setpoint normalised to +-1, run at the 400 Hz gyro rate.
# - ESTIMATES (no measurement of this vehicle yet; replace them by a fit):
#   inertia from a component model: four 35 g motor+prop units at 0.125 m, four 15 g arms,
#   a 1.0 kg central stack (Orin, battery, flight controller, ESC, camera) as a
#   0.10 x 0.08 x 0.07 m box -> Jxx 2.19e-3, Jyy 2.49e-3, Jzz 3.87e-3 kg m^2;
#   k_f 2.2e-6 N/(rad/s)^2 and k_m/k_f 0.015 m, typical of 5-inch propellers (max_rotor_speed
#   then follows from the full thrust at 15.2 V: sqrt(19.057 / 2.2e-6) = 2943 rad/s);
#   motor time constant 30 ms (5-inch brushless motors: 20-40 ms);
#   nominal battery 15.2 V (3.8 V per cell, mid-discharge), plausible readings 13.2-16.9 V.
name: air_px4_250
description: 250 mm PX4 quadrotor with an Nvidia Orin (Fast-Drone-250 class); PX4 rate controller at 400 Hz
mass: 1.2
inertia: [2.19e-03, 2.49e-03, 3.87e-03]
arm_length: 0.125
rotor_angles_deg: [315.0, 135.0, 45.0, 225.0]
rotor_directions: [1, 1, -1, -1]
k_f: 2.2e-06
k_m: 3.3e-08
max_rotor_speed: 2943.0
motor_time_constant: 0.03
thrust_map: {kind: px4_curve, coeffs: [0.189575, 1.6942, 0.6786]}
battery: {nominal_voltage: 15.2, voltage_range: [13.2, 16.9]}
rate_controller:
  kind: px4_rate
  rate_hz: 400.0
  kp: [0.15, 0.15, 0.2]
  ki: [0.2, 0.2, 0.1]
  kd: [0.003, 0.003, 0.0]
  i_limit: [0.3, 0.3, 0.3]
  output_limit: 1.0
effects: {}
provenance:
  mass: {source: "ZJU-FAST-Lab/Fast-Drone-250 px4ctrl/config/ctrl_param_fpv.yaml (mass: 1.2)", method: copied}
  thrust_map: {source: "Fast-Drone-250 ctrl_param_fpv.yaml thrust_model K1 0.7583, K2 1.6942, K3 0.6786 (THR_MDL_FAC)", method: "copied; K1 split over 4 motors"}
  battery: {source: "Fast-Drone-250 ctrl_param_fpv.yaml low_voltage 13.2 (4S); 15.2 V nominal and 16.9 V upper limit estimated", method: "copied / estimate"}
  arm_length: {source: "250 mm diagonal wheelbase", method: "frame class"}
  rotor_angles_deg: {source: "PX4 quadrotor X airframe geometry", method: copied}
  rate_controller: {source: "PX4 mc_rate_control defaults (reference/PX4.md)", method: copied}
  inertia: {source: "component model (see file header)", method: estimate}
  k_f: {source: "typical 5-inch propeller", method: estimate}
  k_m: {source: "k_m/k_f 0.015 m, typical 5-inch propeller", method: estimate}
  max_rotor_speed: {source: "sqrt(full thrust per motor at 15.2 V / k_f)", method: derived from estimates}
  motor_time_constant: {source: "5-inch brushless motors 20-40 ms", method: estimate}
