"""The batched quadrotor simulator (torch; a batch of one to tens of thousands).

One control period ``dt`` (0.01 s) of :meth:`Simulator.step` runs the onboard
rate controller ``round(dt * rate_hz)`` times (once at 100 Hz as in SimpleFlight
training, five times at 500 Hz as in the firmware). Each rate-controller tick:
rate PID -> mixer -> first-order motors (rotor speed, discrete lag factor
dt/T_m as in SimpleFlight) -> rotor thrust f_i = k_f omega_i^2 (with effects)
-> rigid body integrated with ``physics_substeps`` semi-implicit Euler steps.

Inputs are what the firmware receives: the collective thrust command as a
motor command fraction (PWM / 65536) and the body-rate setpoint in rad/s FLU.
:func:`sfdeploy.vehicle.commands.ctbr_to_firmware` turns a CTBR command in N
into that, using the vehicle calibration the controller believes in.

The whole control period is one pure function of tensors
(:meth:`Simulator._control_period`), so ``compile=True`` hands it to
``torch.compile`` as a single graph; eager and compiled run the same code.
"""

from __future__ import annotations

import torch

from ..frames import quat_integrate, quat_rotate, quat_rotate_inverse
from ..types import State
from ..units import PWM_FULL_SCALE
from ..vehicle import VehicleModel
from .effects import BatterySag, Effect, EffectInputs, Latency, StateNoise, make_effect
from .rate_control import make_rate_controller

PARAMS = ("mass", "inertia", "k_f", "motor_tau_up", "motor_tau_down")


class Simulator:
    """A batch of ``batch_size`` quadrotors of one vehicle model.

    Per-environment parameters (``mass`` kg, ``inertia`` 3x3 kg m^2, ``k_f``,
    ``motor_tau_up``/``motor_tau_down`` s) start at the vehicle's values and may be
    changed per env with :meth:`set_params` (domain randomisation). ``effects``
    maps effect names to parameters; ``None`` takes the vehicle file's ``effects``.
    """

    def __init__(
        self,
        vehicle: VehicleModel,
        batch_size: int = 1,
        *,
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float32,
        dt: float = 0.01,
        rate_hz: float | None = None,
        physics_substeps: int = 1,
        effects: dict[str, dict] | None = None,
        seed: int | None = 0,
        ground: bool = True,
        compile: bool = False,
    ):
        self.vehicle = vehicle
        self.batch_size = batch_size
        self.device = torch.device(device)
        self.dtype = dtype
        self.dt = dt
        rate_hz = vehicle.rate_controller.rate_hz if rate_hz is None else rate_hz
        self.rate_ticks = max(1, round(dt * rate_hz))
        self.dt_rate = dt / self.rate_ticks
        self.physics_substeps = physics_substeps
        self.ground = ground
        self.generator = torch.Generator(device=self.device)
        if seed is not None:
            self.generator.manual_seed(seed)
        B = batch_size
        kw = {"device": self.device, "dtype": dtype}

        # vehicle constants
        pos = vehicle.rotor_positions(dtype).to(self.device)
        # per-motor thrust -> body torque (roll y_i f_i, pitch -x_i f_i); omega^2 -> yaw drag moment
        self._thrust_to_torque = torch.stack((pos[:, 1], -pos[:, 0], torch.zeros(4, **kw)), dim=-1)  # (4, 3)
        dirs = torch.tensor(vehicle.rotor_directions, **kw)
        self._omega2_to_torque = torch.stack((torch.zeros(4, **kw), torch.zeros(4, **kw), -vehicle.k_m * dirs), dim=-1)
        self._gravity = torch.tensor([0.0, 0.0, -vehicle.gravity], **kw)
        self._k_f_nominal = vehicle.k_f  # the motor map gives rotor speed for the nominal k_f
        # per-env parameters
        self.mass = torch.full((B,), vehicle.mass, **kw)
        self.inertia = vehicle.inertia_tensor(dtype).to(self.device).expand(B, 3, 3).clone()
        self.k_f = torch.full((B,), vehicle.k_f, **kw)
        self.motor_tau_up = torch.full((B,), vehicle.motor_time_constant, **kw)
        self.motor_tau_down = torch.full((B,), vehicle.motor_time_constant_down or vehicle.motor_time_constant, **kw)
        self._derive_params()

        self.effects: list[Effect] = [
            make_effect(n, p) for n, p in (vehicle.effects if effects is None else effects).items()
        ]
        self._force_effects = [e for e in self.effects if not isinstance(e, (Latency, StateNoise))]
        self._battery = next((e for e in self.effects if isinstance(e, BatterySag)), None)
        if self._battery is not None:
            # a voltage-aware thrust map already sees the sagging voltage; otherwise the effect scales thrust
            self._battery.scales_thrust = not vehicle.thrust_map.depends_on_voltage
        self._noise = next((e for e in self.effects if isinstance(e, StateNoise)), None)
        latency = next((e for e in self.effects if isinstance(e, Latency)), None)
        self.delay_steps = 0 if latency is None else round(latency.delay / dt)
        self.controller = make_rate_controller(vehicle, self.device, dtype)

        self.state = State(
            p=torch.zeros(B, 3, **kw), q=torch.zeros(B, 4, **kw), v=torch.zeros(B, 3, **kw),
            w=torch.zeros(B, 3, **kw), rotor_speed=torch.zeros(B, 4, **kw),
            vbat=torch.full((B,), vehicle.battery_nominal, **kw),
        )
        self.t = torch.zeros(B, **kw)
        self.specific_force = torch.zeros(B, 3, **kw)  # body frame, m/s^2 (what an accelerometer reads)
        self.motor_command = torch.zeros(B, 4, **kw)  # last motor command fractions
        self.controller_state = self.controller.initial_state(B, self.device, dtype)
        self._cmd_queue = torch.zeros(self.delay_steps + 1, B, 4, **kw)
        self._period_fn = torch.compile(self._control_period, dynamic=False) if compile else self._control_period
        self.reset()

    # -- parameters and reset ----------------------------------------------
    def _derive_params(self) -> None:
        self._inertia_diag = self.inertia.diagonal(dim1=-2, dim2=-1).contiguous()
        self._diagonal = bool((self.inertia - torch.diag_embed(self._inertia_diag)).abs().max() == 0)
        self._inertia_inv = torch.linalg.inv(self.inertia)
        self._inv_mass = (1.0 / self.mass).unsqueeze(-1)
        self._k_f_col = self.k_f.unsqueeze(-1)
        self._alpha_up = (self.dt_rate / self.motor_tau_up).clamp(max=1.0).unsqueeze(-1)
        self._alpha_down = (self.dt_rate / self.motor_tau_down).clamp(max=1.0).unsqueeze(-1)
        self._symmetric_motors = bool((self.motor_tau_up == self.motor_tau_down).all())

    def set_params(self, env_ids: torch.Tensor | None = None, **values: torch.Tensor) -> None:
        """Set per-env parameters: mass (kg), inertia (3x3 kg m^2), k_f, motor_tau_up/_down (s)."""
        sel = slice(None) if env_ids is None else env_ids
        for name, value in values.items():
            if name not in PARAMS:
                raise KeyError(f"unknown simulator parameter {name!r} (known: {', '.join(PARAMS)})")
            getattr(self, name)[sel] = torch.as_tensor(value, device=self.device, dtype=self.dtype)
        self._derive_params()

    def hover_rotor_speed(self) -> torch.Tensor:
        """(B,) rotor speed in rad/s at which four rotors carry each env's weight."""
        return torch.sqrt(self.mass * self.vehicle.gravity / (4 * self.k_f))

    def reset(self, env_ids: torch.Tensor | None = None, p: torch.Tensor | None = None, q: torch.Tensor | None = None,
              v: torch.Tensor | None = None, w: torch.Tensor | None = None, hover: bool = True) -> None:
        """Reset envs (all if ``env_ids`` is None) to the given state; defaults: (0, 0, 1) m, level,
        at rest, rotors at hover speed (``hover=False``: rotors stopped), time 0."""
        sel = slice(None) if env_ids is None else env_ids
        n = self.batch_size if env_ids is None else len(env_ids)
        kw = {"device": self.device, "dtype": self.dtype}
        s = self.state
        s.p[sel] = torch.tensor([0.0, 0.0, 1.0], **kw) if p is None else p
        s.q[sel] = torch.tensor([1.0, 0.0, 0.0, 0.0], **kw) if q is None else q
        s.v[sel] = 0.0 if v is None else v
        s.w[sel] = 0.0 if w is None else w
        s.rotor_speed[sel] = self.hover_rotor_speed()[sel].unsqueeze(-1).expand(n, 4) if hover else 0.0
        s.vbat[sel] = self.vehicle.battery_nominal
        self.t[sel] = 0.0
        self.specific_force[sel] = 0.0
        self.motor_command[sel] = self.vehicle.hover_command() if hover else 0.0
        self.controller.reset_state(self.controller_state, sel, s.w[sel])
        hover_cmd = self.vehicle.hover_command() if hover else 0.0
        self._cmd_queue[:, sel] = torch.tensor([hover_cmd, 0.0, 0.0, 0.0], **kw)
        for e in self.effects:
            e.reset(self.batch_size, self.device, self.generator, env_ids)

    def reset_rate_controller(self, env_ids: torch.Tensor | None = None) -> None:
        """Zero the rate controller's integral (the firmware does this whenever thrust is 0)."""
        self.controller.zero_integral(self.controller_state, slice(None) if env_ids is None else env_ids)

    # -- stepping -----------------------------------------------------------
    def step(self, thrust_command: torch.Tensor, rate_setpoint: torch.Tensor) -> State:
        """Advance one control period.

        thrust_command: (B,) collective thrust as a motor command fraction (PWM / 65536).
        rate_setpoint: (B, 3) body-rate setpoint, rad/s, FLU.
        Returns the (true) state after the step.
        """
        cmd = torch.cat((thrust_command.unsqueeze(-1), rate_setpoint), dim=-1).to(self.dtype)
        if self.delay_steps:
            self._cmd_queue = torch.cat((self._cmd_queue[1:], cmd.unsqueeze(0)), dim=0)
            cmd = self._cmd_queue[0]
        if self._force_effects:
            # stateful effects (wind) move once per control period, outside the pure function
            s = self.state
            x = self._effect_inputs(s.p, s.q, s.v, s.w, s.rotor_speed, s.vbat, self.t,
                                    self._k_f_col * s.rotor_speed.square())
            for e in self._force_effects:
                e.advance(self.dt, x, self.generator)
        s = self.state
        out = self._period_fn(s.p, s.q, s.v, s.w, s.rotor_speed, s.vbat, self.t, self.controller_state, cmd)
        s.p, s.q, s.v, s.w, s.rotor_speed, s.vbat, self.t, self.controller_state, self.motor_command, \
            self.specific_force = out
        return s

    def _control_period(self, p, q, v, w, rotor, vbat, t, ctrl_state, cmd):
        """One control period as a pure function of tensors (see the module docstring)."""
        thrust_cmd, rate_sp = cmd[:, 0], cmd[:, 1:]
        motors = rotor
        specific_force = torch.zeros_like(v)
        for _ in range(self.rate_ticks):
            motors, ctrl_state = self.controller(ctrl_state, thrust_cmd, rate_sp, w, self.dt_rate)
            target = torch.sqrt(self.vehicle.thrust_map.thrust(motors, vbat.unsqueeze(-1)) / self._k_f_nominal)
            if self._symmetric_motors:
                alpha = self._alpha_up
            else:
                alpha = torch.where(target >= rotor, self._alpha_up, self._alpha_down)
            rotor = rotor + alpha * (target - rotor)
            h = self.dt_rate / self.physics_substeps
            for _ in range(self.physics_substeps):
                p, q, v, w, vbat, specific_force = self._rigid_body(p, q, v, w, rotor, vbat, t, h)
            t = t + self.dt_rate
        return p, q, v, w, rotor, vbat, t, ctrl_state, motors, specific_force

    @staticmethod
    def _effect_inputs(p, q, v, w, rotor, vbat, t, motor_thrust) -> EffectInputs:
        return EffectInputs(p=p, v=v, q=q, v_body=quat_rotate_inverse(q, v), w=w, rotor_speed=rotor,
                            motor_thrust=motor_thrust, vbat=vbat, t=t)

    def _rigid_body(self, p, q, v, w, rotor, vbat, t, h):
        """Forces and torques of the current rotor speeds, then one semi-implicit Euler step of h s."""
        omega2 = rotor * rotor
        thrust = self._k_f_col * omega2  # (B, 4) N
        force_body = None
        force_world = None
        torque = omega2 @ self._omega2_to_torque
        if self._force_effects:
            x = self._effect_inputs(p, q, v, w, rotor, vbat, t, thrust)
            if self._battery is not None:
                vbat = self._battery.voltage(x, self.vehicle.motor_thrust_max())
                x.vbat = vbat
            force_body, force_world, thrust, torque = self._effect_contributions(x, thrust, torque)
        torque = torque + thrust @ self._thrust_to_torque
        collective = thrust.sum(-1, keepdim=True)
        # specific force in the body frame: thrust along +z plus effect forces
        f_body = torch.cat((torch.zeros_like(v[:, :2]), collective), dim=-1)
        if force_body is not None:
            f_body = f_body + force_body
        if force_world is not None:
            f_body = f_body + quat_rotate_inverse(q, force_world)
        specific_force = f_body * self._inv_mass
        accel = quat_rotate(q, specific_force) + self._gravity
        if self._diagonal:
            Jw = self._inertia_diag * w
            w_dot = (torque - torch.cross(w, Jw, dim=-1)) / self._inertia_diag
        else:
            Jw = (self.inertia @ w.unsqueeze(-1)).squeeze(-1)
            w_dot = (self._inertia_inv @ (torque - torch.cross(w, Jw, dim=-1)).unsqueeze(-1)).squeeze(-1)
        v = v + accel * h
        p = p + v * h
        w = w + w_dot * h
        q = quat_integrate(q, w, h)
        if self.ground:
            # a flat ground at z = 0: no penetration; a vehicle on the ground neither slides nor spins
            on_ground = (p[:, 2:3] < 0.0)
            p = torch.cat((p[:, :2], p[:, 2:3].clamp_min(0.0)), dim=-1)
            v = torch.where(on_ground, torch.zeros_like(v), v)
            w = torch.where(on_ground, torch.zeros_like(w), w)
        return p, q, v, w, vbat, specific_force

    def _effect_contributions(self, x: EffectInputs, thrust: torch.Tensor, torque: torch.Tensor):
        force_body = torch.zeros_like(x.v)
        force_world = torch.zeros_like(x.v)
        for e in self._force_effects:
            if (k := e.thrust_scale(x)) is not None:
                thrust = thrust * k
            if (a := e.thrust_add(x)) is not None:
                thrust = thrust + a
            if (f := e.force_body(x)) is not None:
                force_body = force_body + f
            if (f := e.force_world(x)) is not None:
                force_world = force_world + f
            if (m := e.torque_body(x)) is not None:
                torque = torque + m
        return force_body, force_world, thrust, torque

    # -- what sensors and estimators see ------------------------------------
    def observe(self) -> State:
        """The state as an estimator reports it: the true state, plus noise if ``state_noise`` is on."""
        s = self.state.clone()
        if self._noise is None:
            return s
        n = self._noise

        def noise(like: torch.Tensor, std: float) -> torch.Tensor:
            return torch.randn(like.shape, generator=self.generator, device=self.device, dtype=self.dtype) * std

        s.p = s.p + noise(s.p, n.pos_std)
        s.v = s.v + noise(s.v, n.vel_std)
        s.w = s.w + noise(s.w, n.rate_std)
        s.q = quat_integrate(s.q, noise(s.w, n.att_std), 1.0)  # a small random rotation
        return s
