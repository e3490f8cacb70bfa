# SimpleFlight flies body rates: the legacy setpoint's roll and pitch are rates, not angles
# (crazyswarm_SimpleFlight sets these before every flight; reference/SIMPLEFLIGHT.md).
description: SimpleFlight rate mode (roll, pitch and yaw setpoints are body rates in deg/s)
params:
  flightmode.stabModeRoll: 0
  flightmode.stabModePitch: 0
  flightmode.stabModeYaw: 0
