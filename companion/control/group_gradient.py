"""The gradient a group's leader node steers by (the first step of `tick.group_tick`): oracle or
measured at the virtual leader, minus the group's cancelled patches; the free quadratic fit of
three or more tracks, the patch observer of Remark 5 for smaller groups once a width is known,
and a weaving holder's vertical slope from its lock-in (companion.control.weave). Pure."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from companion.control import fit_kernels, mission
from companion.control.estimation import (
    GradientEstimate,
    estimate_gradient_adaptive,
    estimate_gradient_patch_adaptive,
    oracle_gradient,
)
from companion.control.field import GaussianField
from companion.control.leader import LeaderState
from companion.control.sample_window import SampleWindow, empty_window
from companion.control.weave import lockin, with_vertical
from companion.control.params import ControlParams, GroupFit


PATCH_MIN_DENSITY_SNR = 5.0
"""The patch observer's estimate counts only where the fitted density exceeds this many sensor
noise standard deviations (there: the log of a reading is biased by less than 1 / 2 x 5^2 = 2 %
of its value, its noise Var / P^2 at most 4 %)."""

FREE_FIT_MIN_UAVS = 3
"""A free quadratic fit needs three tracks across the path; smaller groups use the patch
observer once a patch width is known."""


def sample_window(params: ControlParams, n_uav: int) -> SampleWindow:
    """An empty window for the samples of n_uav UAVs over the longest window a fit takes
    (params.fit.max_window_s) at the control rate."""
    age = max(params.fit.max_window_s, 0.0 if params.weave is None else params.weave.window_s)
    return empty_window(age, int(round(age / params.dt_s)) * n_uav + n_uav)


def group_gradient(group: mission.GroupState, leader: LeaderState, params: ControlParams,
                   window: SampleWindow | None) -> GradientEstimate:
    """The gradient the group follows, at its leader: the cloud minus its cancelled patches.

    Oracle: analytic, exact, standard error 0 (the paper's own simulation, Section 6: the
    leader follows it from t = 0); once patches are cancelled, the standard error their
    estimates leave (`_cancel_stderr`). Measured: the local quadratic fit over the group members'
    recent samples (estimation.py), each weighted by its variance under the sensor's noise model
    (taken at the raw reading) and corrected by the cancelled patches' modelled density, its
    standard error widened by theirs (`_with_cancel_stderr`).
    """
    cancel, sensed = params.cancelled_fields(group)
    if params.truth is not None:
        if sensed is None:
            return oracle_gradient(params.truth, leader.pos_w_m)
        exact = oracle_gradient(sensed, leader.pos_w_m)
        return replace(exact, stderr_w=np.full(3, _cancel_stderr(cancel, leader.pos_w_m,
                                                                   params.mission.cancel_scale)))
    if window is None:
        raise ValueError("measured gradients need a sample window")
    fit = params.group_fit(group.members)
    # only the samples its fits and lock-in read (the window keeps the longest of them for
    # every UAV), by the fits' own test, so that they see the same samples
    recent = window.recent(leader.t_s, params.fit.max_window_s
                           if params.weave is None or weave_since_s(group, fit) is None
                           else max(params.fit.max_window_s, params.weave.window_s))
    t, pos, raw, ids = fit_kernels.members_samples(window.t_s, window.pos_w_m, window.value,
                                                   window.uav_id, recent.start, fit.fitted_ids)
    var = params.sensor.variance(raw)
    values = raw + (cancel.density(pos) if group.cancelled else 0.0)  # negative patches
    own = SampleWindow(t, pos, values, ids, window.max_age_s, window.capacity)
    few = len(group.members) < FREE_FIT_MIN_UAVS
    sigma = _patch_width_prior(group)
    if few and sigma is not None:
        # Remark 5's observer: one or two UAVs sample one or two tracks (a lone UAV on its
        # circle flies a level set of the field), along which a free quadratic cannot tell the
        # cross-track slope from the curvature; a Gaussian's curvature (the patch width:
        # fitted where the samples tell it, else this prior) can.
        est = _patch_fit(own, leader, sigma, params, fit, var)
        if est is not None:
            return _with_cancel_stderr(_vertical(est, own, var, group, leader, fit, params),
                                       group, cancel, leader.pos_w_m, params)
        # the log-density model holds only well above the noise; below it the density model
        # does, as far as the samples' spread (a weaving searcher's) lets it see
        if not _free_fit_sees(group):
            return GradientEstimate(np.zeros(3), np.full(3, math.inf), 0, False)
    est = estimate_gradient_adaptive(own, leader.pos_w_m, leader.t_s, params.fit, var,
                                     _track_w(leader) if fit.ties_vertical else None,
                                     fit.tilted)
    expected = params.mission.search_sigma_m
    if few and sigma is None and expected is not None and not est.significant(params.mission.significance):
        # no patch found yet, so no width measured: where the free fit cannot see (the level
        # set of a UAV alone from the start: one ArduPlane at V 16 on r_d 100 had it
        # significant for 12 s of each lap, lost every 25 s and never held), the observer
        # takes the width the scenario expects (search_sigma_m, the narrowest), and only
        # there, so that the free fit decides wherever the samples' spread lets it
        patch = _patch_fit(own, leader, float(expected), params, fit, var)
        if patch is not None and patch.snr > est.snr:
            est = patch
    return _with_cancel_stderr(_vertical(est, own, var, group, leader, fit, params),
                               group, cancel, leader.pos_w_m, params)


def _track_w(leader: LeaderState) -> np.ndarray:
    """The leader's horizontal track, where the tied model starts (estimation._QUAD_PAIRS)."""
    return np.array([math.cos(leader.chi), math.sin(leader.chi), 0.0])


def _free_fit_sees(group: mission.GroupState) -> bool:
    """Whether a group of fewer than FREE_FIT_MIN_UAVS can follow the free quadratic fit:
    only a lone searcher, whose weave (MissionParams.lone_weave_deg) spreads its one track
    across the path. A pair flies two straight tracks, on which the cross-track slope and
    curvature are one coefficient; only the square's turns bend them apart, and there the
    quadratic's cross-track terms extrapolate from 20 m of spread: on the sweep's world 192
    (seed 1) the pair searching for its second patch acquired slopes of 5-77 density units
    per m (the steepest slope of its patches, 0.86 A / sigma, is 0.8) at snr 4.1 three times
    in 130 s, followed each 10 s and started its square again, and held the patch 7 s before
    the run's end. Where the density is below the patch observer's floor, a pair's gradient
    is unknown and it searches on."""
    return len(group.members) == 1


def _vertical(est: GradientEstimate, own: SampleWindow, var: np.ndarray,
              group: mission.GroupState, leader: LeaderState, fit: "GroupFit",
              params: ControlParams) -> GradientEstimate:
    """A weaving group's estimate (`weave_since_s`) with g_z from its lock-in (weave.py),
    carried to the leader's altitude with the patch width prior's curvature; every other
    group's unchanged.

    Only a holder weaves. Its lock-in takes the samples since its hand-off: its window then
    holds one circle, the holder's own, where the lock-in's model holds; its own fit's g_z is
    not used (the weave spans altitude; the lock-in separates it from the circle's harmonics).
    A group follows its own fit while it searches and tracks, and hands off on it. A tracking
    group that wove instead, its own fit's g_z dropped, on
    vert7: its lock-in, offered samples of the approach, of the turn onto the circle and of a
    leader whose altitude nothing held while it wove, read 9-20 standard errors off at its
    first windows on the paper-measured world (the leader climbed 19 m in 8 s on one), its
    found centres lay 6-16 m off their maxima's altitude, and the ten UAVs, whose own fit sees
    g_z in 169 ticks of their first 160 s, handed off 28 s later."""
    since = weave_since_s(group, fit)
    if since is None or params.weave is None:
        return est
    if est.vertical_observable:
        est = replace(est, grad_w=np.array([est.grad_w[0], est.grad_w[1], 0.0]),
                      stderr_w=np.array([est.stderr_w[0], est.stderr_w[1], math.inf]),
                      vertical_observable=False)
    slope = lockin(own, leader.pos_w_m, leader.t_s, params.weave, var, since)
    sigma = _patch_width_prior(group)
    held = group.holding
    return with_vertical(est, slope, float(leader.pos_w_m[2]),
                         params.weave.sigma_m if sigma is None else sigma,
                         float(held.center_w_m[2]), float(held.altitude_se_m))


def weave_since_s(group: mission.GroupState, fit: "GroupFit") -> float | None:
    """Since when a group weaves its altitude and its lock-in takes samples: a weaving holder
    since its hand-off; None for every other group, which follows its own fit."""
    if not fit.weaves or group.phase is not mission.Phase.HOLD or group.holding is None:
        return None
    return group.holding.t_found_s


def weave_gamma_rad(group: mission.GroupState, grad: GradientEstimate, t_s: float,
                    params: ControlParams) -> float:
    """The flight-path angle a group's leader adds for its altitude weave at t_s: 0 for a group
    that does not weave (`weave_since_s`), else weave.VerticalWeave.gamma_rad at the amplitude
    the density measured at the leader asks for."""
    if params.weave is None:
        return 0.0
    fit = params.group_fit(group.members)
    if weave_since_s(group, fit) is None:
        return 0.0
    density = grad.density
    var = float(params.sensor.variance(density)) if math.isfinite(density) else math.inf
    amplitude = params.weave.amplitude_m(density, var, int(fit.fitted_ids.size))
    return params.weave.gamma_rad(t_s, amplitude)


def _patch_fit(own: SampleWindow, leader: LeaderState, sigma_m: float, params: ControlParams,
               fit: "GroupFit", var: np.ndarray) -> GradientEstimate | None:
    """Remark 5's known-curvature observer for a patch of width sigma_m, or None where the
    density it sees is too close to the noise for its log-density model."""
    est = estimate_gradient_patch_adaptive(own, leader.pos_w_m, leader.t_s, sigma_m,
                                           params.fit, fit.patch_levels, var)
    noise = math.sqrt(float(params.sensor.variance(est.density))) if math.isfinite(est.density) else math.inf
    return est if est.density > PATCH_MIN_DENSITY_SNR * noise else None


def _with_cancel_stderr(est: GradientEstimate, group: mission.GroupState, cancel: GaussianField,
                        pos_w_m: np.ndarray, params: ControlParams) -> GradientEstimate:
    """A measured gradient of the field minus the cancelled patches carries their uncertainty
    too (`_cancel_stderr`, independent of the sensor's, so added in quadrature): without it a
    search released from a patch of sigma 228 m estimated 1 % narrow acquired the residue's
    slope 310 m out (snr ~ 4 on the sensor noise alone, ~ 1.4 with the patch's margin),
    followed it outwards and lost it, again and again, and never searched for the next
    patch."""
    if not group.cancelled:
        return est
    c = _cancel_stderr(cancel, pos_w_m, params.mission.cancel_scale)
    return replace(est, stderr_w=np.sqrt(np.asarray(est.stderr_w, dtype=float) ** 2 + c * c))


def _cancel_stderr(cancel: GaussianField, pos_w_m: np.ndarray, cancel_scale: float) -> float:
    """Per-component standard error of a gradient that subtracts the found patches: what the
    patches' own uncertainty leaves. They are estimates, subtracted cancel_scale times over
    because they are known only so well (Section 3.1; mission.py), so the gradient of the
    subtracted field is uncertain by the margin (1 - 1 / cancel_scale) of it: where that
    outweighs the rest, an exact gradient leads into the residue of an imperfect cancellation
    (a sigma 1 % short leaves a positive ring 400 m out), not to a maximum."""
    margin = max(1.0 - 1.0 / cancel_scale, 0.0)
    return margin * float(np.linalg.norm(cancel.gradient(pos_w_m))) / math.sqrt(3.0)


def _patch_width_prior(group: mission.GroupState) -> float | None:
    """sigma of the patch a lone UAV holds, else the mean of the patches found so far."""
    if group.holding is not None:
        return float(group.holding.sigma_m)
    if group.cancelled:
        return float(np.mean([p.sigma_m for p in group.cancelled]))
    return None
