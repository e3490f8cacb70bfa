# Kalman estimator with motion capture: the Kalman filter, start at the origin, and the
# measurement noise of external poses (extpose) for a mocap system.
description: Kalman estimator with motion-capture poses (extpose noise, initial state)
params:
  stabilizer.estimator: 2
  kalman.initialX: 0.0
  kalman.initialY: 0.0
  kalman.initialZ: 0.0
  locSrv.extPosStdDev: 0.01
  locSrv.extQuatStdDev: 0.0045
