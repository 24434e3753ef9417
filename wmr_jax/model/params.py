"""Robot parameters (eq. (9)): a NamedTuple pytree with eager validation.

Coordinates q = (x_c, y_c, phi, theta_r, theta_l); (x_c, y_c) is a fixed body point P at
distance ``d`` ahead of the axle midpoint Q along the body x-axis (the tracked point).

The kinetic energy is
    T = 1/2 m (xd^2 + yd^2) + phid [K (xd sin phi - yd cos phi) + K_y (xd cos phi + yd sin phi)]
        + 1/2 I phid^2 + 1/2 Iw (thd_r^2 + thd_l^2),
which for K_y = 0 is exactly the paper's M and V. With the centre of mass G at body offset
(g_x, g_y) from P: K = -m g_x, K_y = -m g_y, I = I_G + m (g_x^2 + g_y^2). A payload placed
off the body x-axis makes K_y non-zero; the paper's model has no such term.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np

from wmr_jax._util import _fmt, as_float, is_concrete
from wmr_jax.model._robot_file import _FIELDS, BOUNDS  # noqa: F401 (BOUNDS: public)


class _Fields(NamedTuple):
    m: jax.Array
    K: jax.Array
    I: jax.Array
    Iw: jax.Array
    d: jax.Array
    b: jax.Array
    r: jax.Array
    K_y: jax.Array = 0.0


def _is_data(x) -> bool:
    """A user's input or an array (converted and checked), not a placeholder that JAX
    unflattens a tree with (object(), None, a dtype, a ShapeDtypeStruct, ...)."""
    return isinstance(x, (int, float, complex, str, bytes, list, np.ndarray, np.generic, jax.Array))


def _checked(cls, vals) -> "RobotParams":
    """The fields converted to the working float dtype (``as_float``: ValueError naming a
    field that is not numbers) and, when concrete, validated."""
    vals = tuple(as_float(v, f"RobotParams.{f}") for f, v in zip(_FIELDS, vals, strict=True))
    return _Fields.__new__(cls, *vals).validate()


class RobotParams(_Fields):
    """Rigid-body parameters of the differential-drive WMR (SI units).

    Attributes:
        m: total mass [kg] (chassis, wheels, rotors).
        K: first moment coupling of eq. (9), K = m (d - x_G) [kg m] (x_G: COM ahead of
            the axle).
        I: yaw inertia about the reference point P [kg m^2].
        Iw: wheel spin inertia incl. gearbox-reflected rotor inertia [kg m^2].
        d: reference point P ahead of the axle midpoint [m].
        b: axle length (wheel separation) [m].
        r: wheel radius [m].
        K_y: lateral first moment, K_y = -m g_y [kg m]; 0 for a laterally centred robot.

    A NamedTuple pytree. Constructed with any field that is not a JAX array (Python or
    numpy numbers), the fields are converted to the working float dtype and validated
    (``validate``; traced fields are converted, not checked). A tree whose fields are all
    JAX arrays or placeholders (object(), None, ShapeDtypeStruct) is kept as is: that is
    how JAX rebuilds the pytree (the outputs of jit/vmap/grad, ``tree_map``; a gradient or
    ``zeros_like`` is no robot); ``validate()`` checks it on demand. ``_replace`` always
    converts and validates.
    """

    __slots__ = ()

    def __new__(cls, m, K, I, Iw, d, b, r, K_y=0.0):  # noqa: E741 - the paper's symbol
        vals = (m, K, I, Iw, d, b, r, K_y)
        if all(isinstance(v, jax.Array) or not _is_data(v) for v in vals):
            return super().__new__(cls, *vals)  # rebuilt by JAX (or traced): as is
        return _checked(cls, vals)

    def _replace(self, **kw) -> "RobotParams":
        return _checked(type(self), tuple(super()._replace(**kw)))

    # -- validation -------------------------------------------------------------------
    def validate(self) -> "RobotParams":
        """Raise ValueError naming the field for NaN or non-physical values."""
        vals = {f: getattr(self, f) for f in _FIELDS}
        if not all(is_concrete(v) for v in vals.values()):
            return self
        arr = {f: np.asarray(v, dtype=float) for f, v in vals.items()}
        for f in _FIELDS:
            if not np.all(np.isfinite(arr[f])):
                raise ValueError(f"RobotParams.{f} must be finite, got {_fmt(arr[f])}")
        for f, (_, _, _, c) in BOUNDS.items():
            if c != "real" and np.any(arr[f] <= 0 if c == "positive" else arr[f] < 0):
                noun = "positive" if c == "positive" else "non-negative"
                raise ValueError(f"RobotParams.{f} must be {noun}, got {_fmt(arr[f])}")
        for f, (lo, hi, unit, _) in BOUNDS.items():
            if np.any(arr[f] < lo) or np.any(arr[f] > hi):
                raise ValueError(
                    f"RobotParams.{f} = {_fmt(arr[f])} {unit} is not physical: it must be "
                    f"in [{lo:g}, {hi:g}] {unit}"
                )
        det = arr["m"] * arr["I"] - arr["K"] ** 2 - arr["K_y"] ** 2
        if np.any(det <= 0):
            raise ValueError(
                "RobotParams: m*I must exceed K**2 + K_y**2 (positive-definite inertia), "
                f"got m*I - K^2 - K_y^2 = {_fmt(det)}"
            )
        return self

    # -- derived quantities about the axle midpoint Q -----------------------------------
    @property
    def J(self):
        """Yaw inertia about the axle midpoint Q: I + m d^2 - 2 K d."""
        return self.I + self.m * self.d**2 - 2.0 * self.K * self.d

    @property
    def mx(self):
        """First moment of mass about Q along the body x-axis: m x_G = m d - K."""
        return self.m * self.d - self.K

    @classmethod
    def from_com(cls, *, m, x_com, y_com=0.0, I_com, Iw, d, b, r) -> "RobotParams":
        """Build from a centre of mass at (x_com, y_com) ahead/left of the axle midpoint."""
        gx, gy = x_com - d, y_com
        return cls(m=m, K=-m * gx, I=I_com + m * (gx**2 + gy**2), Iw=Iw, d=d, b=b, r=r, K_y=-m * gy)

    # -- files ---------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, table: dict, *, where: str = "[robot]") -> "RobotParams":
        """Build from a ``[robot]`` table: RobotParams field names or physical quantities.

        Field form: m, K, I, Iw, d, b, r (and K_y, default 0). Physical form (SI units,
        docs/your_robot.md): mass [kg], com_x [m] (COM ahead of the axle midpoint),
        com_y [m] (left of it, default 0), inertia_com [kg m^2] (yaw, about the COM),
        wheel_inertia [kg m^2] (each wheel, spin axis), optional rotor_inertia [kg m^2] with
        gear_ratio [-] (adds rotor_inertia * gear_ratio^2 to wheel_inertia), wheel_radius
        [m], track_width [m] (wheel separation), point_offset [m] (tracked point ahead of
        the axle, default 0), optional caster_x [m] (caster position, negative = behind the
        axle; if given, the COM must lie inside the wheel/caster support triangle).
        Optional string keys: name, notes. Errors are ValueErrors naming ``where`` and the key.
        """
        from wmr_jax.model._robot_file import params_kwargs

        kw = params_kwargs(table, where)
        try:
            return cls(**kw)
        except ValueError as e:  # a field's bound: say which file/table
            raise ValueError(f"{where}: {e}") from None

    @classmethod
    def from_toml(cls, path, *, table: str = "robot") -> "RobotParams":
        """The rigid body of the ``[table]`` (default ``[robot]``) of a TOML file
        (``from_dict`` format). A robot file's ``[limits]`` and ``[uncertainty]`` and its
        support keys are not part of RobotParams: ``wmr_jax.load_robot`` reads the whole
        file (a ``Robot``); a file that has them warns, naming what this leaves out."""
        from wmr_jax._files import read_toml
        from wmr_jax.model._robot_file import dropped_by_body, read_toml_table

        doc = read_toml(path, "robot file")
        body = read_toml_table(path, table, doc)
        dropped_by_body(path, table, doc)
        return cls.from_dict(body, where=f"{path}: [{table}]")

    def to_dict(self) -> dict:
        """The fields as plain floats (unbatched parameters only); float32 fields become the
        shortest decimal that reads back to the same float32 (0.1, not 0.10000000149)."""
        from wmr_jax._util import clean_float

        return {f: clean_float(getattr(self, f), f"RobotParams.{f}") + 0.0 for f in _FIELDS}

    @classmethod
    def drishti(cls) -> "RobotParams":
        """CSIR-CMERI 'Drishti' as in the paper, with documented estimates.

        From the paper: r = 0.096 m, b = 0.414 m, nominal mass 35 kg, two 90 W motors with
        91:1 gearboxes, a caster 0.374 m behind the axle.
        Estimates (the paper defers to its ref. [14]):
        - COM 0.05 m behind the axle (inside the wheel/caster support triangle), centred;
        - chassis yaw inertia about the COM from a 0.60 m x 0.50 m box of 35 kg:
          35 (0.60^2 + 0.50^2) / 12 = 1.779 kg m^2;
        - reference point P at d = 0.10 m ahead of the axle, so x_c, y_c are directly
          actuated (docs/model.md §5) -> K = m (d - x_G) = 5.25 kg m,
          I = 1.779 + 35 * 0.15^2 = 2.567 kg m^2;
        - Iw = solid 1.5 kg wheel (0.5 * 1.5 * 0.096^2 = 0.0069) + rotor 1.42e-5 kg m^2
          reflected through 91:1 (1.42e-5 * 91^2 = 0.1176) = 0.1245 kg m^2.
        """
        return cls.from_com(
            m=35.0,
            x_com=-0.05,
            I_com=35.0 * (0.60**2 + 0.50**2) / 12.0,
            Iw=0.0069 + 1.42e-5 * 91.0**2,
            d=0.10,
            b=0.414,
            r=0.096,
        )
