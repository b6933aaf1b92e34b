"""Intelligent Driver Model and the crash-free acceleration cap (SPEC §2)."""

from __future__ import annotations

import math

from lanechange.core.jit import inline_kernel, internal_kernel, kernel

INF = math.inf


@kernel
def braking_scale(a: float, b: float) -> float:
    """2 sqrt(a b), the IDM's scale of the approach term: one car's constant, which step_physics computes once
    per car and scene rather than in each of the up to nine IDM evaluations that involve the car."""
    return 2.0 * math.sqrt(a * b)


@internal_kernel
def s_star_scaled(v: float, dv: float, s0: float, t_gap: float, scale: float) -> float:
    """IDM desired gap s* = s0 + max(0, v T + v dv / scale), scale = braking_scale(a, b)."""
    return s0 + max(0.0, v * t_gap + v * dv / scale)


@kernel
def s_star(v: float, dv: float, s0: float, t_gap: float, a: float, b: float) -> float:
    """IDM desired gap s* = s0 + max(0, v T + v dv / (2 sqrt(a b)))."""
    return s_star_scaled(v, dv, s0, t_gap, braking_scale(a, b))


@internal_kernel
def idm_acc_scaled(
    v: float, v_lead: float, gap: float, v0: float, t_gap: float, s0: float, a: float, scale: float
) -> float:
    """idm_acc with b given as scale = braking_scale(a, b) (the same bits)."""
    ss = s_star_scaled(v, v - v_lead, s0, t_gap, scale)
    g = max(gap, 1e-6)
    r = v / v0
    return a * (1.0 - r * r * r * r - (ss / g) * (ss / g))


@kernel
def idm_acc(v: float, v_lead: float, gap: float, v0: float, t_gap: float, s0: float, a: float, b: float) -> float:
    """IDM acceleration with exponent 4; pass gap = free_gap and v_lead = v for no leader (SPEC §2)."""
    return idm_acc_scaled(v, v_lead, gap, v0, t_gap, s0, a, braking_scale(a, b))


@kernel
def max_safe_acc(gap: float, v: float, v_lead: float, dt: float, b_max: float) -> float:
    """Largest acceleration this step after which the follower can still stop behind a leader braking at b_max."""
    disc = 8.0 * gap * b_max + b_max * b_max * dt * dt - 4.0 * b_max * dt * v + 4.0 * v_lead * v_lead
    if disc < 0.0:
        return -b_max
    return -(b_max * dt + 2.0 * v - math.sqrt(disc)) / (2.0 * dt)


@kernel
def triangular(mode: float, lo: float, hi: float, u: float) -> float:
    """Inverse CDF of the triangular distribution on [lo, hi] with the given mode."""
    width = hi - lo
    fc = (mode - lo) / width
    if u < fc:
        return lo + math.sqrt(u * width * (mode - lo))
    return hi - math.sqrt((1.0 - u) * width * (hi - mode))


@kernel
def noisy_acc(acc: float, safe: float, a: float, b_max: float, u: float) -> float:
    """Applied acceleration: triangular noise around acc that never causes a crash or exceeds b_max (SPEC §2).

    The triangle is drawn as an offset from acc (support [min(-1e-5, ...), min(a/2, ...)] around 0), which keeps
    its width >= 2e-5 even when acc is huge (a car already too close: the result is then just -b_max).
    """
    lo = min(-1e-5, max(-a / 2.0, -b_max - acc))
    hi = min(a / 2.0, max(safe - acc, 1e-5))
    return max(acc + triangular(0.0, lo, hi, u), -b_max)


@inline_kernel
def max_safe_acc_select(gap: float, v: float, v_lead: float, dt: float, b_max: float) -> float:
    """max_safe_acc without a branch (the same bits): both sides computed, one selected, so that a loop over cars
    vectorises (core.step.step_physics)."""
    disc = 8.0 * gap * b_max + b_max * b_max * dt * dt - 4.0 * b_max * dt * v + 4.0 * v_lead * v_lead
    root = math.sqrt(0.0 if disc < 0.0 else disc)  # the argument the branch would take, else a harmless one
    return -b_max if disc < 0.0 else -(b_max * dt + 2.0 * v - root) / (2.0 * dt)


@inline_kernel
def noisy_acc_select(acc: float, safe: float, a: float, b_max: float, u: float) -> float:
    """noisy_acc with its triangular inverse CDF written without a branch (the same bits: the square root's
    argument is selected, then the side), so that a loop over cars vectorises (core.step.step_physics)."""
    lo = min(-1e-5, max(-a / 2.0, -b_max - acc))
    hi = min(a / 2.0, max(safe - acc, 1e-5))
    width = hi - lo
    fc = (0.0 - lo) / width
    below = u < fc
    root = math.sqrt(u * width * (0.0 - lo) if below else (1.0 - u) * width * (hi - 0.0))
    return max(acc + (lo + root if below else hi - root), -b_max)
