"""The robot as MuJoCo sees it, built with ``mujoco.MjSpec`` (MuJoCo's own builder, so the
model is valid by construction), for ``wmr export --format mjcf`` and the MuJoCo check of
``tuning/studies/mujoco_check.py`` (docs/mujoco.md). Needs the optional ``mujoco`` package
(``pip install "wmr-jax[mujoco]"``); without it every entry point raises a ValueError that
says so.

The model: a chassis free body, two hinge-jointed wheels (b apart on the axle, axis +y: a
positive rate rolls forward) driven by torque actuators (the torque acts between chassis
and wheel, as tau in eq. (9) of docs/model.md §2), and frictionless caster spheres
(condim 1) at the support points ``casters`` (x, y) [m, axle frame]. The tyres collide as
spheres of radius r: one contact point under the axle, as in the rolling constraints
(7)-(8) (a cylinder's line contact across its width adds a scrub torque against turning
that the reduced model has not got). Masses and inertias reproduce RobotParams
(docs/model.md §1): total mass m, centre of mass x_G = d - K/m ahead of the axle and
y_G = -K_y/m left of it (at height ``com_z`` above the floor, default the axle's), yaw
inertia I about P (parallel axis); each wheel is a solid disc of ``wheel_mass`` whose spin
inertia plus the hinge's ``armature`` (the gearbox-reflected rotor) is Iw. Roll and pitch
inertias, which the planar model has not got, come from a box of ``chassis_box`` (each at
least half the yaw inertia: MuJoCo refuses a body whose inertias break A + B >= C).

Names: the model is named after the robot; the wheel joints and their actuators carry the
names of ``wheel_joints`` = {"left": ..., "right": ...} (a URDF's joint names), else
``left_wheel`` and ``right_wheel``; the model's order is (right, left), as tau = (tau_r,
tau_l). Default classes ``wheel`` (hinge, armature, tyre contact), ``caster`` and
``motor`` (torque actuator, limits, lag) hold what the two wheels share. The torque limit
is the actuators' ``ctrlrange`` and ``forcerange``; the motor line (stall torque and
no-load speed at the wheel: the available torque is the band [-ts (1 + w/w0), ts (1 -
w/w0)]) is carried as ``<custom>`` numerics ``stall_torque`` and ``no_load_speed``
(MuJoCo's torque actuators cannot clip by speed: a simulation applies the band itself).

The robot file has no ``<option>``, floor or light: ``scene_xml`` writes the scene that
includes it, and ``to_mjcf`` / ``model`` give robot and scene as one model (the check's).
So the robot attaches to any scene with ``MjSpec.attach`` without an option conflict.
MuJoCo's writer prints 6 significant digits; every number is rewritten from the spec's
float64 values (``repr``: the shortest decimal that reads back to the same float64).
"""

from __future__ import annotations

import math

from wmr_jax.io import _mjcf_xml
from wmr_jax.io._mjcf_xml import INTEGRATORS, _mujoco, check_step, xml_of
from wmr_jax.model import support as _support
from wmr_jax.model.params import RobotParams

MISSING, log_to, scene_xml = _mjcf_xml.MISSING, _mjcf_xml.log_to, _mjcf_xml.scene_xml
CASTER_X, CASTER_R = -0.374, 0.04  # Drishti's caster position (paper) and sphere radius [m]
WHEEL_MASS_FRACTION = _support.WHEEL_MASS_FRACTION  # a wheel's share of m (no wheel_mass)
PAYLOAD_SLOTS = 0
SIDES = ("right", "left")  # the model's order: tau = (tau_r, tau_l)


def mass_layout(params: RobotParams, *, wheel_mass: float | None = None, chassis_box=None) -> dict:
    """The bodies' masses, centres of mass and inertias (SI) that make the whole robot
    ``params``: chassis (mass, COM (x, y), diag inertia) and each wheel (mass, spin and
    transverse inertia, armature). float32 fields enter as the shortest decimal that reads
    back to them (``RobotParams.to_dict``). ValueError when the wheels leave the chassis no
    positive mass or yaw inertia, or the rotor a negative armature."""
    p = params.validate().to_dict()
    m, K, I, Iw, d, b, r, Ky = (p[f] for f in ("m", "K", "I", "Iw", "d", "b", "r", "K_y"))
    x_g, y_g = d - K / m, -Ky / m  # COM relative to the axle midpoint Q
    i_g = I - m * ((x_g - d) ** 2 + y_g**2)  # yaw inertia about the COM
    mw = _support.wheel_mass(params) if wheel_mass is None else float(wheel_mass)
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
        "chassis": {"mass": mc, "com": (xc, yc), "inertia": (ixx, iyy, izz)},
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


OPTIONS = ("name", "torque_max", "casters", "caster_radius", "com_z", "wheel_joints", "motor",
           "wheel_mass", "chassis_box", "damping", "frictionloss", "tau_lag", "integrator",
           "tyre_radius", "payload_slots")  # fmt: skip


def _options(params: RobotParams, o: dict) -> dict:
    """The checked options of ``robot_spec`` (its docstring), defaults filled in;
    ValueError naming an unknown option or the first one out of range."""
    unknown = sorted(set(o) - set(OPTIONS))
    if unknown:
        raise ValueError(
            f"unknown MJCF option(s) {', '.join(unknown)}; known: {', '.join(OPTIONS)}"
        )
    lay = mass_layout(
        params, wheel_mass=o.pop("wheel_mass", None), chassis_box=o.pop("chassis_box", None)
    )
    r = lay["r"]
    casters = [tuple(map(float, c)) for c in (o.get("casters") or [(CASTER_X, 0.0)])]
    cr = o.get("caster_radius")
    cr = min(CASTER_R, 0.5 * r) if cr is None else float(cr)
    if not all(len(c) == 2 and all(map(math.isfinite, c)) and c[0] != 0 for c in casters):
        raise ValueError(f"casters must be finite (x, y) pairs [m] with x != 0, got {casters!r}")
    if not 0 < cr < r:
        raise ValueError(f"caster_radius must be in (0, r = {r}), got {cr!r}")
    slots, lag = o.get("payload_slots", PAYLOAD_SLOTS), float(o.get("tau_lag", 0.0))
    if not (isinstance(slots, int) and slots >= 0):
        raise ValueError(f"payload_slots must be an integer >= 0, got {slots!r}")
    if not (math.isfinite(lag) and lag >= 0):
        raise ValueError(f"tau_lag must be a non-negative number of seconds, got {lag!r}")
    if o.get("integrator", "RK4") not in INTEGRATORS:
        raise ValueError(f"integrator must be RK4|Euler|implicitfast, got {o['integrator']!r}")
    tmax = o.get("torque_max")
    tmax = math.inf if tmax is None else float(tmax)
    if not tmax > 0:
        raise ValueError(f"torque_max must be positive (N m), got {o.get('torque_max')!r}")
    radii = o.get("tyre_radius")
    radii = (r, r) if radii is None else _pair("tyre_radius", radii)
    if min(radii) <= cr:
        raise ValueError(f"tyre_radius must exceed the caster radius {cr}, got {radii}")
    zc = o.get("com_z")
    zc = r if zc is None else float(zc)
    if not (math.isfinite(zc) and zc > 0):
        raise ValueError(f"com_z must be a positive height above the floor [m], got {zc!r}")
    joints = o.get("wheel_joints") or {s: f"{s}_wheel" for s in SIDES}
    if set(joints) != set(SIDES) or len({joints["left"], joints["right"]}) != 2:
        raise ValueError(f"wheel_joints must name two joints {{left, right}}, got {joints!r}")
    motor = o.get("motor")
    if motor is not None and not all(math.isfinite(x) and x > 0 for x in map(float, motor)):
        raise ValueError(f"motor must be (stall_torque, no_load_speed) > 0, got {motor!r}")
    return dict(
        lay=lay, casters=casters, caster_radius=cr, payload_slots=slots, tau_lag=lag,
        integrator=o.get("integrator", "RK4"), torque_max=tmax, radii=radii, com_z=zc,
        joints=joints, motor=motor, name=str(o.get("name") or "wmr"),
        damping=_pair("damping", o.get("damping", 0.0)),
        frictionloss=_pair("frictionloss", o.get("frictionloss", 0.0)),
    )  # fmt: skip


def _defaults(mujoco, spec, o: dict) -> dict:
    """The default classes ``wheel``, ``caster`` and ``motor``."""
    wheel = spec.add_default("wheel", spec.default)
    wheel.joint.type, wheel.joint.axis = mujoco.mjtJoint.mjJNT_HINGE, [0.0, 1.0, 0.0]
    wheel.joint.armature = o["lay"]["wheel"]["armature"]
    wheel.geom.type, wheel.geom.condim, wheel.geom.mass = mujoco.mjtGeom.mjGEOM_SPHERE, 3, 0.0
    caster = spec.add_default("caster", spec.default)
    caster.geom.type, caster.geom.condim = mujoco.mjtGeom.mjGEOM_SPHERE, 1
    caster.geom.size, caster.geom.mass = [o["caster_radius"], 0.0, 0.0], 0.0
    motor = spec.add_default("motor", spec.default)
    act = motor.actuator
    act.gainprm[0], act.biastype = 1.0, mujoco.mjtBias.mjBIAS_NONE
    tmax = o["torque_max"]
    if not math.isinf(tmax):
        act.ctrllimited = act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange, act.forcerange = [-tmax, tmax], [-tmax, tmax]
    if o["tau_lag"] > 0:
        # MuJoCo's filterexact is exact under Euler and implicitfast only (not RK4, measured
        # in 4.2); filter under RK4 needs timestep < 2.8 tau_lag to be stable
        rk4 = o["integrator"] == "RK4"
        act.dyntype = mujoco.mjtDyn.mjDYN_FILTER if rk4 else mujoco.mjtDyn.mjDYN_FILTEREXACT
        act.dynprm[0] = o["tau_lag"]
    return {"wheel": wheel, "caster": caster, "motor": motor}


def _build(mujoco, spec, o: dict) -> None:
    """The robot's bodies, actuators and custom numerics, added to ``spec``."""
    lay, r = o["lay"], o["lay"]["r"]
    cls = _defaults(mujoco, spec, o)
    ch = lay["chassis"]
    body = spec.worldbody.add_body(name="chassis", pos=[0.0, 0.0, r])
    body.add_freejoint(name="root")
    body.explicitinertial, body.mass = True, ch["mass"]
    m, mw = ch["mass"] + 2 * lay["wheel"]["mass"], lay["wheel"]["mass"]
    zc = (m * o["com_z"] - 2 * mw * r) / ch["mass"]  # the whole robot's COM at com_z
    body.ipos, body.inertia = [*ch["com"], zc - r], list(ch["inertia"])
    for k, (x, y) in enumerate(o["casters"]):
        cr = o["caster_radius"]
        name = "caster" if len(o["casters"]) == 1 else f"caster{k}"
        body.add_geom(cls["caster"], name=name, pos=[x, y, cr - r])
    wh = lay["wheel"]
    for i, side in enumerate(SIDES):
        y = (-0.5 if side == "right" else 0.5) * lay["b"]
        w = body.add_body(name=f"{side}_wheel", pos=[0.0, y, o["radii"][i] - r])
        joint = w.add_joint(cls["wheel"], name=o["joints"][side])
        joint.damping[0], joint.frictionloss = o["damping"][i], o["frictionloss"][i]
        w.explicitinertial, w.mass, w.ipos = True, wh["mass"], [0.0, 0.0, 0.0]
        w.inertia = [wh["transverse"], wh["spin"], wh["transverse"]]
        w.add_geom(cls["wheel"], name=f"{side}_tyre", size=[o["radii"][i], 0.0, 0.0])
    for side in SIDES:
        spec.add_actuator(
            cls["motor"], name=o["joints"][side], target=o["joints"][side],
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
        )  # fmt: skip
    for k in range(o["payload_slots"]):  # welded, mass 0 until a simulation sets one
        slot = body.add_body(name=f"payload{k}", pos=[0.0, 0.0, 0.0])
        slot.explicitinertial, slot.mass, slot.ipos = True, 0.0, [0.0, 0.0, 0.0]
    if o["motor"] is not None:
        for key, v in zip(("stall_torque", "no_load_speed"), o["motor"], strict=True):
            spec.add_numeric(name=key, data=[float(v)], size=1)


def robot_spec(params: RobotParams, **options):
    """The ``mujoco.MjSpec`` of the robot ``params`` alone (no option, floor or light).

    Options: ``name`` (the model's name, default "wmr"); ``torque_max`` [N m per wheel]
    (None or inf: no limit); ``casters`` [(x, y), ...] [m, axle frame] (default Drishti's
    one caster 0.374 m behind the axle) and ``caster_radius`` (default min(0.04 m, r/2));
    ``com_z`` [m] the robot's centre of mass (wheels included) above the floor (default r);
    ``wheel_joints`` {"left", "right"} joint names; ``motor`` (stall_torque [N m],
    no_load_speed [rad/s]) at the wheel or None; ``wheel_mass`` [kg] and ``chassis_box``
    (lx, ly, lz) [m] (``mass_layout``); ``damping`` [N m s/rad] and ``frictionloss`` [N m]
    (a number or a (right, left) pair); ``tau_lag`` [s] > 0 a first-order torque lag
    (``dyntype`` filter under ``integrator`` RK4, filterexact otherwise); ``tyre_radius``
    (right, left) [m] (default r); ``payload_slots`` empty welded bodies ``payload0`` ...
    Raises ValueError naming the first bad option, or saying that mujoco is missing."""
    mujoco = _mujoco()
    o = _options(params, dict(options))
    spec = mujoco.MjSpec()
    spec.modelname = o["name"]
    _build(mujoco, spec, o)
    return spec


def scene_spec(params: RobotParams, *, timestep: float = 0.01, integrator: str = "RK4", **options):
    """The robot of ``robot_spec(params, **options)`` on a floor (condim 1: a contact
    takes its geoms' larger condim) under a light, with the ``<option>`` timestep [s] and
    integrator: the model the MuJoCo check runs."""
    mujoco = _mujoco()
    check_step(timestep, integrator)
    o = _options(params, dict(options, integrator=integrator))
    spec = mujoco.MjSpec()
    spec.modelname = o["name"]
    spec.option.timestep = float(timestep)
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
    spec.worldbody.add_light(name="light", pos=[0.0, 0.0, 3.0], dir=[0.0, 0.0, -1.0])
    spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 1.0], condim=1
    )
    _build(mujoco, spec, o)
    return spec


def model(params: RobotParams, **options):
    """The compiled ``mujoco.MjModel`` of ``scene_spec(params, **options)``."""
    with log_to(None):
        return scene_spec(params, **options).compile()


def _summary(params: RobotParams) -> str:
    p = params.validate().to_dict()
    return ", ".join(f"{k}={p[k]:.6g}" for k in ("m", "K", "I", "Iw", "d", "b", "r", "K_y"))


def to_mjcf(
    params: RobotParams, *, timestep: float = 0.01, integrator: str = "RK4", **options
) -> str:
    """The MJCF text of ``scene_spec``: robot, floor, light and option in one model."""
    spec = scene_spec(params, timestep=timestep, integrator=integrator, **options)
    return xml_of(spec, f"wmr-jax export (docs/mujoco.md): RobotParams {_summary(params)}")


def robot_xml(params: RobotParams, **options) -> str:
    """The MJCF text of ``robot_spec``: the robot alone, for ``scene_xml`` to include or a
    scene of your own to attach (``MjSpec.attach``)."""
    spec = robot_spec(params, **options)
    return xml_of(spec, f"wmr-jax export (docs/mujoco.md): RobotParams {_summary(params)}")


def plant_options(robot) -> dict:
    """The ``robot_spec`` options that a simulation of ``robot`` (a ``robot.Robot``, or
    None for Drishti) needs beyond RobotParams: its casters and centre-of-mass height."""
    opts: dict = {}
    if robot is not None and robot.casters:
        opts["casters"] = [tuple(c) for c in robot.casters]
    if robot is not None and robot.com_z is not None:
        opts["com_z"] = robot.com_z
    return opts


def _robot_options(robot) -> dict:
    """The ``robot_spec`` options a robot file states (``wmr_jax.model.robot.Robot``):
    name, casters, com_z, wheel joint names, the torque limit and the motor line."""
    opts: dict = {"name": robot.name or "wmr", **plant_options(robot)}
    if robot.wheel_joints:
        opts["wheel_joints"] = dict(zip(("left", "right"), robot.wheel_joints, strict=True))
    lim = robot.limits
    if math.isfinite(lim.torque_max):
        opts["torque_max"] = lim.torque_max
    if math.isfinite(lim.stall_torque):
        opts["motor"] = (lim.stall_torque, lim.no_load_speed)
    return opts


def export_target(gains_path=None, *, robot=None, torque_max=None) -> tuple:
    """(robot, ``robot_spec`` options) of an MJCF export: ``robot`` (a
    ``wmr_jax.model.robot.Robot``: a robot file's ``[robot]`` and ``[limits]``) if given,
    else the robot a gains file was tuned on (``wmr tune --robot``'s record), else its
    ``nominal``, else Drishti; the torque limit ``torque_max`` [N m] if given, else the
    robot's ``[limits] torque_max``, else the gains file's. ValueError naming the file and
    key of a bad record."""
    from wmr_jax.io import load_gains_file, tuned_for
    from wmr_jax.io.export import _torque_max

    meta = {} if gains_path is None else load_gains_file(gains_path)[1]
    opts: dict = {}
    rob = robot if robot is not None else tuned_for(meta, gains_path)["robot"]
    if rob is not None:
        params, opts = rob.params, _robot_options(rob)
    elif isinstance(meta.get("nominal"), dict):
        where = f"gains file {str(gains_path)!r} nominal"
        params = RobotParams.from_dict(meta["nominal"], where=where)
    else:
        params, opts = RobotParams.drishti(), {"name": "drishti"}
    tmax = opts.pop("torque_max", None)
    tmax = _torque_max(meta, torque_max if torque_max is not None else tmax)
    return params, dict(opts, torque_max=tmax)
