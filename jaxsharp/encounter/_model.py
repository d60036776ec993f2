"""The linear gust model of a trimmed aircraft or a clamped wing, with named sensors.

:class:`LinearGustModel` is the explicit form of a coupled linearization with gust inputs
(:func:`jaxsharp.linear.linearize_coupled` with ``gust=True``):

    x+ = a x + b_gust w + b_u u,      y = c x + d_u u,

deviations about the operating point; ``w`` (3K,) the air velocity (m/s, G) at the K
collocation points of the frozen equilibrium lattice at ``t + dt`` (point-major, as
:func:`jaxsharp.linear.gust_input_names`), ``u`` the other inputs (controls in rad, thrust in N
per propeller), ``y`` the named sensors. The collocation points move with the reference flight
velocity ``velocity_g``, so a frozen field in G is met with the penetration delay of every
point (seed Eqs. 18-19). A free-flying model gets one more state, the altitude change
(``h+ = h + dt vz_g(x+)``), so altitude is a sensor a controller can hold.

Sensors (SI; deviations from the operating point):
- ``tip_deflection``, ``tip_deflection_port`` (m, z_a of the wing's tips), ``tip_twist`` (rad);
- ``root_bending_moment``, ``root_bending_moment_port`` (N m, about y_b of the wing's root
  elements: starboard and port), ``root_torsion`` (N m);
- free flight: ``v_a[k]``, ``w_a[k]``, ``euler[k]``, ``pitch_rate`` (w_a[1], rad/s),
  ``pitch`` (euler[1], rad), ``vertical_velocity_g`` (m/s, up), ``load_factor`` (the body-z
  specific force over g: 1 in level flight), ``altitude`` (m);
- ``internal_loads_b[e,j]``: every element's internal forces (N) and moments (N m) in B.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._jit import jit_entry

__all__ = ["LinearGustModel", "linear_gust_model", "gust_model_from_linearization",
           "wing_monitors"]


class LinearGustModel(eqx.Module):
    """Explicit discrete linear model for gust encounters (module docstring).

    Arrays: ``a`` (n, n), ``b_gust`` (n, 3K), ``b_u`` (n, m), ``c`` (p, n), ``d_u`` (p, m),
    ``points_g`` (K, 3) m the collocation points at ``t0`` (s), ``velocity_g`` (3,) m/s the
    reference flight velocity in G (zero for a clamped wing), ``dt`` (s), ``y_op`` (p,) the
    sensors at the operating point (absolute value = ``y_op + y``), ``u_inf`` (m/s).
    Static: ``sensors`` (p names), ``inputs`` (m names), ``states`` (n names).
    """

    a: Float[Array, "n n"]
    b_gust: Float[Array, "n k3"]
    b_u: Float[Array, "n m"]
    c: Float[Array, "p n"]
    d_u: Float[Array, "p m"]
    points_g: Float[Array, "k 3"]
    velocity_g: Float[Array, "3"]
    t0: Float[Array, ""]
    dt: Float[Array, ""]
    y_op: Float[Array, " p"]
    u_inf: Float[Array, ""]
    sensors: tuple[str, ...] = eqx.field(static=True)
    inputs: tuple[str, ...] = eqx.field(static=True)
    states: tuple[str, ...] = eqx.field(static=True)

    def __check_init__(self):
        n, k3, m, p = (self.a.shape[0], self.b_gust.shape[1], self.b_u.shape[1],
                       self.c.shape[0])
        want = {"a": (n, n), "b_gust": (n, k3), "b_u": (n, m), "c": (p, n), "d_u": (p, m),
                "points_g": (k3 // 3, 3), "velocity_g": (3,), "t0": (), "dt": (),
                "y_op": (p,), "u_inf": ()}
        for name, shape in want.items():
            got = jnp.shape(getattr(self, name))
            if got != shape:
                raise ValueError(f"LinearGustModel.{name} must have shape {shape}, got {got}.")
        if len(self.sensors) != p or len(self.inputs) != m or len(self.states) != n:
            raise ValueError(f"LinearGustModel: {len(self.sensors)} sensor, "
                             f"{len(self.inputs)} input and {len(self.states)} state names "
                             f"for c {self.c.shape} and b_u {self.b_u.shape}.")

    @property
    def n_states(self) -> int:
        return self.a.shape[0]

    def sensor_index(self, names) -> np.ndarray:
        """Row indices of sensor ``names`` (a name, or a sequence of names); a clear error
        naming the known sensors otherwise."""
        names = (names,) if isinstance(names, str) else tuple(names)
        where = {s: i for i, s in enumerate(self.sensors)}
        bad = [s for s in names if s not in where]
        if bad:
            short = [s for s in self.sensors if not s.startswith("internal_loads_b")]
            raise ValueError(f"unknown sensor '{bad[0]}'; this model has {', '.join(short)} "
                             "and internal_loads_b[e,j].")
        return np.array([where[s] for s in names], int)

    def input_index(self, names) -> np.ndarray:
        """Column indices in ``b_u`` of input ``names`` (e.g. ``'controls[aileron_sym]'``)."""
        names = (names,) if isinstance(names, str) else tuple(names)
        where = {s: i for i, s in enumerate(self.inputs)}
        bad = [s for s in names if s not in where]
        if bad:
            raise ValueError(f"unknown input '{bad[0]}'; this model has "
                             f"{', '.join(self.inputs)}.")
        return np.array([where[s] for s in names], int)

    def select(self, sensors) -> LinearGustModel:
        """The same model with only the named sensors as outputs."""
        idx = self.sensor_index(sensors)
        return _replace(self, sensors=tuple(self.sensors[i] for i in idx), c=self.c[idx],
                        d_u=self.d_u[idx], y_op=self.y_op[idx])


def _replace(g: LinearGustModel, **changes) -> LinearGustModel:
    fields = {k: getattr(g, k) for k in LinearGustModel.__dataclass_fields__}
    fields.update(changes)
    return LinearGustModel(**fields)


# ------------------------------------------------------------------------------------------------
# sensors
# ------------------------------------------------------------------------------------------------


def wing_monitors(model) -> dict:
    """Static nodes and elements of the sensors: ``tip`` / ``tip_port`` (the last / first node of
    the surface named 'wing', or of the first surface), ``root_element`` /
    ``root_element_port`` (the elements joining the reference node, or the first clamped node,
    to its neighbours on that surface towards each tip; -1 where there is none)."""
    names = [s.name for s in model.surfaces]
    nodes = list(model.surfaces[names.index("wing")].nodes if "wing" in names
                 else model.surfaces[0].nodes)
    root = model.reference_node if model.free_flying else int(model.beam.clamped_nodes[0])
    en = np.asarray(model.beam.element_nodes)

    def element(a, b):
        hits = [e for e in range(len(en)) if set(en[e].tolist()) == {a, b}]
        return int(hits[0]) if hits else -1

    out = {"tip": int(nodes[-1]), "tip_port": int(nodes[0]), "root_element": -1,
           "root_element_port": -1}
    if root in nodes:
        i = nodes.index(root)
        if i + 1 < len(nodes):
            out["root_element"] = element(root, nodes[i + 1])
        if i > 0:
            out["root_element_port"] = element(root, nodes[i - 1])
    if out["root_element"] < 0:
        out["root_element"] = 0
    return out


def sensor_values(model, kin: dict) -> dict:
    """The named sensors (module docstring) from ``kin``: ``q`` (n, 6) every node's DOFs and, in
    free flight, ``v_a``, ``w_a``, ``v_a_dot``, ``euler`` (3,). Absolute values (the altitude
    is not among them: it is the integral of ``vertical_velocity_g``)."""
    from ..beam import element_strains, reference_state
    from ..rotation import euler_to_dcm

    mon = wing_monitors(model)
    q = kin["q"]
    ref = reference_state(model.beam)
    loads_b = jnp.einsum("eij,ej->ei", model.beam.stiffness, element_strains(model.beam, q))
    tip, tip_p = mon["tip"], mon["tip_port"]
    y = {"tip_deflection": q[tip, 2] - ref[tip, 2],
         "tip_deflection_port": q[tip_p, 2] - ref[tip_p, 2],
         "tip_twist": q[tip, 4],
         "root_bending_moment": loads_b[mon["root_element"], 4],
         "root_torsion": loads_b[mon["root_element"], 3]}
    if mon["root_element_port"] >= 0:
        y["root_bending_moment_port"] = loads_b[mon["root_element_port"], 4]
    if model.free_flying:
        c_ga = euler_to_dcm(kin["euler"])
        g = model.gravity
        accel_a = kin["v_a_dot"] + jnp.cross(kin["w_a"], kin["v_a"])
        specific_a = accel_a - c_ga.T @ jnp.stack([0.0, 0.0, -g])
        y.update({"pitch_rate": kin["w_a"][1], "pitch": kin["euler"][1],
                  "vertical_velocity_g": (c_ga @ kin["v_a"])[2],
                  "load_factor": specific_a[2] / jnp.where(g > 0, g, 9.81)})
        for k in range(3):
            y[f"v_a[{k}]"] = kin["v_a"][k]
            y[f"w_a[{k}]"] = kin["w_a"][k]
            y[f"euler[{k}]"] = kin["euler"][k]
    for e in range(loads_b.shape[0]):
        for j in range(6):
            y[f"internal_loads_b[{e},{j}]"] = loads_b[e, j]
    return y


def _sensor_names(model) -> tuple[str, ...]:
    return tuple(sensor_values(model, _zero_kin(model)).keys())


def _zero_kin(model) -> dict:
    from ..beam import reference_state

    z = jnp.zeros(3)
    return {"q": reference_state(model.beam), "v_a": z, "w_a": z, "v_a_dot": z, "euler": z}


# ------------------------------------------------------------------------------------------------
# construction
# ------------------------------------------------------------------------------------------------


@jit_entry
def gust_model_from_linearization(system, model, state, u_inf) -> LinearGustModel:
    """A :class:`LinearGustModel` from a coupled linearization with gust inputs (one jitted
    program; a Python float ``u_inf`` is traced).

    ``system``: :class:`~jaxsharp.linear.DescriptorStateSpace` of
    :func:`~jaxsharp.linear.linearize_coupled` (``gust=True``) about the coupled ``state`` of
    ``model`` (e.g. :attr:`AircraftLinearization.system` and ``.state``); ``u_inf`` (m/s) the
    flight (or tunnel) speed. The sensors are linearized here about the operating point
    (``jax.jacfwd`` of :func:`sensor_values` on the state); E is LU-factored once.
    """
    import jax.scipy.linalg as jsl

    from ..linear import collocation_points_g, free_nodes, gust_input_names
    from ..rotation import quat_to_dcm

    gnames = gust_input_names(model)
    where = {n: i for i, n in enumerate(system.inputs.names)}
    if any(n not in where for n in gnames):
        raise ValueError("gust model: the linear system has no gust inputs; linearize with "
                         "gust=True.")
    gcols = np.array([where[n] for n in gnames], int)
    ucols = np.array([i for i in range(system.n_inputs) if i not in set(gcols.tolist())], int)
    lu = jsl.lu_factor(system.E)
    a = jsl.lu_solve(lu, system.A)
    b = jsl.lu_solve(lu, system.B)
    free = free_nodes(model)
    b_eq = state.beam

    def kin_of(dx):
        x = system.states.unravel(system.x_op + dx)
        kin = {"q": b_eq.q.at[free].set(x["q"])}
        if model.free_flying:
            kin.update({k: x[k] for k in ("v_a", "w_a", "v_a_dot", "euler")})
        return kin

    def sensors(dx):
        return sensor_values(model, kin_of(dx))

    zero = jnp.zeros(system.n_states)
    y_op = sensors(zero)
    names = tuple(y_op.keys())
    jac = jax.jacfwd(lambda dx: jnp.stack(list(sensors(dx).values())))(zero)  # (p, n)
    c = jac
    # outputs in the system that the sensors do not cover are not needed here; D = 0 (the
    # sensors are functions of the state)
    states = tuple(system.states.names)
    pts = collocation_points_g(model, state)
    points = jnp.concatenate([pts[k].reshape(-1, 3) for k in sorted(pts)])
    # the reference flight velocity in G (a clamped model does not move)
    v_g = quat_to_dcm(b_eq.quat_ga) @ b_eq.v_a if model.free_flying else jnp.zeros(3)
    y0 = jnp.stack(list(y_op.values()))
    b_gust, b_u = b[:, gcols], b[:, ucols]
    inputs = tuple(system.inputs.names[i] for i in ucols)
    if model.free_flying:  # the altitude state: h+ = h + dt vz_g(x+)
        k = names.index("vertical_velocity_g")
        dt = system.dt
        row_a, row_g, row_u = dt * (c[k] @ a), dt * (c[k] @ b_gust), dt * (c[k] @ b_u)
        n = a.shape[0]
        a = jnp.block([[a, jnp.zeros((n, 1))], [row_a[None], jnp.ones((1, 1))]])
        b_gust = jnp.concatenate([b_gust, row_g[None]])
        b_u = jnp.concatenate([b_u, row_u[None]])
        c = jnp.concatenate([jnp.concatenate([c, jnp.zeros((c.shape[0], 1))], 1),
                             jnp.zeros((1, n + 1)).at[0, n].set(1.0)])
        names = names + ("altitude",)
        states = states + ("altitude",)
        y0 = jnp.concatenate([y0, jnp.zeros(1)])
    return LinearGustModel(a, b_gust, b_u, c, jnp.zeros((c.shape[0], b_u.shape[1])), points,
                           v_g, state.aero.time, jnp.asarray(system.dt), y0,
                           jnp.asarray(u_inf, jnp.float64), names, inputs, states)


def linear_gust_model(model, u_inf, *, m_wake: int, dt=None, trim_solution=None,
                      **linearize_kwargs) -> LinearGustModel:
    """Trim a free-flying ``model`` at ``u_inf`` (m/s), linearize it with gust inputs
    (:func:`~jaxsharp.linear.linearize_trimmed_aircraft`, ``gust=True``; ``m_wake`` frozen wake
    rows, ``dt`` default one chordwise panel per step) and return its
    :class:`LinearGustModel`. ``trim_solution`` reuses a trim; other keywords go to the
    linearization (``n_subiterations``, ``numerical_damping``)."""
    from ..linear import linearize_trimmed_aircraft

    lin = linearize_trimmed_aircraft(model, u_inf, m_wake=m_wake, dt=dt,
                                     trim_solution=trim_solution, gust=True,
                                     check_equilibrium=False, **linearize_kwargs)
    return _from_lin(lin.system, model, lin.state, lin.u_inf)


_from_lin = gust_model_from_linearization
