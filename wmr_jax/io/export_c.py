"""The C99 export: a header with the gains, the nominal model and the law itself
(``wmr_smctd_init``, ``wmr_smctd_step``), and a test main replaying golden vectors.

The law is SMC-TD (37) or TDC as ``loop.closed_loop`` runs it (docs/model.md §4-5, the
same law as ``law_numpy.Law``): the wrapped heading error, the first step (the velocity
measured at it stands in for the previous one, the previous torque is 0), the hard or
smooth saturation of the gains file, the weighted (or literal) allocation through the
nominal model and the torque limit. Arithmetic is in ``WMR_REAL`` (double unless the
includer defines it, e.g. ``-DWMR_REAL=float``); WMR_MATH picks sinf, tanhf, ... for float
(a constant condition on sizeof: no <tgmath.h>, whose <complex.h> would define ``I``).
The arrays are ``static const`` and the functions ``static inline``, so the header can be
included in several translation units and compiles clean with ``-Wall -Wextra``.

The test main (``to_c_test``) includes the header (``WMR_HEADER``, default
"wmr_gains.h"), runs the law over the golden vectors and exits 0 when every torque is
within ``WMR_TEST_TOL`` N m: 1e-9 in double, ``float_tolerance`` in float
(-DWMR_REAL=float).
"""

from __future__ import annotations

import math

from wmr_jax._util import check_time_step
from wmr_jax.io import COORDINATES

# float builds (-DWMR_REAL=float) against the float64 golden vectors: the error has a part
# from rounding the inputs (1.7e-6 N m at most with torques near 1 N m) and one that grows
# with the torque carried from step to step (9.7e-6 N m at 25 N m, 3.9e-5 at 120 N m: about
# 2.7 float32 epsilons of it), measured over 324 exports (three robots, two gain sets,
# hard/smooth, weighted/literal, no limit or 5, 25, 120 N m, three seeds; docs/your_robot.md).
# The tolerance FLOAT_ABS + FLOAT_REL max |tau|: the worst measured is 0.32 of it
FLOAT_ABS = 5e-6
FLOAT_REL = 1e-6
DOUBLE_TOL = 1e-9
LAW_CONTROLLERS = ("smctd", "tdc")


def num(v: float) -> str:
    """A float as C, YAML 1.1 and YAML 1.2 all read as a double: the shortest repr that
    reads back, always with a '.' in the mantissa (1.0, 1.0e-05)."""
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"cannot export a non-finite value ({v})")
    s = repr(v)
    mant, _, exp = s.partition("e")
    if "." not in mant:
        mant += ".0"
    return mant + ("e" + exp if exp else "")


_num = num

_LAW = r"""
typedef struct {
    wmr_real qd_prev[5];  /* velocity measured at the previous step [m/s, rad/s] */
    wmr_real tau_prev[2]; /* torque returned by the previous step (after the limit) [N m] */
    int started;          /* 0 until the first step */
} wmr_smctd_state;

/* Reset: the next step is a first step. */
static inline void wmr_smctd_init(wmr_smctd_state *s)
{
    int i;
    for (i = 0; i < 5; i++) s->qd_prev[i] = WMR_R(0.0);
    s->tau_prev[0] = s->tau_prev[1] = WMR_R(0.0);
    s->started = 0;
}

/* x - 2 pi round(x / 2 pi): the heading error wrapped to [-pi, pi]. */
static inline wmr_real wmr_smctd_wrap(wmr_real x)
{
    return x - WMR_R(6.283185307179586) * WMR_MATH(round, x * WMR_R(0.15915494309189535));
}

static inline wmr_real wmr_smctd_sat(wmr_real x)
{
#if WMR_SAT_HARD
    return x > WMR_R(1.0) ? WMR_R(1.0) : (x < WMR_R(-1.0) ? WMR_R(-1.0) : x);
#else
    return WMR_MATH(tanh, x);
#endif
}

/* dtau = argmin sum_i w_i ((G dtau)_i - a_i)^2, G = S(phi) (S^T M_hat S)^-1 of the nominal
   model (weighted), or Iw a[3:5] (literal). */
static inline void wmr_smctd_alloc(wmr_real phi, const wmr_real a[5], wmr_real dtau[2])
{
#if WMR_ALLOC_WEIGHTED
    const wmr_real m = WMR_NOMINAL_M, K = WMR_NOMINAL_K, Ip = WMR_NOMINAL_I;
    const wmr_real Iw = WMR_NOMINAL_IW, d = WMR_NOMINAL_D, b = WMR_NOMINAL_B;
    const wmr_real r = WMR_NOMINAL_R, Ky = WMR_NOMINAL_K_Y;
    const wmr_real J = Ip + m * (d * d) - WMR_R(2.0) * K * d; /* yaw inertia about the axle */
    const wmr_real ar = WMR_R(0.5) * r, br = r / b;
    const wmr_real h11 = m * (ar * ar) + WMR_R(2.0) * Ky * ar * br + J * (br * br) + Iw;
    const wmr_real h22 = m * (ar * ar) - WMR_R(2.0) * Ky * ar * br + J * (br * br) + Iw;
    const wmr_real h12 = m * ar * ar - J * br * br;
    const wmr_real det = h11 * h22 - h12 * h12;
    const wmr_real i11 = h22 / det, i12 = -h12 / det, i22 = h11 / det;
    const wmr_real sn = WMR_MATH(sin, phi), cs = WMR_MATH(cos, phi), k = d / b;
    const wmr_real S1[5] = {r * (WMR_R(0.5) * cs - k * sn), r * (WMR_R(0.5) * sn + k * cs),
                            r / b, WMR_R(1.0), WMR_R(0.0)};
    const wmr_real S2[5] = {r * (WMR_R(0.5) * cs + k * sn), r * (WMR_R(0.5) * sn - k * cs),
                            -r / b, WMR_R(0.0), WMR_R(1.0)};
    wmr_real a11 = 0, a12 = 0, a22 = 0, b1 = 0, b2 = 0, dt;
    int i;
    for (i = 0; i < 5; i++) {
        const wmr_real g1 = S1[i] * i11 + S2[i] * i12, g2 = S1[i] * i12 + S2[i] * i22;
        a11 += WMR_W[i] * g1 * g1;
        a12 += WMR_W[i] * g1 * g2;
        a22 += WMR_W[i] * g2 * g2;
        b1 += WMR_W[i] * g1 * a[i];
        b2 += WMR_W[i] * g2 * a[i];
    }
    dt = a11 * a22 - a12 * a12;
    dtau[0] = (a22 * b1 - a12 * b2) / dt;
    dtau[1] = (a11 * b2 - a12 * b1) / dt;
#else
    (void)phi;
    dtau[0] = WMR_NOMINAL_IW * a[3];
    dtau[1] = WMR_NOMINAL_IW * a[4];
#endif
}

/* One control step at t_k: measured q, qd and the reference sample at t_k in; the wheel
   torques (right, left) [N m] to hold until t_k + td out. Call every WMR_TD seconds,
   after wmr_smctd_init. The first step uses its own qd as the previous one (the estimate
   (qd - qd_prev) / td is 0) and a previous torque of 0. */
static inline void wmr_smctd_step(wmr_smctd_state *s, const double q[5], const double qd[5],
                                  const double q_ref[5], const double qd_ref[5],
                                  const double qdd_ref[5], double tau[2])
{
    wmr_real target[5], dtau[2];
    int i;
    if (!s->started) {
        for (i = 0; i < 5; i++) s->qd_prev[i] = (wmr_real)qd[i];
        s->tau_prev[0] = s->tau_prev[1] = WMR_R(0.0);
        s->started = 1;
    }
    for (i = 0; i < 5; i++) {
        const wmr_real v = (wmr_real)qd[i], ed = v - (wmr_real)qd_ref[i];
        wmr_real e = (wmr_real)q[i] - (wmr_real)q_ref[i];
        if (i == 2) e = wmr_smctd_wrap(e);
        {
            const wmr_real sl = ed + WMR_LAM[i] * e; /* sliding variable (20) */
            const wmr_real a = (wmr_real)qdd_ref[i] - WMR_LAM[i] * ed
                               - WMR_SWITCH * WMR_PSI[i] * wmr_smctd_sat(sl / WMR_EPS[i]);
            target[i] = a - (v - s->qd_prev[i]) / WMR_TD; /* a* - qdd(t - td) (37) */
        }
        s->qd_prev[i] = v;
    }
    wmr_smctd_alloc((wmr_real)q[2], target, dtau);
    for (i = 0; i < 2; i++) {
        wmr_real t = s->tau_prev[i] + dtau[i];
#if WMR_HAS_TORQUE_MAX
        if (t > WMR_TORQUE_MAX) t = WMR_TORQUE_MAX;
        if (t < -WMR_TORQUE_MAX) t = -WMR_TORQUE_MAX;
#endif
        s->tau_prev[i] = t;
        tau[i] = (double)t;
    }
}
"""


def _arr(name: str, values) -> str:
    """A 1-D ``static const wmr_real`` array."""
    vals = ", ".join(f"WMR_R({_num(v)})" for v in values)
    return f"static const wmr_real {name}[{len(values)}] = {{{vals}}};"


def _arr2(name: str, rows) -> str:
    """A 2-D ``static const double`` array (also for one row)."""
    body = ",\n    ".join("{" + ", ".join(map(_num, r)) + "}" for r in rows)
    return f"static const double {name}[{len(rows)}][{len(rows[0])}] = {{\n    {body}}};"


def _check_law(golden: dict) -> None:
    if golden["controller"] not in LAW_CONTROLLERS:
        raise ValueError(
            f"the C export carries the SMC-TD / TDC law; controller {golden['controller']!r} "
            f"has no C law (use --format yaml for its gains and golden vectors)"
        )


def _sign_lines(signs) -> list:
    """The wheel joints' forward signs (the robot file's ``wheel_signs``; 1, 1 if not
    stated): the law works in the model's wheel sense (positive: forward)."""
    s = signs or {"left": 1, "right": 1}
    stated = "" if signs else " (not stated in the robot file: 1 assumed)"
    return [
        f"/* The wheel joints' forward signs{stated}: the law's wheel rates and torques are",
        "   the model's (positive: forward); a joint's effort = sign * torque, and the",
        "   model's wheel rate = sign * the joint's velocity (docs/import.md). */",
        f"#define WMR_WHEEL_SIGN_RIGHT WMR_R({_num(float(s['right']))})",
        f"#define WMR_WHEEL_SIGN_LEFT WMR_R({_num(float(s['left']))})",
    ]


def to_c_header(content: dict, golden: dict) -> str:
    """The header: configuration macros, the gains and the nominal model as ``static const
    wmr_real`` and the law. ``content``: export._content's gains, td, nominal."""
    _check_law(golden)
    c, tmax = content, golden["torque_max"]
    L = [
        f"/* wmr-jax export: the {golden['controller']} law (docs/model.md sections 4-5) with "
        "its gains and nominal model.",
        "   Coordinates: " + ", ".join(COORDINATES) + "; SI units. Arithmetic in WMR_REAL",
        "   (default double; -DWMR_REAL=float for a float build). */",
        "#ifndef WMR_GAINS_H",
        "#define WMR_GAINS_H",
        "",
        "#include <math.h>",
        "",
        "#ifndef WMR_REAL",
        "#define WMR_REAL double",
        "#endif",
        "typedef WMR_REAL wmr_real;",
        "#define WMR_R(x) ((wmr_real)(x))",
        "/* f(x) in wmr_real: the float function (sinf, ...) when wmr_real is float */",
        "#define WMR_MATH(fn, x) \\",
        "    (sizeof(wmr_real) == sizeof(float) ? (wmr_real)fn##f((float)(x)) \\",
        "                                       : (wmr_real)fn((double)(x)))",
        "",
        "#define WMR_N_COORD 5",
        f'#define WMR_CONTROLLER "{golden["controller"]}"',
        f'#define WMR_SAT "{golden["sat"]}"',
        f'#define WMR_ALLOC "{golden["alloc"]}"',
        f"#define WMR_SAT_HARD {int(golden['sat'] == 'hard')}",
        f"#define WMR_ALLOC_WEIGHTED {int(golden['alloc'] == 'weighted')}",
        f"#define WMR_SWITCH WMR_R({_num(0.0 if golden['controller'] == 'tdc' else 1.0)})",
        f"#define WMR_HAS_TORQUE_MAX {int(tmax is not None)}",
        *_sign_lines(c.get("wheel_signs")),
        f"static const wmr_real WMR_TD = WMR_R({_num(check_time_step('td', c['td']))}); /* s */",
    ]
    if tmax is not None:
        L.append(f"static const wmr_real WMR_TORQUE_MAX = WMR_R({_num(tmax)}); /* N m per wheel */")
    L += [_arr(f"WMR_{k.upper()}", v) for k, v in c["gains"].items()]
    L += [
        f"static const wmr_real WMR_NOMINAL_{k.upper()} = WMR_R({_num(v)});"
        for k, v in c["nominal"].items()
    ]
    L += [_LAW, "#endif /* WMR_GAINS_H */"]
    return "\n".join(L) + "\n"


_MAIN = r"""
int main(void)
{
    wmr_smctd_state s;
    double worst = 0.0;
    int k, j;
    wmr_smctd_init(&s);
    for (k = 0; k < WMR_TEST_N; k++) {
        double tau[2];
        wmr_smctd_step(&s, WMR_TEST_Q[k], WMR_TEST_QD[k], WMR_TEST_REF_Q[k],
                       WMR_TEST_REF_QD[k], WMR_TEST_REF_QDD[k], tau);
        for (j = 0; j < 2; j++) {
            const double err = fabs(tau[j] - WMR_TEST_TAU[k][j]);
            if (err > worst || err != err) worst = err != err ? HUGE_VAL : err;
            printf("step %d tau[%d] = %.17g (golden %.17g, error %.3g)\n", k, j, tau[j],
                   WMR_TEST_TAU[k][j], err);
        }
    }
    printf("%s build (%d-byte real): worst error %.3g N m, tolerance %.3g N m\n",
           sizeof(wmr_real) == sizeof(double) ? "double" : "float", (int)sizeof(wmr_real),
           worst, WMR_TEST_TOL);
    return worst <= WMR_TEST_TOL ? 0 : 1;
}
"""


def to_c_test(golden: dict, *, header: str = "wmr_gains.h") -> str:
    """A C99 test main: the golden vectors as arrays, run through the header's law from
    ``wmr_smctd_init``; exits 0 when every torque is within WMR_TEST_TOL."""
    _check_law(golden)
    if '"' in header or "\n" in header:
        raise ValueError(f"header name must not contain quotes or newlines: {header!r}")
    steps, ftol = golden["steps"], float_tolerance(golden)
    cases = ", ".join(f"{k}: {v}" for k, v in golden_cases(golden).items())
    L = [
        "/* wmr-jax export: golden vectors of the law in the header WMR_HEADER, computed by the",
        "   JAX controller in float64; " + cases + ".",
        "   cc -std=c99 -Wall -Wextra -Werror test.c -lm && ./a.out  (add -DWMR_REAL=float for",
        f"   float). Tolerance: {DOUBLE_TOL:g} N m in double, {ftol:.3g} N m in float "
        f"({FLOAT_ABS:g} + {FLOAT_REL:g} max |tau|). */",
        "#include <math.h>",
        "#include <stdio.h>",
        "",
        "#ifndef WMR_HEADER",
        f'#define WMR_HEADER "{header}"',
        "#endif",
        "#include WMR_HEADER",
        "",
        "#ifndef WMR_TEST_TOL",
        f"#define WMR_TEST_TOL (sizeof(wmr_real) == sizeof(double) ? {_num(DOUBLE_TOL)} "
        f": {_num(ftol)})",
        "#endif",
        f"#define WMR_TEST_N {len(steps)}",
    ]
    for k in ("q", "qd", "ref_q", "ref_qd", "ref_qdd", "tau"):
        L.append(_arr2(f"WMR_TEST_{k.upper()}", [s[k] for s in steps]))
    L.append(_MAIN)
    return "\n".join(L)


def float_tolerance(golden: dict) -> float:
    """The float build's tolerance [N m] for these golden vectors (see FLOAT_ABS)."""
    return FLOAT_ABS + FLOAT_REL * max(abs(v) for s in golden["steps"] for v in s["tau"])


def golden_cases(golden: dict) -> dict:
    """Which branches of the law the golden vectors reach: the first step, steps whose raw
    heading error exceeds pi (the wrap), steps whose command the limit clipped."""
    wrap = sum(abs(s["q"][2] - s["ref_q"][2]) > math.pi for s in golden["steps"])
    limit = sum(s["tau"] != s["tau_cmd"] for s in golden["steps"])
    return {"first step": 1, "heading wraps": int(wrap), "limited steps": int(limit)}
