# The stock Crazyflie firmware rate PID (pid_rate), which the SimpleFlight policy was trained
# against (reference/CRAZYFLIE.md, reference/SIMPLEFLIGHT.md). Gains act on deg/s.
description: stock firmware rate PID gains (the ones SimpleFlight was trained with)
params:
  pid_rate.roll_kp: 250.0
  pid_rate.roll_ki: 500.0
  pid_rate.roll_kd: 2.5
  pid_rate.pitch_kp: 250.0
  pid_rate.pitch_ki: 500.0
  pid_rate.pitch_kd: 2.5
  pid_rate.yaw_kp: 120.0
  pid_rate.yaw_ki: 16.7
  pid_rate.yaw_kd: 0.0
