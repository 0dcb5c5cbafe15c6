"""Stick/slip modes: the smooth vector field of one mode and the consistent mode set.

Each element is stuck (0) or slipping forward (+1) or backward (-1).  In a fixed mode the
set-valued friction of eq. (Fr) is resolved and eq. (original) becomes a smooth ODE:

* a slipping element i carries the kinetic friction F_i = s_i mu_i(delta_i) A_i sigma'_i(p)
  (eq. Coulomb) and d(delta_i)/dt = s_i v_i (= |v_i| inside the mode);
* a stuck element keeps v_i = 0, so with S the slipping and T the stuck set the accelerations
  solve M_SS a_S = f_S - F_S, a_T = 0, and the stuck forces follow from the rows T:
  r_T = f_T - M_TS a_S, where f = -K u - H v + f_ext(t) is the applied force (eq. Fe).

The mode is valid while every slipping velocity keeps its sign and every stuck force stays
below its static threshold F_s = mu_static(delta) A sigma'(p); the event functions of
``sim.events`` watch exactly these two conditions.

After an event the new mode set is decided for all elements at once by a box LCP
(``sim.mode_set.consistent_modes``).
"""

from __future__ import annotations

import ctypes
import functools
import inspect
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import cho_factor, cho_solve, cython_blas

from passivity_cert.model.friction import FrictionLaw
from sim.system import FrictionSystem

if TYPE_CHECKING:
    from sim.closed_loop import Controller

__all__ = [
    "ModeDynamics",
    "ModeLayout",
    "accepts_direction",
    "accepts_keyword",
    "has_switching_surfaces",
]

STUCK, FORWARD, BACKWARD = 0, 1, -1

THRESHOLD_SLACK = 1e-12
"""Relative slack of the stuck-force event: rounding at the verge of slip is not a crossing."""

_FD_STEP = float(np.sqrt(np.finfo(float).eps))
"""Relative finite-difference step of the switching-surface rates."""


def accepts_keyword(controller: Controller | None, name: str) -> bool:
    """Whether the controller's ``pressure`` and ``state_derivative`` take keyword ``name``."""
    if controller is None:
        return False
    try:
        return all(name in inspect.signature(method).parameters
                   for method in (controller.pressure, controller.state_derivative))
    except (TypeError, ValueError):
        return False


def accepts_direction(controller: Controller | None) -> bool:
    """Whether the controller's methods take the Filippov ``direction`` keyword."""
    return accepts_keyword(controller, "direction")


def has_switching_surfaces(controller: Controller | None) -> bool:
    """Whether the controller exposes ``switching_functions`` (``sim.closed_loop``)."""
    return controller is not None and callable(getattr(controller, "switching_functions",
                                                       None))


SYMV_MIN = 256
"""Slipping sets from this size on multiply a symmetric K_SS, H_SS by BLAS ``dsymv``, which
reads one triangle: the products are memory-bound, 1.6-1.8x faster than ``gemv`` at
ns = 1250-2500 on one thread; smaller ones by ``@`` (less call overhead)."""


@functools.cache
def _dsymv() -> Callable[..., None]:
    """BLAS ``dsymv`` (Fortran interface) from scipy's Cython BLAS exports."""
    capsule = cython_blas.__pyx_capi__["dsymv"]
    get_name = ctypes.pythonapi.PyCapsule_GetName
    get_name.restype, get_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    get_pointer = ctypes.pythonapi.PyCapsule_GetPointer
    get_pointer.restype = ctypes.c_void_p
    get_pointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
    pointer = get_pointer(capsule, get_name(capsule))
    return ctypes.CFUNCTYPE(None, ctypes.c_char_p, *[ctypes.c_void_p] * 9)(pointer)


def symmetric_matvec(a: NDArray, x: NDArray) -> NDArray:
    """``a @ x`` for a symmetric float64 matrix ``a`` by BLAS ``dsymv`` (one triangle read).

    ``a`` may be a view with unit column stride and any row stride (a leading block of a
    larger C-ordered matrix: BLAS's leading dimension); ``x`` a contiguous float64 vector.
    """
    if a.strides[1] != a.itemsize or a.dtype != np.float64 or not x.flags.c_contiguous:
        raise ValueError("symmetric_matvec: expected a float64 view with unit column stride "
                         "and a contiguous vector")
    y = np.empty(x.size)
    size = ctypes.c_int(x.size)
    lda = ctypes.c_int(max(a.strides[0] // a.itemsize, 1))
    one, alpha, beta = ctypes.c_int(1), ctypes.c_double(1.0), ctypes.c_double(0.0)
    address = ctypes.c_void_p
    _dsymv()(b"U", ctypes.byref(size), ctypes.byref(alpha), address(a.ctypes.data),
             ctypes.byref(lda), address(x.ctypes.data), ctypes.byref(one), ctypes.byref(beta),
             address(y.ctypes.data), ctypes.byref(one))
    return y


class ModeLayout:
    """K and H reordered with the slipping elements first, and the load of the stuck ones.

    For the mode with slipping set S and stuck set T the blocks K_SS, K_TS, H_SS, H_TS are
    views of the reordered copies (``blocks``; BLAS reads them in place), and ``frozen``
    holds -K_{:,T} u_T, the applied force of the frozen stuck displacements on every element
    (layout order).  A change of mode moves each element that changes between S and T by one
    row and column swap and updates ``frozen`` by one column, O(n) per element instead of the
    O(n^2) copies and products of the new blocks: an event that sticks one element of the
    n = 2500 fault costs O(n).

    One layout serves one mode at a time (``arrange``); a ``ModeDynamics`` built on it checks
    that it was not re-arranged for another mode since (``version``).

    Parameters
    ----------
    system : FrictionSystem
    u : (n,) displacements (those of the stuck elements are frozen in ``frozen``)
    """

    def __init__(self, system: FrictionSystem, u: NDArray) -> None:
        n = system.n
        self.order = np.arange(n)
        self.position = np.arange(n)
        self.stiffness = np.array(system.stiffness, dtype=float)
        self.viscosity = np.array(system.viscosity, dtype=float)
        self.symmetric = bool(np.array_equal(self.stiffness, self.stiffness.T)
                              and np.array_equal(self.viscosity, self.viscosity.T))
        # (2, n) sum_{j != i} |K_ij|, |H_ij| (element order): bounds of a stuck element's
        # force change per unit of slipping displacement and velocity
        self.coupling_bounds = np.array([np.abs(m).sum(axis=1) - np.abs(np.diag(m))
                                         for m in (self.stiffness, self.viscosity)])
        # the friction law's parameters per element, restricted to S or T by each mode
        self.friction_columns = system.friction.parameter_columns(n)
        self.frozen_u = np.array(u, dtype=float)  # 0 for the slipping elements
        self.frozen = -(self.stiffness @ self.frozen_u)
        self.ns = 0
        self.version = 0

    def arrange(self, modes: NDArray, u: NDArray) -> None:
        """Reorder for the mode ``modes`` (0 stuck) with displacements ``u``.

        Elements leaving the slipping set freeze at their ``u``; a stuck element whose ``u``
        differs from the frozen value (a new state) is re-frozen.  Bumps ``version`` when
        anything changed.
        """
        ns, order = self.ns, self.order
        slipping = np.asarray(modes) != STUCK
        was_s, was_t = order[:ns], order[ns:]
        leaving = was_s[~slipping[was_s]]
        entering = was_t[slipping[was_t]]
        staying = was_t[~slipping[was_t]]
        moved = staying[self.frozen_u[staying] != u[staying]]
        if not (leaving.size or entering.size or moved.size):
            return
        for j in moved:
            self._refreeze(int(j), float(u[j]))
        for j in leaving:
            self._refreeze(int(j), float(u[j]))
            self._swap(int(self.position[j]), self.ns - 1)
            self.ns -= 1
        for j in entering:
            self._refreeze(int(j), 0.0)
            self._swap(int(self.position[j]), self.ns)
            self.ns += 1
        self.version += 1

    def _refreeze(self, j: int, value: float) -> None:
        """Set element j's frozen displacement to ``value`` (0: not frozen) in ``frozen``."""
        at = self.position[j]
        # column j of K; for a symmetric K its row (contiguous, the same numbers)
        column = self.stiffness[at] if self.symmetric else self.stiffness[:, at]
        self.frozen -= column * (value - self.frozen_u[j])
        self.frozen_u[j] = value

    def _swap(self, a: int, b: int) -> None:
        """Exchange layout positions a and b (rows and columns of both matrices)."""
        if a == b:
            return
        pair, swapped = [a, b], [b, a]
        for matrix in (self.stiffness, self.viscosity):
            matrix[pair] = matrix[swapped]
            matrix[:, pair] = matrix[:, swapped]
        self.frozen[pair] = self.frozen[swapped]
        self.order[pair] = self.order[swapped]
        self.position[self.order[pair]] = pair

    def blocks(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Views (K_{:,S}, H_{:,S}, K_SS, H_SS), rows in layout order (S first, then T)."""
        ns = self.ns
        k_s, h_s = self.stiffness[:, :ns], self.viscosity[:, :ns]
        return k_s, h_s, k_s[:ns], h_s[:ns]

    def slipping_load(self, u_s: NDArray, v_s: NDArray) -> NDArray:
        """K_SS u_S + H_SS v_S (``symmetric_matvec`` for symmetric K and H from ``SYMV_MIN``
        slipping elements on: the right-hand side of every Radau stage)."""
        _, _, k_ss, h_ss = self.blocks()
        if self.symmetric and self.ns >= SYMV_MIN:
            return symmetric_matvec(k_ss, u_s) + symmetric_matvec(h_ss, v_s)
        return k_ss @ u_s + h_ss @ v_s


class ModeDynamics:
    """The smooth vector field of one stick/slip mode, on the reduced state of the mode.

    The full state is ``y = [delta (n), u (n), v (n), z (k)]`` with ``z`` the controller's
    states.  Inside a mode the stuck elements do not move (v_T = 0, u_T and delta_T frozen) and
    a slipping element's slip follows its displacement, delta_S = delta_S0 + s_S (u_S - u_S0)
    (d delta/dt = s v), so the ODE is integrated on ``x = [u_S, v_S, z]`` only (``reduce`` and
    ``full`` convert).

    The controller sees the Filippov selection ``direction`` of sign(v) (``sim.closed_loop``):
    s_i for slipping elements, the sign of the force r_i a stuck element carries (the way it
    would slip), fixed for the mode; a stuck force changing sign ends the mode (an event).

    A controller with ``switching_functions`` g (k,) also gets its own selection ``switches``
    (k,) of sign(g_j), held for the mode: +-1, or 0 on a sliding surface (the controller
    applies its Filippov equivalent value there).  The mode is valid while s_j g_j > 0 and,
    on a sliding surface, while the field still points into it from both sides
    (``sliding_margins``).

    Parameters
    ----------
    system : FrictionSystem
    modes : (n,) int
        0 stuck, +1 slipping forward, -1 slipping backward.
    y0 : (3n + k,) full state at the start of the mode (fixes the frozen components)
    controller : Controller or None
        Supplies the pressure p (which sets sigma' = sigma - C_p p) and dz/dt.
    t0 : time at the start of the mode
    switches : (k,) held signs of the controller's switching functions (None: sign(g) at
        the start, 0 read as +1)
    layout : ModeLayout or None
        The reordered matrices shared by the modes of one run (re-arranged here for this
        mode, O(n) per element that changed); None builds one (O(n^2)).
    applied : (n,) or None
        The applied force f = -K u - H v + f_ext(t0) at ``y0`` when the caller has it (the
        integrator does at an event): the mode's first right-hand side at ``y0`` takes its
        slipping rows instead of the products K_SS u_S, H_SS v_S (the same force, rounded
        differently).  Ignored when a stuck element of ``y0`` moves (the mode's start state
        sets its velocity to 0, so f is not the force there).
    """

    def __init__(self, system: FrictionSystem, modes: NDArray, y0: NDArray,
                 controller: Controller | None = None, t0: float = 0.0,
                 switches: ArrayLike | None = None, layout: ModeLayout | None = None,
                 applied: ArrayLike | None = None) -> None:
        n = system.n
        self.system = system
        self.controller = controller
        self.modes = np.asarray(modes, dtype=np.int8).copy()
        self.sign = self.modes.astype(float)
        self.k = 0 if controller is None else int(controller.n_states)
        self.size = 3 * n + self.k
        self.base = np.array(y0, dtype=float)
        self.layout = ModeLayout(system, self.base[n:2 * n]) if layout is None else layout
        self.layout.arrange(self.modes, self.base[n:2 * n])
        self._version = self.layout.version
        self.ns = self.layout.ns
        # both in layout order: the reduced state [u_S, v_S, z] follows it
        self._order = self.layout.order.copy()
        self.slipping, self.stuck = self._order[:self.ns], self._order[self.ns:]
        S, T = self.slipping, self.stuck
        mass = system.mass
        self.base[2 * n + T] = 0.0
        if system.mass_is_diagonal:
            # M_SS^{-1} is a vector and M_TS = 0: no factorisation, no coupling of the stuck
            # forces (the fault's M = rho L_y I); O(n) per mode instead of O(n^3)
            self.minv_s: NDArray | None = 1.0 / np.diag(mass)[S]
            self.minv_ss = None
            self.coupling = None
        else:
            self.minv_s = None
            if S.size:
                self.minv_ss = cho_solve(cho_factor(mass[np.ix_(S, S)]), np.eye(S.size))
            else:
                self.minv_ss = np.zeros((0, 0))
            # r_T = f_T - P (f_S - F_S) with P = M_TS M_SS^{-1}
            self.coupling = mass[np.ix_(T, S)] @ self.minv_ss
        self.all_stuck = S.size == 0
        self._stress_s: NDArray | None = None
        self._laws: dict[bool, FrictionLaw] = {}
        self._threshold_t: NDArray | None = None
        # the last internal force -K_ST u_T - K_SS u_S - H_SS v_S of the slipping elements
        # and its (u_S, v_S): Radau's right-hand side at the end of a step is evaluated at
        # the state whose applied force the integrator asks for next (``applied``), which
        # then reuses the products instead of repeating them; ``applied`` at y0 seeds it
        self._last_internal: tuple[NDArray, NDArray, NDArray] | None = None
        if applied is not None and S.size and not np.any(np.asarray(y0)[2 * n + T]):
            f_s = np.asarray(applied, dtype=float)[S]
            if system.external_force is not None:
                f_s = f_s - system.external(t0)[S]
            self._last_internal = (self.base[n + S], self.base[2 * n + S], f_s)
        self.rhs_evals = 0
        self.uses_direction = accepts_direction(controller)
        self.direction = np.where(self.modes != STUCK, self.sign, 1.0)
        self.has_surfaces = has_switching_surfaces(controller)
        self.uses_switches = self.has_surfaces and accepts_keyword(controller, "switches")
        self.switches = np.zeros(0)
        self._siblings: dict[tuple[int, int], ModeDynamics] = {}
        if self.has_surfaces:
            if switches is None:
                g = self.switching_values(t0, self.base)[0]
                switches = np.where(g < 0, -1.0, 1.0)
            self.switches = np.array(switches, dtype=float).reshape(-1)
        if self.uses_direction and T.size:
            for _ in range(2):  # the stuck forces depend on p, which depends on direction
                friction = self.forces(t0, self.base)[0][0]
                self.direction[T] = np.where(friction[T] < 0, -1.0, 1.0)

    # --------------------------------------------------------------- layout
    def split(self, y: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """(delta, u, v, z) views of a full state ``y`` (or of rows of a (m, size) array)."""
        n = self.system.n
        return y[..., :n], y[..., n:2 * n], y[..., 2 * n:3 * n], y[..., 3 * n:]

    def reduce(self, y: NDArray) -> NDArray:
        """The reduced state [u_S, v_S, z] of a full state."""
        n, S = self.system.n, self.slipping
        return np.concatenate([y[n + S], y[2 * n + S], y[3 * n:]])

    def full(self, x: NDArray) -> NDArray:
        """Full state(s) from reduced state(s) ``x`` ((r,) or (r, m) columns, as dense output)."""
        n, S, ns = self.system.n, self.slipping, self.ns
        x = np.asarray(x, dtype=float)
        cols = x.ndim == 2
        X = x.T if cols else x[None, :]
        Y = np.repeat(self.base[None, :], X.shape[0], axis=0)
        u_s = X[:, :ns]
        # d(delta)/dt = |v| >= 0: a slipping velocity that reverses within the velocity
        # tolerance (before the reversal is an event) must not give back slip
        Y[:, S] = self.base[S] + np.maximum(self.sign[S] * (u_s - self.base[n + S]), 0.0)
        Y[:, n + S] = u_s
        Y[:, 2 * n + S] = X[:, ns:2 * ns]
        Y[:, 3 * n:] = X[:, 2 * ns:]
        return Y if cols else Y[0]

    def reduced_atol(self, atol: NDArray) -> NDArray:
        """Per-component absolute tolerance (full layout) restricted to the reduced state."""
        n, S = self.system.n, self.slipping
        return np.concatenate([atol[n + S], atol[2 * n + S], atol[3 * n:]])

    def _ctrl_kw(self) -> dict:
        kw = {"direction": self.direction} if self.uses_direction else {}
        if self.uses_switches:
            kw["switches"] = self.switches
        return kw

    def pressure(self, t: float, y: NDArray) -> NDArray | None:
        """Fault pressure p (q,) from the controller at a full state (None without one)."""
        if self.controller is None:
            return None
        delta, u, v, z = self.split(y)
        return np.asarray(self.controller.pressure(t, delta, u, v, z, **self._ctrl_kw()),
                          dtype=float)

    def state_derivative(self, t: float, y: NDArray) -> NDArray:
        """dz/dt of the controller at a full state."""
        delta, u, v, z = self.split(y)
        return np.asarray(self.controller.state_derivative(t, delta, u, v, z,
                                                           **self._ctrl_kw()), dtype=float)

    # ------------------------------------------------------------ dynamics
    def apply_minv(self, x: NDArray) -> NDArray:
        """M_SS^{-1} x for x of shape (ns,) or (ns, m)."""
        if self.minv_s is not None:
            return self.minv_s * x if x.ndim == 1 else self.minv_s[:, None] * x
        return self.minv_ss @ x

    def _check_layout(self) -> None:
        """Raise if the layout was re-arranged for another mode since this one was built."""
        if self.layout.version != self._version:
            raise RuntimeError("the mode layout was re-arranged for another mode since this "
                               "ModeDynamics was built")

    def _blocks(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """The layout's views (K_{:,S}, H_{:,S}, K_SS, H_SS), checked to be this mode's."""
        self._check_layout()
        return self.layout.blocks()

    def stiffness_ss(self) -> NDArray:
        """K_SS (a read-only use view of the layout, rows and columns in S order)."""
        return self._blocks()[2]

    def viscosity_ss(self) -> NDArray:
        """H_SS (a read-only use view of the layout, rows and columns in S order)."""
        return self._blocks()[3]

    def _slipping_applied(self, t: float, u_s: NDArray, v_s: NDArray) -> NDArray:
        """The applied force f_S = -K_ST u_T - K_SS u_S - H_SS v_S + f_ext,S(t) (ns,)."""
        f = self._slipping_internal(u_s, v_s)
        if self.system.external_force is not None:
            f = f + self.system.external(t)[self.slipping]
        return f

    def _slipping_internal(self, u_s: NDArray, v_s: NDArray) -> NDArray:
        """-K_ST u_T - (``ModeLayout.slipping_load``), reused when (u_S, v_S) equal the last
        call's (or the seed's: ``applied`` at the start state)."""
        self._check_layout()
        last = self._last_internal
        if last is not None and np.array_equal(last[0], u_s) and np.array_equal(last[1], v_s):
            return last[2]
        f = self.layout.frozen[:self.ns] - self.layout.slipping_load(u_s, v_s)
        self._last_internal = (np.array(u_s), np.array(v_s), f)
        return f

    def slipping_force(self, t: float, y: NDArray) -> tuple[NDArray, NDArray | None]:
        """(f_S - F_S, p): net force on the slipping elements at a full state."""
        system, S, n = self.system, self.slipping, self.system.n
        p = self.pressure(t, y)
        f = self._slipping_applied(t, y[n + S], y[2 * n + S])
        stress = system.effective_stress(p)[S]
        kinetic = system.friction.mu(y[:n])[S] * system.area[S] * stress
        return f - self.sign[S] * kinetic, p

    def rhs(self, t: float, x: NDArray) -> NDArray:
        """dx/dt of the reduced state in this mode."""
        self.rhs_evals += 1
        ns = self.ns
        if self.controller is None:
            return self._plant_rhs(t, x)
        y = self.full(x)
        net, _ = self.slipping_force(t, y)
        out = np.empty_like(x)
        out[:ns] = x[ns:2 * ns]
        out[ns:2 * ns] = self.apply_minv(net)
        if self.k:
            out[2 * ns:] = self.state_derivative(t, y)
        return out

    def _plant_rhs(self, t: float, x: NDArray) -> NDArray:
        """``rhs`` without a controller (zero pressure): the same arithmetic without the full
        state."""
        system, S, ns, n = self.system, self.slipping, self.ns, self.system.n
        u_s, v_s = x[:ns], x[ns:2 * ns]
        delta_s = self.base[S] + np.maximum(self.sign[S] * (u_s - self.base[n + S]), 0.0)
        f = self._slipping_applied(t, u_s, v_s)
        stress = self._free_stress
        kinetic = self.slipping_law.mu(delta_s) * system.area[S] * stress
        out = np.empty_like(x)
        out[:ns] = v_s
        out[ns:2 * ns] = self.apply_minv(f - self.sign[S] * kinetic)
        return out

    def applied(self, ts: ArrayLike, Y: NDArray) -> NDArray:
        """The applied force f = -K u - H v + f_ext(t) (m, n) at full states ``Y`` (m, size)
        of this mode: the frozen load of the stuck elements plus the slipping columns, an
        (m x ns) x (ns x n) product instead of (m x n) x (n x n) (the rows S of one state by
        ``ModeLayout.slipping_load``)."""
        n, S, ns = self.system.n, self.slipping, self.ns
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        Y = np.atleast_2d(Y)
        k_s, h_s, _, _ = self._blocks()
        u_s, v_s = Y[:, n + S], Y[:, 2 * n + S]
        f = np.empty((Y.shape[0], n))
        f[:, self.stuck] = (self.layout.frozen[ns:] - u_s @ k_s[ns:].T - v_s @ h_s[ns:].T)
        if Y.shape[0] == 1:
            f[0, S] = self._slipping_internal(u_s[0], v_s[0])
        else:
            f[:, S] = self.layout.frozen[:ns] - u_s @ k_s[:ns].T - v_s @ h_s[:ns].T
        if self.system.external_force is not None:
            f += np.array([self.system.external(t) for t in ts])
        return f

    def crossing_candidates(self, margins: NDArray, force: NDArray, Q: NDArray) -> NDArray:
        """The stuck elements whose threshold may be crossed within a step (element indices).

        ``margins`` (n,) are the stuck margins F_s,i (1 + slack) - |f_i| and ``force`` (n,)
        the applied force at the step start, ``Q`` the step's dense-output coefficients of
        the reduced state.  Without a controller or an external force the thresholds of the
        stuck elements are constant in the mode and f_i changes only through u_S, v_S, by at
        most sum_{j != i} |K_ij| max_S |du_j| + sum_{j != i} |H_ij| max_S |dv_j| with
        |du_j| <= sum_k |Q_jk| over the step (``ModeLayout.coupling_bounds``): the elements
        with a larger margin cannot cross and need no force evaluation.  With a controller or
        an external force (thresholds or forces that change otherwise), every stuck element.
        """
        T, ns = self.stuck, self.ns
        if self.controller is not None or self.system.external_force is not None:
            return T
        du = np.abs(Q[:ns]).sum(axis=1).max(initial=0.0)
        dv = np.abs(Q[ns:2 * ns]).sum(axis=1).max(initial=0.0)
        bound = self.layout.coupling_bounds[0, T] * du + self.layout.coupling_bounds[1, T] * dv
        # rounding of the force evaluation (relative 1e-9 of the terms, far above eps)
        bound = bound * (1.0 + 1e-6) + 1e-9 * (np.abs(force[T]) + bound)
        return T[margins[T] <= bound]

    def force_cubic(self, force: NDArray, t_old: float, Q: NDArray,
                    rows: NDArray) -> NDArray:
        """The applied force along a cubic dense output of the reduced state, in closed form.

        ``x(s) = x(0) + Q [s, s^2, s^3]`` (Radau's dense output, s in [0, 1]) makes the
        applied force a cubic in s too: f(s) = c_0 + c_1 s + c_2 s^2 + c_3 s^3 + f_ext(t),
        with c_0 = f(0) - f_ext(t_old) from ``force`` (the applied force at the step start,
        (n,)) and c_1..c_3 from one (r x ns) x (ns x 3) product of K and of H for the r
        elements ``rows`` (all of them when the mass couples the stuck forces to the slipping
        ones); f then costs O(r) at any number of points (the event function at the samples,
        ``brentq`` on a stuck element).

        Returns
        -------
        coefficients : (4, n) c_0..c_3 of f - f_ext, element order, NaN outside ``rows``
        """
        n, ns = self.system.n, self.ns
        self._check_layout()
        rows = np.arange(n) if self.coupling is not None else rows
        at = self.layout.position[rows]
        coefficients = np.full((4, n), np.nan)
        coefficients[:, rows] = 0.0
        coefficients[0, rows] = force[rows]
        if self.system.external_force is not None:
            coefficients[0, rows] -= self.system.external(t_old)[rows]
        if ns:
            k_rows = self.layout.stiffness[at, :ns]
            h_rows = self.layout.viscosity[at, :ns]
            coefficients[1:, rows] = -(k_rows @ Q[:ns]).T - (h_rows @ Q[ns:2 * ns]).T
        return coefficients

    def viscous_force(self, v_s: NDArray) -> NDArray:
        """(H v)_S (m, ns) for slipping velocities ``v_s`` (m, ns) (v_T = 0)."""
        _, _, _, h_ss = self._blocks()
        if self.layout.symmetric and self.ns >= SYMV_MIN:
            return np.array([symmetric_matvec(h_ss, np.ascontiguousarray(v)) for v in v_s])
        return v_s @ h_ss.T

    @property
    def slipping_law(self) -> FrictionLaw:
        """The friction law on the slipping elements only (its parameters at S): mu of the
        slipping elements elementwise as ``system.friction.mu(delta)[S]``, in O(ns)."""
        return self._law_on(slipping=True)

    @property
    def stuck_law(self) -> FrictionLaw:
        """The friction law on the stuck elements only (its parameters at T)."""
        return self._law_on(slipping=False)

    def _law_on(self, slipping: bool) -> FrictionLaw:
        if slipping not in self._laws:
            index = self.slipping if slipping else self.stuck
            self._laws[slipping] = type(self.system.friction)(**{
                k: np.array(v[index]) for k, v in self.layout.friction_columns.items()})
        return self._laws[slipping]

    @property
    def _free_stress(self) -> NDArray:
        """sigma' of the slipping elements at zero pressure (no controller)."""
        if self._stress_s is None:
            self._stress_s = self.system.effective_stress(None)[self.slipping]
        return self._stress_s

    def forces(self, ts: ArrayLike, Y: NDArray, applied: NDArray | None = None
               ) -> tuple[NDArray, NDArray, NDArray | None]:
        """Friction forces, static thresholds and pressures at full states ``Y`` (m, size).

        Slipping elements carry the kinetic friction with their sign, stuck elements the force
        r_T = f_T - M_TS M_SS^{-1} (f_S - F_S) that keeps them stuck (the mode is valid while
        |r_T| < F_s).  Returns (m, n), (m, n) and (m, q) arrays (pressure None without a
        controller); ``ts`` are the m times.  ``applied`` (m, n) is the applied force f at
        the states when the caller has it (e.g. from ``force_cubic``), else ``applied``
        computes it.
        """
        system, S, T = self.system, self.slipping, self.stuck
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        Y = np.atleast_2d(Y)
        delta = Y[:, :system.n]
        f = self.applied(ts, Y) if applied is None else applied
        strength, P = self._strength(ts, Y)
        kinetic = self._slipping_kinetic(Y, strength)
        friction = np.empty_like(f)
        friction[:, S] = kinetic
        friction[:, T] = self._stuck_friction(f, kinetic)
        return friction, system.friction.mu_static(delta) * strength, P

    def _slipping_kinetic(self, Y: NDArray, strength: NDArray) -> NDArray:
        """The kinetic friction s_S mu(delta_S) A_S sigma'_S (m, ns) at full states ``Y``
        (m, size), ``strength`` = A sigma' ((n,) or (m, n))."""
        S = self.slipping
        return self.sign[S] * self.slipping_law.mu(Y[:, S]) * strength[..., S]

    def _stuck_threshold(self) -> NDArray:
        """F_s of the stuck elements (nt,) at their frozen slip and zero pressure."""
        if self._threshold_t is None:
            T = self.stuck
            strength = self._strength(np.zeros(1), self.base[None, :])[0]
            self._threshold_t = self.stuck_law.mu_static(self.base[T]) * strength[T]
        return self._threshold_t

    def _stuck_friction(self, f: NDArray, kinetic: NDArray | None) -> NDArray:
        """r_T = f_T - M_TS M_SS^{-1} (f_S - F_S) (m, nt) from the applied force ``f`` (m, n)
        and the slipping friction F_S (``_slipping_kinetic``; not needed, None, without
        mass coupling)."""
        T = self.stuck
        if self.coupling is None:
            return f[:, T]
        return f[:, T] - (f[:, self.slipping] - kinetic) @ self.coupling.T

    def _strength(self, ts: NDArray, Y: NDArray) -> tuple[NDArray, NDArray | None]:
        """(A sigma'(p) (m, n), pressures (m, q)) at full states ``Y`` (m, size); without a
        controller ((n,), None): sigma' does not change."""
        system = self.system
        if self.controller is None:
            return system.area * system.effective_stress(None), None
        P = np.array([self.pressure(t, yk) for t, yk in zip(ts, Y, strict=True)])
        return system.area * np.array([system.effective_stress(p) for p in P]), P

    def slipping_friction(self, ts: ArrayLike, Y: NDArray) -> tuple[NDArray, NDArray | None]:
        """The friction forces of the slipping elements (m, ns) and the pressures (m, q) or
        None at full states ``Y`` (m, size): ``forces`` without the stuck forces (no n x n
        products; the stuck elements do no work)."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        Y = np.atleast_2d(Y)
        strength, P = self._strength(ts, Y)
        return self._slipping_kinetic(Y, strength), P

    def event_values(self, ts: ArrayLike, Y: NDArray,
                     applied: NDArray | None = None) -> NDArray:
        """Vectorised event function (m, 2n + k) at full states ``Y`` (m, size), > 0 if valid.

        Columns 0..n-1: s_i v_i for slipping elements (crosses zero when the velocity does),
        F_s,i - |r_i| for stuck ones (crosses zero when the stuck force reaches the static
        threshold).  Columns n..2n-1: the controller's Filippov direction surfaces,
        direction_i r_i for the stuck elements when the controller uses the Filippov
        direction (its sign() terms switch where a stuck force changes sign), +inf otherwise.
        Columns 2n..2n+k-1: the controller's switching surfaces, s_j g_j for a held sign
        s_j = +-1, the sliding margin (``sliding_margins``) where s_j = 0.  ``applied``: the
        applied force (m, n) at the states if known (``forces``).
        """
        n = self.system.n
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        Y = np.atleast_2d(Y)
        S, T = self.slipping, self.stuck
        f = self.applied(ts, Y) if applied is None else applied
        strength, _ = self._strength(ts, Y)
        # the columns of ``forces`` that matter: the stuck forces and their thresholds
        friction = self._stuck_friction(f, None if self.coupling is None
                                        else self._slipping_kinetic(Y, strength))
        if self.controller is None and np.array_equal(Y[:, T], np.broadcast_to(
                self.base[T], (Y.shape[0], T.size))):
            # the states of this mode (the stuck slips frozen) at zero pressure: the
            # thresholds of the stuck elements are the mode's constants
            threshold = self._stuck_threshold()
        else:
            threshold = self.stuck_law.mu_static(Y[:, T]) * strength[..., T]
        g = np.full((Y.shape[0], 2 * n + self.switches.size), np.inf)
        g[:, T] = threshold * (1.0 + THRESHOLD_SLACK) - np.abs(friction)
        g[:, S] = self.sign[S] * Y[:, 2 * n + S]
        if self.uses_direction:
            g[:, n + T] = self.direction[T] * friction
        if self.switches.size:
            g[:, 2 * n:] = self.switching_values(ts, Y) * self.switches
            for j in np.flatnonzero(self.switches == 0):
                g[:, 2 * n + j] = [self.sliding_margin(tk, yk, j)
                                   for tk, yk in zip(ts, Y, strict=True)]
        return g

    def event_value(self, t: float, y: NDArray, i: int,
                    applied: NDArray | None = None) -> float:
        """Column i of ``event_values`` at one full state ``y``.

        A stuck element's threshold margin (or direction surface) in a mode without stuck-force
        coupling (diagonal M) needs only its own applied force: entry j of ``applied`` (n,),
        the applied force at the state when the caller has it (``force_cubic``: O(1)), else
        one row of K and of H (O(n)), instead of the products of ``event_values`` (``brentq``
        calls this tens of times per located event).
        """
        n, system = self.system.n, self.system
        j = i - n if i >= n else i
        y = np.asarray(y, dtype=float).reshape(-1)
        if (self.coupling is not None or i >= 2 * n or self.modes[j] != STUCK
                or (i >= n and not self.uses_direction)):
            return float(self.event_values(t, y, None if applied is None
                                           else applied[None, :])[0, i])
        if applied is not None:
            force = float(applied[j])
        else:
            force = -(system.stiffness[j] @ y[n:2 * n]) - system.viscosity[j] @ y[2 * n:3 * n]
            if system.external_force is not None:
                force += system.external(t)[j]
        if i >= n:
            return float(self.direction[j] * force)
        strength = np.atleast_2d(self._strength(np.array([t]), y[None, :])[0])[0, j]
        threshold = system.friction.mu_static(y[:n])[j] * strength
        return float(threshold * (1.0 + THRESHOLD_SLACK) - abs(force))

    # ------------------------------------------------- switching surfaces
    def switching_values(self, ts: ArrayLike, Y: NDArray) -> NDArray:
        """The controller's switching functions g (m, k) at full states ``Y`` (m, size)."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        Y = np.atleast_2d(Y)
        rows = [np.asarray(self.controller.switching_functions(t, *self.split(yk)),
                           dtype=float).reshape(-1) for t, yk in zip(ts, Y, strict=True)]
        return np.array(rows).reshape(len(rows), -1)

    def sibling(self, j: int, selection: int, t: float) -> ModeDynamics:
        """The same mode with the sign of switching function j held at ``selection``."""
        key = (int(j), int(selection))
        hit = self._siblings.get(key)
        if hit is None:
            switches = self.switches.copy()
            switches[j] = selection
            hit = ModeDynamics(self.system, self.modes, self.base, self.controller, t,
                               switches=switches, layout=self.layout)
            hit.direction = self.direction
            self._siblings[key] = hit
        return hit

    def surface_rate(self, t: float, y: NDArray, j: int) -> float:
        """dg_j/dt along this mode's field at a full state (finite differences).

        The partial time derivative by a central difference in t, the rest by a forward
        difference along the field dy/dt (the reduced state mapped affinely to the full one).
        """
        g0 = self.switching_values(t, y)[0, j]
        ht = _FD_STEP * max(1.0, abs(t))
        dgdt = (self.switching_values(t + ht, y)[0, j]
                - self.switching_values(t - ht, y)[0, j]) / (2.0 * ht)
        x = self.reduce(y)
        xdot = self.rhs(t, x)
        scale = np.max(np.abs(xdot) / (np.abs(x) + 1e-6), initial=0.0)
        if scale == 0.0:
            return float(dgdt)
        eps = _FD_STEP / scale
        return float(dgdt + (self.switching_values(t, self.full(x + eps * xdot))[0, j]
                             - g0) / eps)

    def surface_rates(self, t: float, y: NDArray, j: int) -> tuple[float, float]:
        """(dg_j/dt with sign(g_j) held at +1, the same at -1) at a full state."""
        return (self.sibling(j, 1, t).surface_rate(t, y, j),
                self.sibling(j, -1, t).surface_rate(t, y, j))

    def sliding_margin(self, t: float, y: NDArray, j: int) -> float:
        """Positive while the field points into surface j from both sides (Filippov sliding).

        min(-dg/dt|_{+1}, dg/dt|_{-1}); a controller may supply its own (cheaper or exact)
        ``sliding_margins(t, slip, u, v, z, switches)`` (k,), used when present.
        """
        hook = getattr(self.controller, "sliding_margins", None)
        if callable(hook):
            return float(np.asarray(hook(t, *self.split(y), self.switches), dtype=float)[j])
        plus, minus = self.surface_rates(t, y, j)
        return min(-plus, minus)


