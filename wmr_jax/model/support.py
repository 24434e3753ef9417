"""What the floor must carry: support normal forces, tip-over, traction and the motor's
torque band of the loaded robot (issue 36; docs/model.md §8). Pure JAX functions of the
robot's masses and motion; they change nothing in the planar dynamics.

Frames and signs: the axle frame has its origin on the floor under the axle midpoint Q,
x forward, y left, z up. The supports are the two wheel contacts (0, -b/2) (right) and
(0, b/2) (left), then the casters (x_k, y_k): ``Supports.xy`` in that order. The robot
moves in the plane: Q at speed v along x (no lateral slip), yaw rate w, and a body point
at (x, y) accelerates (body frame) by

    a_x = dv/dt - dw/dt y - w^2 x,     a_y = v w + dw/dt x - w^2 y        (yaw terms)

Each mass m_i at (x_i, y_i, z_i) (the robot's own centre of mass at height ``com_z``,
each payload item at its height) needs the force m_i a_i; the floor carries gravity and
those inertial forces. Taking moments about the floor point under Q (horizontal floor
forces have no roll or pitch moment about a floor point) gives the load ``Load``:

    W   = sum_k N_k       = g sum_i m_i
    M_x = sum_k y_k N_k   = sum_i m_i (g y_i - z_i a_yi) - w sum_w J_w thd_w
    M_y = sum_k x_k N_k   = sum_i m_i (g x_i - z_i a_xi) - sum_w J_w thdd_w

where J_w is a wheel's own spin momentum per unit rate, the wheel's spin inertia plus the
rotor's inertia times the gear ratio (the rotor turns n times faster; the reflected
inertia Iw = J_wheel + n^2 J_rotor is what the torque balance needs, not the momentum).
Its derivative in the yawing body is J thdd y + w z x J thd y: the pitch term and the
gyroscopic roll term above. The zero-moment point is (M_y, M_x) / W.

Normal forces (``normal_forces``): the three equations A N = (W, M_x, M_y) with A = [1;
y_k; x_k]. With three supports A is square and the forces are exact statics. With more
the rule is the minimum-norm solution N = A^T (A A^T)^-1 (W, M_x, M_y), which is also the
equal-compliance one (a rigid chassis on identical springs: N_k linear in (x_k, y_k)).
The matrix A^T (A A^T)^-1 depends on the robot only: ``supports`` computes it once.

Tip-over (``tip_margin``): the signed distance [m] of the zero-moment point inside the
support polygon (the convex hull of the supports; positive inside). With three supports
N_k = W d_k / h_k (d_k the point's distance from the edge opposite support k, h_k the
support's), so "every N_k >= 0" and "margin >= 0" are one test. With more supports a
negative equal-compliance force while the margin is positive is a support that lifts
while the robot stands on the others: not a tip-over. A scenario tips when the margin is
below minus a stated tolerance (``tipped``).

Traction (``wheel_forces``, ``traction_ratio``): the floor's force on each driven wheel,
Fx = (tau - Iw thdd) / r along x, and Fy, the wheel's share of the lateral force
sum_i m_i a_yi, split between the wheels in proportion to their normal forces (the
casters, ideal, carry no horizontal force). A wheel keeps traction while
sqrt(Fx^2 + Fy^2) <= mu N: the ratio sqrt(Fx^2 + Fy^2) / (mu N) <= 1.

Motor (``torque_band``): a DC motor at wheel speed w delivers tau in [-ts (1 + w/w0),
ts (1 - w/w0)] (stall torque ts, no-load speed w0, both at the wheel), intersected with
+-torque_max (the driver's limit).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wmr_jax._util import safe_norm2

G = 9.81  # m/s^2, as MuJoCo's default gravity
TIP_TOLERANCE = 0.0  # m: a zero-moment point this far outside the polygon has tipped
TIP_S = 0.2  # s in a row outside the polygon that make a run TIPPED (a shorter dip: the
# caster lifts and lands again)
TRACTION_S = 0.2  # s of lost traction (summed over the run) that make a run TRACTION


class Supports(NamedTuple):
    """The support points and their polygon (axle frame, m; built by ``supports``)."""

    xy: jax.Array  # (n, 2): right wheel, left wheel, casters
    edge_n: jax.Array  # (E, 2): inward unit normals of the polygon's edges
    edge_c: jax.Array  # (E,): edge_n . p - edge_c is p's distance inside each edge
    solve: jax.Array  # (n, 3): A^T (A A^T)^-1, N = solve (W, M_x, M_y) (normal_forces)


class Motion(NamedTuple):
    """The planar motion of Q (body frame): speed [m/s] and acceleration [m/s^2] along x,
    yaw rate [rad/s] and yaw acceleration [rad/s^2]."""

    v: jax.Array
    vdot: jax.Array
    w: jax.Array
    wdot: jax.Array


class Load(NamedTuple):
    """What the floor carries (module docstring): weight W [N], the moments M_x = sum y_k
    N_k and M_y = sum x_k N_k [N m], the horizontal force F_x, F_y [N] on the robot."""

    weight: jax.Array
    mx: jax.Array
    my: jax.Array
    fx: jax.Array
    fy: jax.Array


def _hull(pts: np.ndarray) -> np.ndarray:
    """The convex hull's vertices, counter-clockwise (Andrew's monotone chain)."""
    p = sorted(map(tuple, pts))

    def half(seq):
        out: list = []
        for q in seq:
            while (
                len(out) >= 2
                and (
                    (out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                    - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])
                )
                <= 0
            ):
                out.pop()
            out.append(q)
        return out[:-1]

    return np.array(half(p) + half(p[::-1]))


def supports(b: float, casters) -> Supports:
    """The supports of a robot of track ``b`` [m] with ``casters`` [(x, y), ...] [m, axle
    frame] (host values: the geometry of a robot file). ValueError when there is no
    caster, a value is not finite, or the supports are collinear (no polygon)."""
    c = np.asarray(casters, np.float64).reshape(-1, 2)
    if not (np.isfinite(b) and b > 0) or len(c) == 0 or not np.all(np.isfinite(c)):
        raise ValueError(
            f"supports need a track b > 0 and at least one finite caster (x, y), got "
            f"b = {b!r}, casters = {np.asarray(casters).tolist()!r}"
        )
    xy = np.vstack([[[0.0, -b / 2], [0.0, b / 2]], c])
    hull = _hull(xy)
    if len(hull) < 3:
        raise ValueError(f"the supports {xy.tolist()} are collinear: they hold no polygon")
    d = np.roll(hull, -1, axis=0) - hull
    n = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.hypot(d[:, 0], d[:, 1])[:, None]
    a = np.stack([np.ones(len(xy)), xy[:, 1], xy[:, 0]])  # (3, n): A N = (W, M_x, M_y)
    solve = a.T @ np.linalg.inv(a @ a.T)  # host float64, once per robot
    c = np.sum(n * hull, axis=1)
    return Supports(*(jnp.asarray(v) for v in (xy, n, c, solve)))


def motion(r, b, thd, thdd) -> Motion:
    """The rolling motion of Q from the wheel rates thd = (thd_r, thd_l) [rad/s] and their
    rates thdd [rad/s^2] (radius r, track b [m]): v = r (thd_r + thd_l) / 2,
    w = r (thd_r - thd_l) / b."""
    return Motion(
        r * (thd[0] + thd[1]) / 2,
        r * (thdd[0] + thdd[1]) / 2,
        r * (thd[0] - thd[1]) / b,
        r * (thdd[0] - thdd[1]) / b,
    )


def accelerations(mo: Motion, x, y):
    """(a_x, a_y) [m/s^2] of body points (x, y) [m] (module docstring: the yaw terms)."""
    ax = mo.vdot - mo.wdot * y - mo.w**2 * x
    ay = mo.v * mo.w + mo.wdot * x - mo.w**2 * y
    return ax, ay


def load(mass, x, y, z, mo: Motion, spin, thd, thdd, g: float = G) -> Load:
    """The floor's ``Load`` of point masses ``mass`` [kg] at (x, y, z) [m] (arrays of one
    shape: the robot's own centre of mass and each payload item; mass 0 for an empty
    slot) under the motion ``mo``, with the wheels' spin momenta: ``spin`` [kg m^2] each
    wheel's J_w (its own spin inertia plus rotor inertia times gear ratio), thd, thdd the
    wheel rates [rad/s] and their rates [rad/s^2] (right, left)."""
    ax, ay = accelerations(mo, x, y)
    spin_rate = spin * (thd[0] + thd[1])
    spin_acc = spin * (thdd[0] + thdd[1])
    return Load(
        weight=g * jnp.sum(mass),
        mx=jnp.sum(mass * (g * y - z * ay)) - mo.w * spin_rate,
        my=jnp.sum(mass * (g * x - z * ax)) - spin_acc,
        fx=jnp.sum(mass * ax),
        fy=jnp.sum(mass * ay),
    )


def normal_forces(sup: Supports, ld: Load):
    """The support normal forces N (n,) [N] in ``Supports.xy``'s order: exact with three
    supports, the minimum-norm (equal-compliance) solution with more (module
    docstring). Negative: that support would have to pull."""
    rhs = jnp.stack([ld.weight, ld.mx, ld.my])
    return jnp.sum(sup.solve.astype(rhs.dtype) * rhs, axis=-1)  # written out: no dot call


def zmp(ld: Load):
    """The zero-moment point (x, y) [m, axle frame]: (M_y, M_x) / W."""
    return ld.my / ld.weight, ld.mx / ld.weight


def tip_margin(sup: Supports, ld: Load):
    """The zero-moment point's signed distance [m] inside the support polygon (negative:
    outside, the robot tips over that edge)."""
    px, py = zmp(ld)
    return jnp.min(sup.edge_n[:, 0] * px + sup.edge_n[:, 1] * py - sup.edge_c)


def tipped(sup: Supports, ld: Load, tolerance: float = 0.0):
    """True when the zero-moment point is more than ``tolerance`` [m] outside the support
    polygon (with three supports: a normal force below zero)."""
    return tip_margin(sup, ld) < -tolerance


def wheel_forces(ld: Load, n_wheels, tau, thdd, Iw, r):
    """(Fx, Fy) (2,) [N], the floor's force on the right and left wheel: Fx = (tau -
    Iw thdd) / r from the torques tau [N m] and wheel accelerations thdd [rad/s^2] (Iw
    the reflected wheel inertia [kg m^2], r [m]); Fy the lateral force ``ld.fy`` split in
    proportion to the wheels' normal forces ``n_wheels`` (equal halves when they carry
    none)."""
    fx = (jnp.asarray(tau) - Iw * jnp.asarray(thdd)) / r
    total = n_wheels[0] + n_wheels[1]
    ok = total > 0
    share = jnp.where(ok, n_wheels / jnp.where(ok, total, 1.0), 0.5)
    return fx, ld.fy * share


def traction_ratio(fx, fy, n_wheels, mu):
    """sqrt(Fx^2 + Fy^2) / (mu N) per wheel: above 1 the friction cone is exceeded (the
    wheel slips); inf where the wheel carries no load and a force is asked of it."""
    f = safe_norm2(fx, fy)  # a finite gradient at zero force (the tuning penalty)
    cap = mu * n_wheels
    pos = cap > 0
    return jnp.where(pos, f / jnp.where(pos, cap, 1.0), jnp.where(f > 0, jnp.inf, 0.0))


def torque_band(w, stall_torque, no_load_speed, torque_max=jnp.inf):
    """(lo, hi) [N m], the torques a DC motor can deliver at wheel speed w [rad/s]:
    [-ts (1 + w/w0), ts (1 - w/w0)] intersected with [-torque_max, torque_max]; an
    infinite stall torque or no-load speed leaves only the driver's limit."""
    ts, w0 = jnp.asarray(stall_torque), jnp.asarray(no_load_speed)
    line = jnp.isfinite(ts) & jnp.isfinite(w0)
    ts_, w0_ = jnp.where(line, ts, 1.0), jnp.where(line, w0, 1.0)
    lo = jnp.where(line, -ts_ * (1 + w / w0_), -jnp.inf)
    hi = jnp.where(line, ts_ * (1 - w / w0_), jnp.inf)
    return jnp.maximum(lo, -torque_max), jnp.minimum(hi, torque_max)


WHEEL_MASS_FRACTION = 0.05  # each wheel's share of m when no wheel mass is stated


def wheel_mass(params) -> float:
    """Each driven wheel's mass [kg] when the robot file states none: 5 % of m, at most
    Iw / r^2 (a ring of the reflected inertia), the rule the MJCF export uses."""
    p = params.to_dict()
    return min(WHEEL_MASS_FRACTION * p["m"], p["Iw"] / p["r"] ** 2)


def wheel_spin(params) -> float:
    """Each wheel's own spin momentum per unit rate J_w [kg m^2] (module docstring): a
    solid disc of ``wheel_mass`` and radius r (the rotor's share, n J_rotor, is not
    known to RobotParams: its reflected n^2 J_rotor is in Iw)."""
    return 0.5 * wheel_mass(params) * params.to_dict()["r"] ** 2


class Model(NamedTuple):
    """What the closed loop's support check needs beyond RobotParams (a pytree of
    arrays; ``Problem.support``): the ``Supports``, the robot's centre-of-mass height
    ``com_z`` [m], the wheel-floor friction ``mu``, each wheel's spin momentum per unit
    rate ``spin`` [kg m^2] and ``safe`` [m], the tip margin below which the tuning loss
    starts to penalise (``penalty``). Payload heights come with each scenario
    (``Payload.pz``). ``robot.support_model`` builds one from a robot file."""

    supports: Supports
    com_z: jax.Array
    mu: jax.Array
    spin: jax.Array
    safe: jax.Array


def masses(params, pl, t, n_items: int | None = None):
    """(mass, x, y, z) of the point masses at time t: the robot's own centre of mass
    (at ``com_z``: filled by ``interval``) and each payload item present, the |sin| mass
    last. ``pl`` a ``Payload`` with heights (``pz``); ``n_items``: its first slots only
    (``Spec.slots``: the others hold no mass)."""
    if pl.pz is None or pl.sin_pz is None:
        raise ValueError("the support check needs the payload's heights (Payload.pz, sin_pz)")
    k = pl.mass.shape[-1] if n_items is None else n_items
    pl = pl._replace(
        **{f: getattr(pl, f)[..., :k] for f in ("mass", "px", "py", "pz", "t_on", "t_off")}
    )
    m = params.m
    xg, yg = params.d - params.K / m, -params.K_y / m
    on = (pl.t_on <= t) & (t < pl.t_off)
    m_sin = pl.sin_amp * jnp.abs(jnp.sin(2 * jnp.pi * pl.sin_freq * t))
    mass = jnp.concatenate([m[None], jnp.where(on, pl.mass, 0.0), m_sin[None]])
    x = jnp.concatenate([xg[None], pl.px, pl.sin_px[None]])
    y = jnp.concatenate([yg[None], pl.py, pl.sin_py[None]])
    z = jnp.concatenate([jnp.zeros(1, pl.pz.dtype), pl.pz, pl.sin_pz[None]])
    return mass, x, y, z


def interval(model: Model, params, pl, t, thd, thdd, tau, n_items: int | None = None):
    """(tip margin [m], the larger wheel's traction ratio) of the loaded robot at time t
    with wheel rates thd, their rates thdd (right, left) and wheel torques tau [N m]
    (``params`` the robot before its payload ``pl``; ``n_items``: as ``masses``)."""
    mass, x, y, z = masses(params, pl, t, n_items)
    z = z.at[0].set(model.com_z)
    ld = load(mass, x, y, z, motion(params.r, params.b, thd, thdd), model.spin, thd, thdd)
    n = normal_forces(model.supports, ld)
    fx, fy = wheel_forces(ld, n[:2], tau, thdd, params.Iw, params.r)
    return tip_margin(model.supports, ld), jnp.max(traction_ratio(fx, fy, n[:2], model.mu))


TRACTION_SAFE = 0.8  # the traction ratio above which the tuning loss starts to penalise


def penalty(model: Model, margin, ratio):
    """The smooth per-instant penalty of the tuning loss (dimensionless, 0 when safe):
    ((safe - margin) / safe)^2 below the ``safe`` margin plus ((ratio - 0.8) / 0.2)^2
    above a traction ratio of 0.8 (``TRACTION_SAFE``); finite for an unloaded wheel."""
    short = jnp.maximum(model.safe - margin, 0.0) / model.safe
    ratio = jnp.where(jnp.isfinite(ratio), ratio, 2.0)
    over = jnp.maximum(ratio - TRACTION_SAFE, 0.0) / (1.0 - TRACTION_SAFE)
    return short * short + over * over
