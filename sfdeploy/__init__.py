"""sfdeploy: deploy SimpleFlight learned quadrotor controllers on real vehicles.

Conventions (see docs and ``sfdeploy.frames`` / ``sfdeploy.units``): SI units,
world frame ENU (z up), body frame FLU, quaternions (w, x, y, z) rotating body
to world, commands as CTBR (collective thrust in N, body rates in rad/s).
"""

__version__ = "0.1.0"
