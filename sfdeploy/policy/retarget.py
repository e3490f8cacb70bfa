"""Deploying a policy on a vehicle it was not trained for: the one home of the thrust retargeting rule.

A policy asks for collective thrust in N through its action scaling (:mod:`.action`), sized for its
training vehicle. On another vehicle (a heavier battery, a calibrated model) the same Newtons give a
different acceleration: the vehicle sags or climbs. Retargeting keeps the commanded collective
acceleration instead: the thrust full scale is multiplied by m_vehicle / m_trained, and the upper
clamp is lowered where needed so that the largest command stays inside the vehicle's real thrust range
(collective thrust at full motor command, nominal battery voltage). Body rates are unchanged. The
result is ordinary metadata (:class:`~sfdeploy.policy.ActionScaling` in N), so a consumer that reads
only ``metadata.json`` commands exactly the Newtons that sfdeploy's own links do.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ..errors import InputError
from ..units import kilograms_to_grams
from ..vehicle import VehicleModel
from .metadata import PolicyMetadata

MIN_THRUST_TO_WEIGHT = 1.1  # largest command / weight below which a vehicle cannot fly the policy
SAME_TOLERANCE = 1e-9  # relative difference of mass and thrust range below which two vehicles are the same


@dataclass(frozen=True)
class Retarget:
    """What retargeting did: from the training vehicle to the deployed one (masses in kg, thrust in N)."""

    policy: str
    from_vehicle: str
    from_mass: float
    to_vehicle: str
    to_mass: float
    thrust_scale: float  # m_vehicle / m_trained
    thrust_max: float  # N, the largest command after retargeting (clamp x full scale)
    clipped: bool  # the clamp was lowered to the vehicle's thrust range
    thrust_to_weight: float  # thrust_max / (m_vehicle g)

    def to_dict(self) -> dict:
        return {"from_vehicle": self.from_vehicle, "from_mass_kg": self.from_mass, "to_vehicle": self.to_vehicle,
                "to_mass_kg": self.to_mass, "thrust_scale": self.thrust_scale, "thrust_max_N": self.thrust_max,
                "clipped_to_vehicle_range": self.clipped, "thrust_to_weight": self.thrust_to_weight,
                "method": "thrust full scale x m_vehicle / m_trained (same commanded collective acceleration), "
                          "clamped to the vehicle's thrust range; not trained on this vehicle"}

    def line(self) -> str:
        """The one line ``fly`` and ``export`` print."""
        clip = "clipped to the vehicle's " if self.clipped else "max "
        grams = kilograms_to_grams(self.from_mass), kilograms_to_grams(self.to_mass)
        return (f"retargeted {self.policy}: thrust x {self.thrust_scale:.4f} ({self.from_vehicle} "
                f"{grams[0]:.1f} g -> {self.to_vehicle} {grams[1]:.1f} g), {clip}"
                f"{self.thrust_max:.3f} N, thrust-to-weight {self.thrust_to_weight:.2f}; --no-retarget: raw Newtons")


def differs(trained: VehicleModel, vehicle: VehicleModel) -> bool:
    """Whether ``vehicle`` is another vehicle than ``trained`` for the policy's thrust: name, mass or thrust range."""
    def rel(a: float, b: float) -> float:
        return abs(a - b) / max(abs(a), abs(b), 1e-12)

    return (trained.name != vehicle.name or rel(trained.mass, vehicle.mass) > SAME_TOLERANCE
            or rel(trained.max_collective_thrust(), vehicle.max_collective_thrust()) > SAME_TOLERANCE)


def thrust_to_weight(meta: PolicyMetadata, vehicle: VehicleModel) -> float:
    """The policy's largest collective command on ``vehicle`` over its weight (no larger than the vehicle's own)."""
    top = min(meta.action.thrust_clip * meta.action.thrust_full_scale, vehicle.max_collective_thrust())
    return top / vehicle.weight


def check_can_hover(meta: PolicyMetadata, vehicle: VehicleModel, what: str) -> None:
    """InputError unless the policy's thrust range on ``vehicle`` reaches MIN_THRUST_TO_WEIGHT x its weight."""
    tw = thrust_to_weight(meta, vehicle)
    if tw < MIN_THRUST_TO_WEIGHT:
        subject = " ".join(x for x in (f"policy {meta.name}", what, f"on {vehicle.name}") if x)
        raise InputError(f"{subject} reaches thrust-to-weight {tw:.2f} (< {MIN_THRUST_TO_WEIGHT}): that vehicle "
                         "cannot fly it")


def retarget(meta: PolicyMetadata, vehicle: VehicleModel) -> tuple[PolicyMetadata, Retarget]:
    """The metadata of ``meta``'s policy moved to ``vehicle`` (vehicle replaced, thrust scaled and clamped,
    ``provenance.retargeted`` recording it), and what was done. InputError when the training vehicle is
    unknown or the result cannot hover ``vehicle``."""
    trained = meta.vehicle
    if trained is None:
        raise InputError(f"policy {meta.name}: its training vehicle is unknown (no vehicle in its metadata), so its "
                         f"thrust cannot be retargeted to {vehicle.name}; pass `no_retarget` to fly its raw Newtons")
    ratio = vehicle.mass / trained.mass
    full = meta.action.thrust_full_scale * ratio
    clip = min(meta.action.thrust_clip, vehicle.max_collective_thrust() / full)
    action = replace(meta.action, thrust_full_scale=full, thrust_clip=clip)
    r = Retarget(meta.name, trained.name, trained.mass, vehicle.name, vehicle.mass, ratio, clip * full,
                 clip < meta.action.thrust_clip, clip * full / vehicle.weight)
    out = replace(meta, action=action, vehicle=vehicle, provenance={**meta.provenance, "retargeted": r.to_dict()})
    check_can_hover(out, vehicle, "retargeted")
    return out, r


def deploy_metadata(meta: PolicyMetadata, vehicle: VehicleModel, *, enabled: bool = True
                    ) -> tuple[PolicyMetadata, Retarget | None]:
    """The metadata to fly ``meta``'s policy with on ``vehicle``: retargeted when ``enabled`` and the vehicle
    differs from the training one, else as it is (checked to hover ``vehicle`` either way)."""
    if enabled and (meta.vehicle is None or differs(meta.vehicle, vehicle)):
        return retarget(meta, vehicle)
    check_can_hover(meta, vehicle, "" if enabled else "with its raw Newtons")
    return meta, None


def raw_for(meta: PolicyMetadata, vehicle: VehicleModel) -> PolicyMetadata:
    """``meta`` for a bundle of ``vehicle`` without retargeting (``--no-retarget``): the vehicle replaced, the
    action scaling (the training vehicle's raw Newtons) kept, ``provenance.raw_newtons`` recording it."""
    check_can_hover(meta, vehicle, "with its raw Newtons")
    if meta.vehicle is not None and not differs(meta.vehicle, vehicle):
        return meta
    trained = None if meta.vehicle is None else meta.vehicle.name
    return replace(meta, vehicle=vehicle, provenance={**meta.provenance, "raw_newtons": {
        "from_vehicle": trained, "to_vehicle": vehicle.name,
        "method": "not retargeted (--no-retarget): the training vehicle's thrust in N"}})
