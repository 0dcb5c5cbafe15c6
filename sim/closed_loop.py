"""Closed-loop interface: a controller with its own states z, integrated together with the plant.

The contract (used by both integrators)::

    class Controller(Protocol):
        n_states: int
        def initial_state(self) -> NDArray                          # z(0), (n_states,)
        def pressure(self, t, slip, u, v, z) -> NDArray             # (q,) fault pressure p
        def state_derivative(self, t, slip, u, v, z) -> NDArray     # dz/dt, (n_states,)

``slip, u, v`` are the plant state in ORIGINAL coordinates (eq. original); the paper's control
laws are written in shifted coordinates, and the controllers convert internally.  The pressure
enters the friction through sigma' - C_p p (``FrictionSystem.effective_stress``).

Both evaluation methods accept an optional keyword ``direction`` (n,): the Filippov selection
of sign(v_i) for elements with v_i = 0 (the sign of the force the stuck element carries, i.e.
the direction it would slip if released).  Without it a stuck element counts as +1, the
loading direction of the paper's fault (see ``sim.controllers`` for why sign(0) = 0 is wrong).

Switching surfaces (event-driven integrator, optional).  A controller whose law contains sign()
terms of its own (beyond sign(v), which the plant's stick/slip modes already resolve) exposes::

    def switching_functions(self, t, slip, u, v, z) -> NDArray      # g, (k,)

whose sign changes are discontinuities of the closed loop.  If ``pressure`` and
``state_derivative`` also accept the keyword ``switches`` (k,), the event-driven integrator
holds each sign(g_j) at ``switches[j]`` inside a mode (+1 or -1, so that the field stays smooth
up to the located crossing, where Radau restarts) and passes 0 on a surface held in Filippov
sliding: the controller then applies its equivalent (sliding) value of the switched term.
The integrator decides at each crossing from dg_j/dt with the sign held at +1 and at -1: both
pointing into the surface means sliding, otherwise the side the field carries the state to.
Sliding lasts while the field points into the surface from both sides; a controller may give
that margin itself (``sliding_margins(t, slip, u, v, z, switches) -> (k,)``, positive while
the sliding of each surface with ``switches[j] == 0`` is valid), otherwise the integrator
computes it from the two rates by finite differences.  Without ``switches`` the crossings are
still located and restart the mode, but no sign is held (no sliding).  Time-stepping ignores
all of this (its implicit step resolves the sign() terms within the step).

Time-stepping needs a joint implicit step.  A controller may provide the optional hook::

    def implicit_step(self, t0, h, theta, z0, plant0, plant1, pressure1) -> (z1, p1)

returning its state at t0 + h and the pressure it commands there, given the plant's state at
both ends of the step (``PlantState``) and the pressure ``pressure1`` the plant saw during the
step (the integrator iterates until ``p1 == pressure1``).  Controllers without the hook are
stepped by backward Euler on ``state_derivative`` (``implicit_step_backward_euler``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Actuator",
    "Controller",
    "ControllerStepFailure",
    "ImplicitController",
    "IntegralAction",
    "PlantState",
    "controller_step",
    "implicit_step_backward_euler",
    "implicit_stepper",
]


@runtime_checkable
class Controller(Protocol):
    """A dynamic output-feedback law: states z, output the fault pressure p (q,).

    Optional (see the module docstring): ``switching_functions(t, slip, u, v, z)`` (k,)
    with the keyword ``switches`` on ``pressure`` / ``state_derivative``, and
    ``sliding_margins(t, slip, u, v, z, switches)`` (k,).
    """

    n_states: int

    def initial_state(self) -> NDArray[np.float64]:
        """z at the start of the run."""
        ...

    def pressure(self, t: float, slip: NDArray[np.float64], u: NDArray[np.float64],
                 v: NDArray[np.float64], z: NDArray[np.float64]) -> NDArray[np.float64]:
        """The pressure p (q,) entering sigma' - C_p p."""
        ...

    def state_derivative(self, t: float, slip: NDArray[np.float64], u: NDArray[np.float64],
                         v: NDArray[np.float64], z: NDArray[np.float64]) -> NDArray[np.float64]:
        """dz/dt."""
        ...


@dataclass(frozen=True)
class PlantState:
    """Plant state at one end of a time step (original coordinates).

    ``direction`` is the Filippov selection of sign(v) (stuck elements: the sign of the force
    they carry; slipping elements: sign(v)).  ``acceleration`` is dv/dt at this end in the
    discrete scheme ((v1 - v0) / h at the end of an implicit step).
    """

    t: float
    slip: NDArray[np.float64]
    u: NDArray[np.float64]
    v: NDArray[np.float64]
    direction: NDArray[np.float64]
    acceleration: NDArray[np.float64]


@runtime_checkable
class ImplicitController(Controller, Protocol):
    """A controller that steps its own states implicitly with the plant."""

    def implicit_step(self, t0: float, h: float, theta: float, z0: NDArray[np.float64],
                      plant0: PlantState, plant1: PlantState,
                      pressure1: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                              NDArray[np.float64]]:
        """(z at t0 + h, pressure commanded at t0 + h)."""
        ...


class ControllerStepFailure(RuntimeError):
    """The controller's implicit step has no solution at this h (the integrator shrinks h)."""


def implicit_step_backward_euler(controller: Controller, t0: float, h: float,
                                 z0: NDArray[np.float64], plant1: PlantState, *,
                                 tol: float = 1e-12, max_iter: int = 20,
                                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Backward Euler z1 = z0 + h f(t1, x1, z1) by Newton with a finite-difference Jacobian.

    The fallback for controllers without ``implicit_step``.  Raises
    ``ControllerStepFailure`` when Newton does not converge or its Jacobian is singular (the
    integrator then rejects the step and shrinks h, and ends the run with status "failed" at
    h_min).
    """
    t1 = t0 + h
    z0 = np.asarray(z0, dtype=float)

    def residual(z: NDArray[np.float64]) -> NDArray[np.float64]:
        return z - z0 - h * np.asarray(controller.state_derivative(
            t1, plant1.slip, plant1.u, plant1.v, z), dtype=float)

    z = z0.copy()
    k = z.size
    for _ in range(max_iter):
        r = residual(z)
        if np.max(np.abs(r), initial=0.0) <= tol * (1.0 + np.max(np.abs(z), initial=0.0)):
            break
        jac = np.empty((k, k))
        for j in range(k):
            dz = 1e-7 * max(1.0, abs(z[j]))
            zp = z.copy()
            zp[j] += dz
            jac[:, j] = (residual(zp) - r) / dz
        try:
            z = z - np.linalg.solve(jac, r)
        except np.linalg.LinAlgError:
            raise ControllerStepFailure("controller state: singular Jacobian in the backward "
                                        "Euler Newton") from None
    else:
        raise ControllerStepFailure("controller state: backward Euler Newton did not converge")
    return z, np.asarray(controller.pressure(t1, plant1.slip, plant1.u, plant1.v, z), dtype=float)


def implicit_stepper(controller: Controller) -> Callable[..., tuple[NDArray[np.float64],
                                                                   NDArray[np.float64]]]:
    """The controller's joint-step function, resolved once (the integrators call it per Newton
    evaluation): its ``implicit_step`` hook when present, else backward Euler."""
    hook = getattr(controller, "implicit_step", None)
    if callable(hook):
        return hook

    def backward_euler(t0: float, h: float, theta: float, z0: NDArray[np.float64],
                       plant0: PlantState, plant1: PlantState, pressure1: NDArray[np.float64]
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return implicit_step_backward_euler(controller, t0, h, z0, plant1)

    return backward_euler


def controller_step(controller: Controller, t0: float, h: float, theta: float,
                    z0: NDArray[np.float64], plant0: PlantState, plant1: PlantState,
                    pressure1: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                            NDArray[np.float64]]:
    """One implicit controller step: the hook when present, else backward Euler."""
    return implicit_stepper(controller)(t0, h, theta, z0, plant0, plant1, pressure1)


@dataclass(frozen=True, eq=False)
class Actuator:
    """Actuator (diffusion) dynamics dp/dt = C_h (p_inf - p), eq. (actdyn).

    ``step`` is exact for p_inf held constant over the step (the value at the end of the step
    in the implicit scheme): p1 = E p0 + (I - E) p_inf with E = expm(-C_h h), L-stable.
    """

    diffusion: NDArray[np.float64]

    def __post_init__(self) -> None:
        ch = np.atleast_2d(np.asarray(self.diffusion, dtype=float))
        if ch.ndim != 2 or ch.shape[0] != ch.shape[1]:
            raise ValueError(f"diffusion: expected a square q x q matrix, got {ch.shape}")
        object.__setattr__(self, "diffusion", ch)
        object.__setattr__(self, "_cache", {})

    @property
    def q(self) -> int:
        return self.diffusion.shape[0]

    def derivative(self, p: NDArray[np.float64], p_inf: NDArray[np.float64]
                   ) -> NDArray[np.float64]:
        """C_h (p_inf - p)."""
        return self.diffusion @ (np.asarray(p_inf) - np.asarray(p))

    def _matrices(self, h: float) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                           NDArray[np.float64]]:
        """(E, I - E, (I - E)^{-1}) for step h (cached per h; the inverse None for h = 0)."""
        cache = self._cache
        hit = cache.get(float(h))
        if hit is None:
            from scipy.linalg import expm

            E = expm(-self.diffusion * h)
            rest = np.eye(self.q) - E
            try:
                inv = np.linalg.inv(rest)
            except np.linalg.LinAlgError:
                inv = None
            hit = (E, rest, inv)
            if len(cache) > 16:
                cache.clear()
            cache[float(h)] = hit
        return hit

    def propagator(self, h: float) -> NDArray[np.float64]:
        """E = expm(-C_h h) (cached per h)."""
        return self._matrices(h)[0]

    def step(self, p0: NDArray[np.float64], p_inf: NDArray[np.float64], h: float
             ) -> NDArray[np.float64]:
        """p at t0 + h for constant p_inf over the step (exact)."""
        E, rest, _ = self._matrices(h)
        return E @ np.asarray(p0) + rest @ np.asarray(p_inf)

    def held_input(self, target0: NDArray[np.float64], target1: NDArray[np.float64],
                   h: float) -> NDArray[np.float64]:
        """The p_inf that, held over a step of h, carries p from ``target0`` to ``target1``.

        ``(I - E)^{-1} (target1 - E target0)``, E = expm(-C_h h): the exact sampled-data form of
        ``target + C_h^{-1} d(target)/dt`` (the nominal input of eq. pinfnom), so that with
        ``p0 = target0 + e0`` and ``p_inf = held_input + w`` the step gives
        ``p1 = target1 + E e0 + (I - E) w`` exactly: the error obeys the discrete form of
        dp~/dt = C_h (p~_inf - p~) whatever h is.
        """
        E, rest, inv = self._matrices(h)
        gap = np.asarray(target1) - E @ np.asarray(target0)
        return np.linalg.solve(rest, gap) if inv is None else inv @ gap


@dataclass(frozen=True, eq=False)
class IntegralAction:
    """Integral state d(xi)/dt = C_t (r3 - x3), eq. (integral), with C_t of eq. (Ct).

    ``step`` integrates r3 = rdot(t) g exactly (C_t (r(t1) - r(t0)) g) and x3 by the
    theta-average of the step.
    """

    output_matrix: NDArray[np.float64]

    @classmethod
    def from_relation_matrix(cls, relation_matrix: NDArray[np.float64]) -> IntegralAction:
        """C_t = (C_p^T C_p)^{-1} C_p^T, eq. (Ct)."""
        cp = np.asarray(relation_matrix, dtype=float)
        return cls(np.linalg.solve(cp.T @ cp, cp.T))

    def derivative(self, r3: NDArray[np.float64], x3: NDArray[np.float64]
                   ) -> NDArray[np.float64]:
        """C_t (r3 - x3)."""
        return self.output_matrix @ (np.asarray(r3) - np.asarray(x3))

    def step(self, xi0: NDArray[np.float64], r_increment: NDArray[np.float64],
             x3_theta: NDArray[np.float64], h: float) -> NDArray[np.float64]:
        """xi at t0 + h given the elements' reference increment (r(t1) - r(t0)) g and the
        step's average x3."""
        return np.asarray(xi0) + self.output_matrix @ (np.asarray(r_increment)
                                                       - h * np.asarray(x3_theta))
