"""The robot as MuJoCo sees it: an MJCF document written from ``RobotParams`` (no mujoco
import: plain text), for ``wmr export --format mjcf`` and the MuJoCo check of
``tuning/studies/mujoco_check.py`` (docs/mujoco.md).

The model: a chassis free body on a ground plane, two hinge-jointed wheels (b apart on the
axle, axis +y: a positive rate rolls forward) driven by torque actuators (the torque acts
between chassis and wheel, as tau in eq. (9) of docs/model.md §2), and one frictionless
caster sphere (condim 1) behind the axle. The tyres collide as spheres of radius r: one
contact point under the axle, as in the rolling constraints (7)-(8) (a cylinder's line
contact across its width adds a scrub torque against turning that the reduced model has
not got). Masses and inertias reproduce RobotParams (docs/model.md §1): total mass m,
centre of mass x_G = d - K/m ahead of the axle and y_G = -K_y/m left of it, yaw inertia
I about P (parallel axis); each wheel is a solid disc of ``wheel_mass`` whose spin
inertia plus the hinge's ``armature`` (the gearbox-reflected rotor) is Iw. Roll and pitch
inertias, which the planar model has not got, come from a box of ``chassis_box`` (each at
least half the yaw inertia: MuJoCo refuses a body whose inertias break A + B >= C).

The chassis body's origin is the axle midpoint Q, at height r; the tracked point P is
d ahead of it. Optional, for the closed-loop check: payload slots (welded bodies of mass
0 whose ``body_mass`` and ``body_pos`` a simulation sets), wheel viscous and Coulomb
friction (joint ``damping``, ``frictionloss``), a first-order torque lag (actuator
``dyntype="filter"`` under RK4, ``"filterexact"`` otherwise, ``dynprm`` = the time
constant), per-wheel tyre radii.
"""

from __future__ import annotations

import math

from wmr_jax.model.params import RobotParams

CASTER_X, CASTER_R = -0.374, 0.04  # Drishti's caster position (paper) and sphere radius [m]
WHEEL_MASS_FRACTION = 0.05  # each wheel's share of m when wheel_mass is not given
PAYLOAD_SLOTS = 0


def _n(x: float) -> str:
    """A float as MJCF text: 17 significant digits (reads back to the same float64)."""
    v = float(x)
    if not math.isfinite(v):
        raise ValueError(f"MJCF value must be finite, got {v}")
    return repr(v)


def mass_layout(params: RobotParams, *, wheel_mass: float | None = None, chassis_box=None) -> dict:
    """The bodies' masses, centres of mass and inertias (SI) that make the whole robot
    ``params``: chassis (mass, COM (x, y), diag inertia) and each wheel (mass, spin and
    transverse inertia, armature). ValueError when the wheels leave the chassis no
    positive mass or yaw inertia, or the rotor a negative armature."""
    p = params.validate()
    m, K, I, Iw, d, b, r, Ky = (
        float(getattr(p, f)) for f in ("m", "K", "I", "Iw", "d", "b", "r", "K_y")
    )
    x_g, y_g = d - K / m, -Ky / m  # COM relative to the axle midpoint Q
    i_g = I - m * ((x_g - d) ** 2 + y_g**2)  # yaw inertia about the COM
    mw = min(WHEEL_MASS_FRACTION * m, Iw / r**2) if wheel_mass is None else float(wheel_mass)
    if not (mw > 0 and 2 * mw < m):
        raise ValueError(f"wheel_mass must be positive and below m / 2 = {m / 2} kg, got {mw}")
    hw = 0.2 * r  # half width of the wheel disc (its transverse inertia only)
    iws = 0.5 * mw * r**2  # solid disc about its spin axis
    iwt = mw * (3 * r**2 + (2 * hw) ** 2) / 12  # about a diameter
    arm = Iw - iws
    if arm < 0:
        raise ValueError(
            f"wheel_mass {mw} kg gives a spin inertia {iws:.6g} kg m^2 above Iw = {Iw:.6g}; "
            "give a lighter wheel"
        )
    mc = m - 2 * mw
    xc, yc = m * x_g / mc, m * y_g / mc  # the wheels sit on the axle, symmetric about Q
    wheels = [(0.0, -b / 2), (0.0, b / 2)]
    izz = i_g - mc * ((xc - x_g) ** 2 + (yc - y_g) ** 2)
    izz -= sum(iwt + mw * ((wx - x_g) ** 2 + (wy - y_g) ** 2) for wx, wy in wheels)
    if not izz > 0:
        raise ValueError(
            f"RobotParams I = {I:.6g} kg m^2 leaves the chassis no positive yaw inertia "
            f"({izz:.6g}) after two {mw} kg wheels {b} m apart; give a lighter wheel_mass"
        )
    lx, ly, lz = (1.4 * b, 1.2 * b, 0.5 * b) if chassis_box is None else map(float, chassis_box)
    ixx, iyy = max(mc * (ly**2 + lz**2) / 12, izz / 2), max(mc * (lx**2 + lz**2) / 12, izz / 2)
    ixx, iyy = min(ixx, iyy + izz), min(iyy, ixx + izz)  # MuJoCo: A + B >= C for a body
    return {
        "chassis": {
            "mass": mc,
            "com": (xc, yc),
            "inertia": (ixx, iyy, izz),
        },
        "wheel": {"mass": mw, "spin": iws, "transverse": iwt, "armature": arm},
        "r": r,
        "b": b,
        "d": d,
    }


def _pair(name: str, v, *, nonneg: bool = True) -> tuple[float, float]:
    a = (float(v), float(v)) if isinstance(v, (int, float)) else tuple(float(x) for x in v)
    if len(a) != 2 or not all(math.isfinite(x) and (x >= 0 or not nonneg) for x in a):
        raise ValueError(
            f"{name} must be a finite non-negative number or (right, left) pair, got {v!r}"
        )
    return a  # type: ignore[return-value]


def to_mjcf(
    params: RobotParams,
    *,
    torque_max: float | None = None,
    caster_x: float = CASTER_X,
    caster_radius: float | None = None,
    wheel_mass: float | None = None,
    chassis_box=None,
    timestep: float = 0.01,
    integrator: str = "RK4",
    payload_slots: int = PAYLOAD_SLOTS,
    damping=0.0,
    frictionloss=0.0,
    tau_lag: float = 0.0,
    tyre_radius=None,
    name: str = "wmr",
) -> str:
    """The MJCF text of the robot ``params`` (module docstring). ``torque_max`` [N m per
    wheel] sets the actuators' ``ctrlrange`` and ``forcerange`` (None or inf: no limit);
    ``damping`` [N m s/rad] and ``frictionloss`` [N m] (a number or a (right, left) pair)
    the wheel friction; ``tau_lag`` [s] > 0 a first-order lag of each torque;
    ``tyre_radius`` (right, left) [m] the true tyre radii (default r); ``payload_slots``
    empty payload bodies ``payload0`` ... (mass 0 until a simulation sets one);
    ``caster_radius`` defaults to min(0.04 m, r / 2)."""
    lay = mass_layout(params, wheel_mass=wheel_mass, chassis_box=chassis_box)
    r = lay["r"]
    caster_radius = min(CASTER_R, 0.5 * r) if caster_radius is None else float(caster_radius)
    _check_options(r, caster_x, caster_radius, timestep, integrator, tau_lag, payload_slots)
    tmax = math.inf if torque_max is None else float(torque_max)
    if not tmax > 0:
        raise ValueError(f"torque_max must be positive (N m), got {torque_max!r}")
    damp, fric = _pair("damping", damping), _pair("frictionloss", frictionloss)
    radii = (r, r) if tyre_radius is None else _pair("tyre_radius", tyre_radius)
    if min(radii) <= caster_radius:
        raise ValueError(f"tyre_radius must exceed the caster radius {caster_radius}, got {radii}")
    ch = lay["chassis"]
    ixx, iyy, izz = ch["inertia"]
    L = [
        f'<mujoco model="{name}">',
        f"  <!-- wmr-jax export (docs/mujoco.md): RobotParams {_summary(params)} -->",
        f'  <option timestep="{_n(timestep)}" integrator="{integrator}"/>',
        "  <worldbody>",
        '    <geom name="ground" type="plane" size="0 0 1" condim="1"/>',
        "    <!-- the robot: copy this body and the actuators into your own scene -->",
        f'    <body name="chassis" pos="0 0 {_n(r)}">',
        '      <freejoint name="root"/>',
        f'      <inertial pos="{_n(ch["com"][0])} {_n(ch["com"][1])} 0" mass="{_n(ch["mass"])}" '
        f'diaginertia="{_n(ixx)} {_n(iyy)} {_n(izz)}"/>',
        f'      <geom name="caster" type="sphere" size="{_n(caster_radius)}" '
        f'pos="{_n(caster_x)} 0 {_n(caster_radius - r)}" condim="1" mass="0"/>',
    ]
    L += _wheels(lay, radii, damp, fric, payload_slots)
    L += ["    </body>", "  </worldbody>", "  <actuator>"]
    L += _actuators(tmax, tau_lag, integrator)
    L += ["  </actuator>", "</mujoco>"]
    return "\n".join(L) + "\n"


def _summary(p: RobotParams) -> str:
    return ", ".join(
        f"{k}={float(getattr(p, k)) + 0.0:.6g}" for k in ("m", "K", "I", "Iw", "d", "b", "r", "K_y")
    )


def _check_options(r, caster_x, caster_radius, timestep, integrator, tau_lag, payload_slots):
    """ValueError naming the first option of ``to_mjcf`` that is out of range."""
    if not (isinstance(payload_slots, int) and payload_slots >= 0):
        raise ValueError(f"payload_slots must be an integer >= 0, got {payload_slots!r}")
    if not (math.isfinite(caster_x) and caster_x != 0 and 0 < caster_radius < r):
        raise ValueError(
            f"caster_x must be finite and non-zero, caster_radius in (0, r = {r}); got "
            f"{caster_x!r}, {caster_radius!r}"
        )
    if not (math.isfinite(timestep) and timestep > 0) or integrator not in (
        "RK4",
        "Euler",
        "implicitfast",
    ):
        raise ValueError(
            "timestep must be positive and integrator RK4|Euler|implicitfast, got "
            f"{timestep!r}, {integrator!r}"
        )
    if not (math.isfinite(tau_lag) and tau_lag >= 0):
        raise ValueError(f"tau_lag must be a non-negative number of seconds, got {tau_lag!r}")


def _wheels(lay: dict, radii, damp, fric, payload_slots: int) -> list:
    """The MJCF lines of the two wheel bodies and the empty payload bodies."""
    wh, r, b = lay["wheel"], lay["r"], lay["b"]
    L = []
    for i, (side, y) in enumerate((("right", -b / 2), ("left", b / 2))):
        L += [
            f'      <body name="{side}_wheel" pos="0 {_n(y)} {_n(radii[i] - r)}">',
            f'        <joint name="{side}" type="hinge" axis="0 1 0" '
            f'armature="{_n(wh["armature"])}" '
            f'damping="{_n(damp[i])}" frictionloss="{_n(fric[i])}"/>',
            f'        <inertial pos="0 0 0" mass="{_n(wh["mass"])}" '
            f'diaginertia="{_n(wh["transverse"])} {_n(wh["spin"])} {_n(wh["transverse"])}"/>',
            f'        <geom name="{side}_tyre" type="sphere" size="{_n(radii[i])}" mass="0"/>',
            "      </body>",
        ]
    return L + [
        f'      <body name="payload{k}" pos="0 0 0"><inertial pos="0 0 0" mass="0" '
        'diaginertia="0 0 0"/></body>'
        for k in range(payload_slots)
    ]


def _actuators(tmax: float, tau_lag: float, integrator: str) -> list:
    """The MJCF lines of the two torque actuators (limits, lag)."""
    lim = ""
    if not math.isinf(tmax):
        lim = (
            f' ctrllimited="true" ctrlrange="{_n(-tmax)} {_n(tmax)}" forcelimited="true" '
            f'forcerange="{_n(-tmax)} {_n(tmax)}"'
        )
    # MuJoCo's filterexact is exact under Euler and implicitfast only (not RK4, measured
    # in 4.2); filter under RK4 needs timestep < 2.8 tau_lag to be stable
    kind = "filter" if integrator == "RK4" else "filterexact"
    dyn = "" if tau_lag == 0 else f' dyntype="{kind}" dynprm="{_n(tau_lag)}"'
    return [
        f'    <general name="tau_{side[0]}" joint="{side}" gainprm="1" biastype="none"{dyn}{lim}/>'
        for side in ("right", "left")
    ]


def robot_and_limit(
    gains_path=None, *, robot: RobotParams | None = None, torque_max: float | None = None
) -> tuple[RobotParams, float | None]:
    """(robot, torque limit) of an MJCF export: ``robot`` if given, else the gains file's
    ``robot`` table (the true robot it was tuned on), else its ``nominal``, else Drishti;
    ``torque_max`` if given, else the gains file's ``limits.torque_max`` (absent or inf:
    None, no limit)."""
    from wmr_jax.io import load_gains_file
    from wmr_jax.io.export import _torque_max

    meta: dict = {}
    if gains_path is not None:
        meta = load_gains_file(gains_path)[1]
    if robot is None:
        for key in ("robot", "nominal"):
            if isinstance(meta.get(key), dict):
                where = f"gains file {str(gains_path)!r} {key}"
                robot = RobotParams.from_dict(meta[key], where=where)
                break
    robot = RobotParams.drishti() if robot is None else robot
    return robot, _torque_max(meta, torque_max)
