"""Shared test helpers: small tuning configurations and CLI error checks."""

from __future__ import annotations

import json
import subprocess
import sys

import wmr_jax
from tuning.autotune import RunOptions, Scenarios
from tuning.cli import main
from tuning.tuners import Stopping

T_SHORT = 3.0  # s: the horizon of unit-test tuning runs


def small_problem(controller: str = "smctd", path: str = "circle", **kw) -> wmr_jax.Problem:
    return wmr_jax.Problem.build(path, controller, t_final=T_SHORT, sat="smooth", **kw)


def small_tune(
    *,
    steps=3,
    eval_every=1,
    out=None,
    seed=0,
    controller="smctd",
    tuner="adam",
    patience=12,
    min_delta=1e-3,
    checkpoint_every=5,
    resume=False,
    force=False,
    callback=None,
    plots=False,
    n=2,
    **kw,
) -> dict:
    """Keyword arguments of ``tuning.autotune`` for a tiny run (2 + 2 + 2 scenarios, 3 s)."""
    return dict(
        problem=small_problem(controller),
        tuner=tuner,
        scenarios=Scenarios(n_train=n, n_heldout=n, seed=seed),
        stopping=Stopping(
            steps=steps,
            eval_every=eval_every,
            patience=patience,
            min_delta=min_delta,
            checkpoint_every=checkpoint_every,
        ),
        run=RunOptions(
            out=out, resume=resume, force=force, progress=False, plots=plots, callback=callback
        ),
        **kw,
    )


def run_cli(argv, capsys):
    """Run the CLI: (exit code, stdout, stderr); argparse errors exit, library errors
    return their code."""
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def hide_mujoco(monkeypatch) -> None:
    """Make ``import mujoco`` fail for the rest of the test (the missing extra)."""
    import builtins

    real = builtins.__import__

    def no_mujoco(name, *a, **k):
        if name == "mujoco" or name.startswith("mujoco."):
            raise ImportError("No module named 'mujoco'")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_mujoco)


def one_line_error(capsys, argv) -> str:
    """Run the CLI, expect exit 2 and exactly one line on stderr; return it."""
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, (rc, err)
    assert err and len(err.splitlines()) == 1, err
    return err


def python_json(code: str, *args: str, env: dict, timeout: float, cwd=None):
    """Run ``python -c code ARGS`` in a fresh interpreter, expect exit 0 and return the
    JSON of its last line of output."""
    p = subprocess.run(
        [sys.executable, "-c", code, *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def plant_rhs(params, scenario, tau):
    """f(t, (q, eta)) -> (qdot, eta_dot) of ``wmr_jax.model.plant.make_plant`` under the held
    torque ``tau``: the plant in the (t, y) form of ``integrate.rk4_step``."""
    import jax.numpy as jnp

    from wmr_jax.model.plant import make_plant

    plant = make_plant(params, scenario)

    def f(t, y):
        q, eta = y
        state = tuple(q[i] for i in range(5)) + (eta[0], eta[1])
        d = plant.rhs(tau)(state, plant.exo(t))
        return jnp.stack(d[:5]), jnp.stack(d[5:])

    return f
