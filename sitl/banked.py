"""The "banked" airframe: a coordinated point mass that turns its path by banking, as a plane
does (scenario `[vehicle] airframe = "banked"`; the default "paper" is sitl.vehicle_model).

State and command are those of sitl.vehicle_model (VehicleState, VehicleCommand): the body
attitude R_b^n is the state's R_vn, the body x axis is the velocity (no sideslip, no angle of
attack), and p, q, r are body rates as PX4's fixed-wing rate controller takes them in OFFBOARD.
Speed and position obey the same longitudinal model and integration as the paper's airframe.

What differs is where the path's curvature comes from. The velocity V x_b changes by
V (r y_b - q z_b) perpendicular to itself, and the forces that can do that are lift (along
-z_b), the fuselage's side force (along y_b) and gravity g e_d^n:

    along z_b:  -V q = -L + g cos(theta) cos(phi)      (lift: whatever q asks, L free)
    along y_b:   V r =  Y + g cos(theta) sin(phi)      (side force: small)

Lift is plentiful (the angle of attack it takes is not modelled), so q is obeyed. A side force
needs sideslip, and a fuselage gives little of it: |Y| <= SIDE_ACCEL_MAX_MPS2. So the yaw rate
the airframe follows is

    r_flown = (g cos(theta) sin(phi) + clip(V r - g cos(theta) sin(phi), +-Y_max)) / V,

which is r itself in a coordinated turn (r = g sin(phi) cos(theta) / V, i.e. psi_dot =
g tan(phi) / V) and at most Y_max / V at wings level: a pure yaw rate skids, the path barely
turns. (The nose's brief excursion in that skid, the sideslip itself, is not tracked.)

The autopilot's own hold (sitl.hold's level loiter) is flown through a turn coordinator of its
own (`loiter_command`), as PX4's loiter banks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cloudtrack.geometry import GRAVITY_MPS2, euler_rpy_from_R
from cloudtrack.scenario import VehicleConfig
from sitl import hold
from sitl.vehicle_model import (PaperVehicle, VehicleCommand, VehicleModel, VehicleState, clip_rates,
                                initial_state, step)

SIDE_ACCEL_MAX_MPS2 = 1.0
"""The largest side force per unit mass the fuselage gives in a skid, m/s^2 (a small UAV at
a sideslip of 10-15 degrees)."""
HOLD_BANK_MAX_RAD = np.radians(35.0)
"""Largest bank of the autopilot's own loiter."""
HOLD_ROLL_GAIN_PER_S = 2.0
"""Roll rate per radian of bank error of the autopilot's own loiter, (rad/s)/rad."""


def flown_rates(state: VehicleState, rates_rps: np.ndarray) -> np.ndarray:
    """The body rates the airframe follows for commanded ones (N, 3): p and q as commanded,
    r limited by the side force available (module docstring)."""
    rates = np.array(rates_rps, dtype=float)
    V = state.speed_mps
    g_side = GRAVITY_MPS2 * state.R_vn[..., 2, 1]  # g cos(theta) sin(phi): gravity along y_b
    side = np.clip(V * rates[..., 2] - g_side, -SIDE_ACCEL_MAX_MPS2, SIDE_ACCEL_MAX_MPS2)
    rates[..., 2] = (g_side + side) / V
    return rates


def banked_step(state: VehicleState, command: VehicleCommand, params: VehicleConfig,
                dt_s: float) -> VehicleState:
    """sitl.vehicle_model.step on the rates this airframe follows (same signature)."""
    rates = flown_rates(state, clip_rates(command.rates_rps, params.omega_max_rps))
    return step(state, VehicleCommand(rates, command.throttle), params, dt_s)


@dataclass(frozen=True)
class BankedVehicle:
    """The banked airframe with its parameters bound; satisfies sitl.vehicle_model.VehicleModel."""

    params: VehicleConfig

    def step(self, state: VehicleState, command: VehicleCommand, dt_s: float) -> VehicleState:
        return banked_step(state, command, self.params, dt_s)


def airframe_model(airframe: str, params: VehicleConfig) -> VehicleModel:
    """The vehicle model of a scenario's `[vehicle] airframe` ("paper": the paper's model,
    sitl.vehicle_model; "banked": this one), with its parameters bound."""
    models = {"paper": PaperVehicle, "banked": BankedVehicle}
    if airframe not in models:
        raise ValueError(f"unknown airframe {airframe!r}; one of {', '.join(models)}")
    return models[airframe](params)


def loiter_command(state: VehicleState, target: hold.HoldTarget, thrust_accel_mps2: np.ndarray,
                   drag_coeff_per_m: np.ndarray) -> VehicleCommand:
    """sitl.hold's level loiter, banked: its turn and climb, asked of the wings-level velocity
    frame, flown with the bank tan(phi) = V chi_dot / g and the body rates of the Euler rates
    [k (phi_d - phi), gamma_dot, chi_dot] (W(phi, theta) of Z-Y-X angles)."""
    phi, theta, psi = np.moveaxis(euler_rpy_from_R(state.R_vn), -1, 0)
    level = initial_state(state.pos_ned_m, psi, state.speed_mps, theta, state.wind_ned_mps)
    wanted = hold.loiter_command(level, target, thrust_accel_mps2, drag_coeff_per_m)
    gamma_dot = wanted.rates_rps[:, 1]
    chi_dot = wanted.rates_rps[:, 2] / np.cos(theta)
    V = state.speed_mps
    phi_d = np.clip(np.arctan(V * chi_dot / GRAVITY_MPS2), -HOLD_BANK_MAX_RAD, HOLD_BANK_MAX_RAD)
    phi_dot = HOLD_ROLL_GAIN_PER_S * (phi_d - phi)
    sp, cp, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    rates = np.stack([phi_dot - st * chi_dot,
                      cp * gamma_dot + sp * ct * chi_dot,
                      -sp * gamma_dot + cp * ct * chi_dot], -1)
    return VehicleCommand(rates_rps=rates, throttle=wanted.throttle)
