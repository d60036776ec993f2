"""Linearization of the coupled (UVLM + beam) step about an equilibrium, frozen-wake assumption.

The nonlinear :func:`~jaxsharp.coupled.coupled_step` is an explicit map ``x+ = f(x, u)`` of the
coupled state (the beam's Newmark step is implicit inside it, but its solution is a function of
the state at ``t`` and is differentiated by the implicit function theorem). With the wake
geometry frozen at the equilibrium (:class:`~jaxsharp.uvlm.FrozenWake`: wake vertices fixed
but the first row, which stays on the moving trailing edge; circulations convect row by row)
the linear state is (Eq. 16 of the seed, clamped wing)::

    x = [q, q_dot, q_ddot (free nodes, n_free x 6 each),
         gamma, gamma_dot (bound rings, M x N per surface), gamma_wake (M_wake x N per surface),
         controls (c,: the deflections at t, whose rate over a step moves the lattice)]

Clamped nodes, wake vertex positions and velocities and time are not states: they are held at
their equilibrium values (for a clamped model they never change, nor do the rigid-body
velocities and attitude).

Free-flying models (``model.free_flying``, e.g. :func:`jaxsharp.cases.hale`) add the rigid body
(the full state of Eq. 16 of the seed)::

    v_a, w_a (3,): velocity (m/s) and angular velocity (rad/s) of A, in A;
    v_a_dot, w_a_dot (3,): their rates; euler (3,): attitude (roll, pitch, yaw) (rad)

and the free nodes are all but the reference node (clamped to A). The attitude is carried as
Euler angles (``quat_ga = euler_to_quat(euler)``; its residual is ``euler+ -
euler_angles(quat_ga_step(...))``, the Newmark quaternion update), so it has three entries and no
unit-norm constraint; pitch = +-90 deg is singular. ``position_g`` is not a state: it is held at
its equilibrium value, which changes nothing in uniform air without a gust. Gravity rotates with
the attitude; the air seen by the lattice moves with ``u_inf_a - v_a - w_a x r``.

Inputs ``u = [controls (c,) at t + dt, thrust (p,)]``; outputs ``tip_deflection`` (m, z of the
tip node above its reference), ``tip_twist`` (rad, rotation parameter psi_y of the tip node) and
``root_bending_moment`` (N m, internal moment about y_b of the root element), plus, in free
flight, ``v_a`` (3,) m/s, ``w_a`` (3,) rad/s (pitch rate ``w_a[1]``) and ``euler`` (3,) rad; all
deviations from the operating point.

The matrices are ``jax.jacfwd`` of the step in blocks (beam states / aerodynamic states /
inputs): a tangent of the aerodynamic states leaves the lattice geometry unchanged, so the
Biot-Savart geometry derivatives are only computed for the beam columns (a few hundred), not
for the thousands of wake columns. The result is a :class:`DescriptorStateSpace` with ``E = I``
identical to :func:`linearize_step` of the same map (tested).

:func:`linearize_coupled` is the traced core on explicit arguments (model, state, ``dt``,
settings, free stream); :func:`~jaxsharp.linear.linearize_system` its jitted entry on a
:class:`~jaxsharp.coupled.CoupledSystem` and a :class:`~jaxsharp.coupled.SystemState`, which
:func:`linearize_clamped_wing` and the trimmed-aircraft recipes call.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..beam import element_strains, reference_state
from ..coupled import (
    CoupledState,
    coupled_initial_state,
    coupled_step,
    flow_conditions,
    predict_state,
    wing_monitor_nodes,
)
from ..rigid import euler_angles, quat_ga_step
from ..rotation import euler_to_quat
from ._names import make_layout
from ._statespace import DescriptorStateSpace

__all__ = ["linearize_coupled", "coupled_residual", "coupled_state_vector",
           "coupled_equilibrium", "linearize_clamped_wing", "equilibrium_residual",
           "gust_input_names", "coupled_outputs"]


def free_nodes(model) -> np.ndarray:
    """Nodes whose DOFs are states of the linear model (``q[node, dof]``): all but the clamped
    ones (the reference node in free flight, which is clamped to A)."""
    if model.free_flying:
        clamped = {int(model.reference_node)}
    else:
        clamped = set(np.asarray(model.beam.clamped_nodes).tolist())
    return np.array([i for i in range(model.beam.n_nodes) if i not in clamped], int)


_free_nodes = free_nodes


def _surface_keys(model) -> list[str]:
    names = [s.name for s in model.surfaces]
    return [n if names.count(n) == 1 else f"{n}{i}" for i, n in enumerate(names)]


def coupled_state_vector(model, state: CoupledState) -> dict:
    """The linear state pytree of a :class:`~jaxsharp.coupled.CoupledState` (module docstring):
    ``{'q', 'q_dot', 'q_ddot'}`` (n_free, 6) on the free nodes, ``{'gamma', 'gamma_dot',
    'gamma_wake'}`` dicts over surfaces, ``'controls'`` (c,); in free flight also ``'v_a',
    'w_a', 'v_a_dot', 'w_a_dot'`` (3,) and ``'euler'`` (3,) = ``euler_angles(quat_ga)``."""
    free = _free_nodes(model)
    keys = _surface_keys(model)
    b, a = state.beam, state.aero
    x = {"q": b.q[free], "q_dot": b.q_dot[free], "q_ddot": b.q_ddot[free],
         "gamma": dict(zip(keys, a.circulation, strict=True)),
         "gamma_dot": dict(zip(keys, a.circulation_dot, strict=True)),
         "gamma_wake": dict(zip(keys, a.wake_circulation, strict=True)),
         "controls": state.controls}
    if model.free_flying:
        x.update({"v_a": b.v_a, "w_a": b.w_a, "v_a_dot": b.v_a_dot, "w_a_dot": b.w_a_dot,
                  "euler": euler_angles(b.quat_ga)})
    return x


def _to_coupled(model, x: dict, state_eq: CoupledState) -> CoupledState:
    free = _free_nodes(model)
    keys = _surface_keys(model)
    b = state_eq.beam
    beam = eqx.tree_at(lambda s: (s.q, s.q_dot, s.q_ddot), b,
                       (b.q.at[free].set(x["q"]), b.q_dot.at[free].set(x["q_dot"]),
                        b.q_ddot.at[free].set(x["q_ddot"])))
    if model.free_flying:  # position_g stays at state_eq's
        beam = eqx.tree_at(lambda s: (s.v_a, s.w_a, s.v_a_dot, s.w_a_dot, s.quat_ga), beam,
                           (x["v_a"], x["w_a"], x["v_a_dot"], x["w_a_dot"],
                            euler_to_quat(x["euler"])))
    aero = eqx.tree_at(lambda s: (s.circulation, s.circulation_dot, s.wake_circulation),
                       state_eq.aero,
                       (tuple(x["gamma"][k] for k in keys), tuple(x["gamma_dot"][k] for k in keys),
                        tuple(x["gamma_wake"][k] for k in keys)))
    return CoupledState(beam, aero, x["controls"])


def _state_names(model, x: dict) -> list[str]:
    """Names of the flat state: beam entries by node number (``q[node,dof]``)."""
    free = _free_nodes(model)
    names = list(make_layout(x, "x").names)
    out = []
    for n in names:
        head = n.split("[")[0]
        if head in ("q", "q_dot", "q_ddot"):
            i, j = n[len(head) + 1:-1].split(",")
            n = f"{head}[{int(free[int(i)])},{j}]"
        out.append(n)
    return out


def coupled_outputs(model, state_eq: CoupledState, *, internal_loads: bool = False):
    """The outputs function ``h(x, u)`` of :func:`linearize_coupled` on the linear state pytree:
    ``tip_deflection`` (m, z of the tip node above its reference), ``tip_twist`` (rad),
    ``root_bending_moment`` (N m, about y_b of the root element); in free flight ``v_a`` (m/s),
    ``w_a`` (rad/s; pitch rate ``w_a[1]``), ``euler`` (rad). ``internal_loads``: also
    ``internal_loads_b`` (n_elements, 6), every element's internal forces (N) and moments
    (N m) in its B frame, ``stiffness @ strain`` (the load distribution of a gust-loads
    envelope)."""
    tip, root_element = wing_monitor_nodes(model)
    free = _free_nodes(model)
    ref = reference_state(model.beam)

    def outputs(x, u):
        q = state_eq.beam.q.at[free].set(x["q"])
        strains = element_strains(model.beam, q)
        loads_b = jnp.einsum("eij,ej->ei", model.beam.stiffness, strains)
        y = {"tip_deflection": q[tip, 2] - ref[tip, 2], "tip_twist": q[tip, 4],
             "root_bending_moment": loads_b[root_element, 4]}
        if internal_loads:
            y["internal_loads_b"] = loads_b
        if model.free_flying:
            y.update({"v_a": x["v_a"], "w_a": x["w_a"], "euler": x["euler"]})
        return y

    return outputs



_JVP_CHUNK = 48  # tangent columns per batch: bounds memory (wake-wash tangents ~ T x S x chunk)


def _jacfwd_chunked(fn, v0, chunk: int = _JVP_CHUNK):
    """``jax.jacfwd(fn)(v0)`` with the columns computed ``chunk`` at a time (``lax.map`` over
    batches of the ``jax.linearize`` tangent map), so memory does not grow with the number of
    columns (a full ``jacfwd`` of a thousand wake columns needs tens of GB)."""
    n = v0.shape[0]
    _, f_jvp = jax.linearize(fn, v0)
    n_chunks = -(-n // chunk)
    basis = jnp.eye(n_chunks * chunk, n, dtype=v0.dtype).reshape(n_chunks, chunk, n)
    cols = jax.lax.map(jax.vmap(f_jvp), basis)  # (n_chunks, chunk, m)
    return cols.reshape(n_chunks * chunk, -1)[:n].T


def _blocked_jacobian(fn, tree, keys_a, keys_b):
    """``d fn / d tree`` (flat rows x flat columns in ``make_layout(tree)`` order) by two
    forward-mode Jacobians over the sub-dicts ``keys_a`` and ``keys_b``: a tangent of one block
    leaves the other's dependencies (e.g. the lattice geometry) symbolically zero."""
    full = make_layout(tree, "x")
    ta, tb = {k: tree[k] for k in keys_a}, {k: tree[k] for k in keys_b}
    la, lb = make_layout(ta, "a"), make_layout(tb, "b")
    ja = _jacfwd_chunked(lambda v: fn({**la.unravel(v), **tb}), la.ravel(ta))
    jb = _jacfwd_chunked(lambda v: fn({**ta, **lb.unravel(v)}), lb.ravel(tb))
    where = {n: i for i, n in enumerate(la.names)}
    where.update({n: la.size + i for i, n in enumerate(lb.names)})
    order = np.array([where[n] for n in full.names], int)
    return jnp.concatenate([ja, jb], axis=1)[:, order]


_BEAM_KEYS = ("q", "q_dot", "q_ddot")
_RIGID_KEYS = ("v_a", "w_a", "v_a_dot", "w_a_dot", "euler")
_AERO_KEYS = ("controls", "gamma", "gamma_dot", "gamma_wake")


def coupled_residual(model, state_eq: CoupledState, dt, settings, u_inf_a):
    """The residual ``R(x+, x, u)`` of the coupled step on the linear state pytree
    (:func:`coupled_state_vector`; inputs ``{'controls', 'thrust'}`` and optionally ``'gust'``,
    a dict over surfaces of ``(M, N, 3)`` air velocities in G (m/s) at the collocation points at
    ``t + dt``, see :func:`linearize_coupled`), everything that is not
    a state held at ``state_eq`` (see :func:`linearize_coupled`). ``R(x+, x, u) = 0`` for
    ``x+`` the state after one :func:`~jaxsharp.coupled.coupled_step` from ``x``."""
    from ..beam import newmark_residual
    from ..coupled import lattice, nodal_aero_loads, structural_loads
    from ..uvlm import uvlm_step

    free = _free_nodes(model)
    keys = _surface_keys(model)
    gravity_g = jnp.stack([0.0, 0.0, -model.gravity])
    strong = settings.n_subiterations > 0

    def residual(xn, x, u):
        s, sn = _to_coupled(model, x, state_eq), _to_coupled(model, xn, state_eq)
        struct = sn.beam if strong else predict_state(s.beam, dt)
        controls_dot = (u["controls"] - s.controls) / dt
        lat, vel = lattice(model, struct.q, struct.q_dot, u["controls"], controls_dot)
        flow = flow_conditions(model, struct, u_inf_a, None)
        gust = (None if "gust" not in u else
                tuple(u["gust"][k] @ flow.c_ga for k in keys))  # G -> A at the attitude
        aero, loads = uvlm_step(lat, vel, flow, s.aero, dt, model.rho, wake=settings.wake,
                                core_radius=model.core_radius, throw=False,
                                far_wake=settings.far_wake, panel_gust_a=gust)
        nodal = nodal_aero_loads(model.surfaces, model.beam.n_nodes, struct.q, lat,
                                 loads.panel_force_a)
        beam_loads = structural_loads(model, nodal, u["thrust"], jnp.zeros(3))
        rb = newmark_residual(model.beam, sn.beam, s.beam, beam_loads, dt, settings.newmark,
                              gravity_g)
        out = {"q": rb.q[free], "q_dot": rb.q_dot[free], "q_ddot": rb.q_ddot[free],
               "gamma": {k: xn["gamma"][k] - g for k, g in zip(keys, aero.circulation,
                                                                 strict=True)},
               "gamma_dot": {k: xn["gamma_dot"][k] - g for k, g in
                             zip(keys, aero.circulation_dot, strict=True)},
               "gamma_wake": {k: xn["gamma_wake"][k] - g for k, g in
                              zip(keys, aero.wake_circulation, strict=True)},
               "controls": xn["controls"] - u["controls"]}
        if model.free_flying:
            # Newmark relations of nu, rigid-body equations (rb), attitude by the Newmark
            # quaternion update written on the Euler angles
            quat = quat_ga_step(s.beam.quat_ga, s.beam.w_a, sn.beam.w_a, dt)
            out.update({"v_a": rb.v_a, "w_a": rb.w_a, "v_a_dot": rb.v_a_dot,
                        "w_a_dot": rb.w_a_dot, "euler": xn["euler"] - euler_angles(quat)})
        return out

    return residual


def gust_input_names(model) -> list[str]:
    """Names of the gust inputs of :func:`linearize_coupled` (``gust=True``), in input order:
    ``gust.<surface>[i,j,c]`` the component ``c`` (0, 1, 2: x, y, z of G) of the air velocity at
    the collocation point of chordwise panel ``i``, spanwise panel ``j``."""
    return list(make_layout({"gust": _zero_gust(model)}, "u").names)


def _zero_gust(model) -> dict:
    return {k: jnp.zeros((s.offsets_a.shape[0] - 1, s.offsets_a.shape[1] - 1, 3))
            for k, s in zip(_surface_keys(model), model.surfaces, strict=True)}


def linearize_coupled(model, state_eq: CoupledState, dt, settings, u_inf_a, *, thrust=None,
                      outputs=None, gust: bool = False) -> DescriptorStateSpace:
    """Descriptor state space ``E x+ = A x + B u, y = C x + D u`` of the coupled step about
    ``state_eq`` (module docstring for the state, inputs and outputs).

    The step is written as the residual ``R(x+, x, u) = 0`` of DESIGN.md §6: the Newmark
    relations and structural equations of motion (:func:`~jaxsharp.beam.newmark_residual`)
    with the aerodynamic loads of one UVLM step, and ``x+_aero - uvlm_step(x)`` for the
    circulations. The loads are those of :func:`~jaxsharp.coupled.coupled_step`: on the
    Newmark predictor of the structure (weak coupling, ``settings.n_subiterations == 0``) or on
    the structure at ``t + dt`` (strong coupling converged, ``n_subiterations > 0``).
    ``R(coupled_step(x), x, u) = 0`` up to the beam's Newton tolerance (tested), so this is the
    linearization of the nonlinear march. (The residual form is used rather than
    ``linearize_step(coupled_step)`` because the beam step's forward-mode rule cannot be
    traced at present: its custom JVP returns ``None`` for the Newton statistics.)

    - ``state_eq``: the operating point (:func:`coupled_equilibrium` for a clamped wing); it
      should be a fixed point of the step (:func:`equilibrium_residual`); the linearization is
      taken there anyway.
    - ``dt`` (s), ``settings`` (:class:`~jaxsharp.coupled.CoupledSettings`, normally with
      ``wake=FrozenWake()``: the wake geometry is not a state and stays at ``state_eq``'s, but
      for its first row on the trailing edge),
      ``u_inf_a`` (3,) m/s free stream in A; ``thrust`` (p,) N operating thrust (default 0).
    - ``outputs(x, u)``: outputs on the state pytree (default :func:`coupled_outputs`:
      ``tip_deflection`` m, ``tip_twist`` rad, ``root_bending_moment`` N m, and the rigid-body
      velocities and attitude in free flight; ``coupled_outputs(..., internal_loads=True)``
      adds every element's internal loads).
    - ``gust`` (static): add the gust inputs, the air velocity (m/s, in G, three components) at
      every collocation point at ``t + dt`` (names :func:`gust_input_names`; the sequence for a
      gust field from :func:`~jaxsharp.linear.gust_inputs`). They enter the non-penetration
      condition and the bound segments' Kutta-Joukowski velocities (mean of the adjacent
      panels' values), as a field does in the nonlinear step; they do not move the frozen wake.

    Jacobians by ``jax.jacfwd`` in column blocks (beam / aerodynamic states), so the Biot-Savart
    geometry derivatives are taken for the beam columns only. Jittable with ``dt`` and
    ``u_inf_a`` traced (``eqx.filter_jit``): one program serves a whole speed sweep. This is the
    traced core of :func:`~jaxsharp.linear.linearize_system` (the jitted entry on a
    :class:`~jaxsharp.coupled.CoupledSystem` and its state, frozen wake enforced there; here
    ``settings.wake`` is used as given).
    """
    from ._linearize import _check_dt

    dt = _check_dt(dt)
    u_inf_a = jnp.asarray(u_inf_a, jnp.float64)
    thrust0 = jnp.zeros(model.n_thrust) if thrust is None else jnp.asarray(thrust, jnp.float64)
    x0 = coupled_state_vector(model, state_eq)
    u0 = {"controls": state_eq.controls, "thrust": thrust0}
    if gust:
        u0["gust"] = _zero_gust(model)
    h = coupled_outputs(model, state_eq) if outputs is None else outputs
    names = _state_names(model, x0)
    input_names = ([f"controls[{n}]" for n in model.control_names]  # sorted keys: controls,
                   + (gust_input_names(model) if gust else [])      # gust, thrust
                   + [f"thrust[{i}]" for i in range(model.n_thrust)])
    residual = coupled_residual(model, state_eq, dt, settings, u_inf_a)

    xs = make_layout(x0, "x", names)
    us = make_layout(u0, "u", input_names)
    ys = make_layout(jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype),
                                            jax.eval_shape(h, x0, u0)), "y")
    rl = make_layout(x0, "r")  # the residual has the state's structure, row i = state i

    def r_flat(xn, x, u):
        return rl.ravel(residual(xn, x, u))

    struct_keys = _BEAM_KEYS + (_RIGID_KEYS if model.free_flying else ())
    e_mat = _blocked_jacobian(lambda t: r_flat(t, x0, u0), x0, struct_keys, _AERO_KEYS)
    a_mat = -_blocked_jacobian(lambda t: r_flat(x0, t, u0), x0, struct_keys, _AERO_KEYS)
    uf0 = us.ravel(u0)
    b_mat = (-_jacfwd_chunked(lambda v: r_flat(x0, x0, us.unravel(v)), uf0,
                              min(_JVP_CHUNK, us.size)) if us.size
             else jnp.zeros((xs.size, 0)))

    def h_flat(x_f, u_f):
        return ys.ravel(h(xs.unravel(x_f), us.unravel(u_f)))

    xf0 = xs.ravel(x0)
    c_mat, d_mat = jax.jacfwd(h_flat, argnums=(0, 1))(xf0, uf0)
    return DescriptorStateSpace(e_mat, a_mat, b_mat, c_mat, d_mat, dt, xf0, uf0,
                                h_flat(xf0, uf0), xs, us, ys)


def coupled_equilibrium(model, u_inf, alpha, dt, settings, *, q=None, gravity: bool = True
                        ) -> CoupledState:
    """Equilibrium of a clamped model at speed ``u_inf`` (m/s) and incidence ``alpha`` (rad):
    the static aeroelastic deformation (:func:`~jaxsharp.coupled.static_aeroelastic`, or ``q``
    when given), at rest, with the steady UVLM solution on the straight wake of
    ``settings.m_wake`` rows (:func:`~jaxsharp.coupled.coupled_initial_state`)."""
    from ..coupled import freestream_a, static_aeroelastic

    if q is None:
        q = static_aeroelastic(model, u_inf, alpha, gravity=gravity).q
    u_inf_a = freestream_a(jnp.asarray(u_inf, jnp.float64), jnp.asarray(alpha, jnp.float64))
    return coupled_initial_state(model, dt, settings, q=q, u_inf_a=u_inf_a)


def equilibrium_residual(model, state_eq: CoupledState, dt, settings, u_inf_a, *, thrust=None):
    """``(beam, aero)``: max |x+ - x| of one :func:`~jaxsharp.coupled.coupled_step` from
    ``state_eq`` over the beam entries (q in m/rad, rates; in free flight also the rigid-body
    velocities, their rates and the Euler angles) and the circulations (m^2/s)."""
    thrust = jnp.zeros(model.n_thrust) if thrust is None else thrust
    new, _ = coupled_step(model, state_eq, state_eq.controls, thrust, dt, settings,
                          u_inf_a=u_inf_a)
    x0 = coupled_state_vector(model, state_eq)
    x1 = coupled_state_vector(model, new)
    d = jax.tree_util.tree_map(lambda a, b: jnp.max(jnp.abs(a - b)) if a.size else 0.0, x1, x0)
    struct_keys = _BEAM_KEYS + (_RIGID_KEYS if model.free_flying else ())
    beam = jnp.max(jnp.stack([d[k] for k in struct_keys]))
    aero = jnp.max(jnp.stack(jax.tree_util.tree_leaves(
        {k: d[k] for k in ("gamma", "gamma_wake")})))
    return beam, aero


def linearize_clamped_wing(model, u_inf, settings, *, alpha=0.0, panel_chord=None,
                           q=None, gust: bool = False, internal_loads: bool = False
                           ) -> DescriptorStateSpace:
    """The linear model of a clamped wing at speed ``u_inf`` (m/s) and incidence ``alpha``
    (rad), a recipe on :func:`~jaxsharp.linear.linearize_system`: the
    :class:`~jaxsharp.coupled.CoupledSystem` of ``settings`` (``CoupledSystem.from_settings``)
    with ``dt = panel_chord / u_inf`` (default: the root chord over the chordwise panels,
    ``U dt`` = one panel) in the free stream ``freestream_a(u_inf, alpha)``, linearized about
    ``system.init(q=q)`` (the equilibrium of :func:`coupled_equilibrium`: at rest at ``q``, the
    static aeroelastic deformation by default, e.g. the reference state at zero incidence to
    skip the static solve, with the steady UVLM solution on the straight wake). ``gust``: add
    the gust inputs (:func:`linearize_coupled`); ``internal_loads``: every element's internal
    loads among the outputs (:func:`coupled_outputs`). Returns the
    :class:`DescriptorStateSpace` (``linearize_system(...).statespace``); jittable in
    ``u_inf``, and called outside a jit it runs ``linearize_system``'s compiled program."""
    from ..coupled import CoupledSystem, freestream_a, panel_length, static_aeroelastic
    from ._system import linearize_system

    if panel_chord is None:
        panel_chord = panel_length(model)
    u_inf = jnp.asarray(u_inf, jnp.float64)
    dt = panel_chord / u_inf
    if q is None:
        q = static_aeroelastic(model, u_inf, alpha, gravity=True).q
    system = CoupledSystem.from_settings(
        model, dt, settings, u_inf_a=freestream_a(u_inf, jnp.asarray(alpha, jnp.float64)))
    return linearize_system(system, system.init(q=q), gust=gust,
                            internal_loads=internal_loads).statespace
