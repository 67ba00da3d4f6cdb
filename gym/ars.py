"""Augmented random search (Mania, Guy and Recht 2018, "Simple random search provides a
competitive approach to reinforcement learning", V1-t) on a linear policy over the vector env.

The policy is the state-feedback law the runtime controllers run,
``u = -K [x, x_dot, theta, theta_dot] - ki x_I`` with ``x_I`` the integral of the sensed
tracking error ``x - x_ref`` (forward Euler at the env step), the output limited to the motor
voltage limit, the integral frozen while saturated and pushing further (conditional
integration), and the motor's dead-zone compensation where the plant has friction. Learned
``(K, ki)`` are therefore a state-feedback design: :func:`save_design` writes them as a
design JSON that ``ballbeam simulate --controller FILE`` runs at 1 kHz.

Each iteration evaluates ``n_directions`` pairs ``theta +- nu delta`` (one sub-env each, one
episode each, the same seeds within a pair: common random numbers), keeps the ``top`` pairs
by ``max(r+, r-)``, and steps ``theta += alpha / (top sigma_R) sum (r+ - r-) delta``. The
parameters are searched in units of ``scale`` (V per m, m/s, rad, rad/s and per m s).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _backend as B
from .spaces import action_from_volts

__all__ = ["ARSConfig", "LinearPolicy", "ars", "evaluate", "save_design"]


@dataclass(frozen=True)
class ARSConfig:
    n_directions: int = 32
    top: int = 8
    step_size: float = 0.02
    exploration: float = 0.03
    iterations: int = 30
    scale: tuple = (100.0, 100.0, 100.0, 10.0, 100.0)   #: units of (K_x, K_xdot, K_theta, K_thetadot, ki)
    seed: int = 0


class LinearPolicy:
    """``u = -K obs - ki x_I`` for a batch of parameter rows (see the module docstring); the actions are
    ``u / v_max`` (:func:`~ballbeam.gym.spaces.action_from_volts`), the env's normalised space."""

    def __init__(self, params: np.ndarray, v_max: float, dt_s: float, deadzone=None):
        self.p = np.atleast_2d(np.asarray(params, dtype=float))
        self.v_max, self.dt_s, self.deadzone = float(v_max), float(dt_s), deadzone
        self.xi = np.zeros(self.p.shape[0])

    def __call__(self, obs: np.ndarray, ref: np.ndarray) -> np.ndarray:
        K, ki = self.p[:, :4], self.p[:, 4]
        u = -np.sum(K * obs, axis=1) - ki * self.xi
        u_sat = np.clip(u, -self.v_max, self.v_max)
        sat = np.sign(u - u_sat)
        err = obs[:, 0] - ref
        grow = (-ki * err) * sat > 0
        self.xi = np.where((sat != 0) & grow, self.xi, self.xi + self.dt_s * err)
        out = u_sat if self.deadzone is None else np.clip(self.deadzone(u_sat), -self.v_max, self.v_max)
        return action_from_volts(out[:, None], self.v_max)


def evaluate(venv, params: np.ndarray, seeds: list[int]) -> np.ndarray:
    """One episode's return for each parameter row (row i on sub-env i, reset with seeds[i])."""
    u = venv.unwrapped
    n = u.num_envs
    params = np.atleast_2d(params)
    assert params.shape[0] == n, "one parameter row per sub-env"
    comp = B.deadzone_many(u.rig_spec) if u.options.friction else None
    pol = LinearPolicy(params, u.v_max, u.options.env_step_s, comp)
    obs, info = venv.reset(seed=list(seeds))
    ret = np.zeros(n)
    live = np.ones(n, dtype=bool)
    while live.any():
        a = pol(obs, info["reference_m"])
        obs, r, term, trunc, info = venv.step(a)
        ret[live] += r[live]
        live &= ~(term | trunc)
    return ret


@dataclass
class ARSResult:
    params: np.ndarray                  #: physical (K_x, K_xdot, K_theta, K_thetadot, ki)
    history: list = field(default_factory=list)   #: mean return of the pairs per iteration


def ars(venv, cfg: ARSConfig = ARSConfig(), theta0: np.ndarray | None = None, log=None) -> ARSResult:
    """Run ARS on ``venv`` (``num_envs == 2 * n_directions``); returns the learned parameters."""
    n = venv.unwrapped.num_envs
    if n != 2 * cfg.n_directions or not 0 < cfg.top <= cfg.n_directions:
        raise ValueError(f"ARS needs num_envs = 2 * n_directions ({2 * cfg.n_directions}) and 0 < top <= n_directions")
    rng = np.random.default_rng(cfg.seed)
    scale = np.asarray(cfg.scale, dtype=float)
    theta = np.zeros(5) if theta0 is None else np.asarray(theta0, dtype=float) / scale
    res = ARSResult(params=theta * scale)
    for it in range(cfg.iterations):
        delta = rng.standard_normal((cfg.n_directions, 5))
        rows = np.concatenate([theta + cfg.exploration * delta, theta - cfg.exploration * delta]) * scale
        ep_seeds = rng.integers(0, 2**31 - 1, cfg.n_directions).tolist()
        r = evaluate(venv, rows, ep_seeds + ep_seeds)
        rp, rm = r[:cfg.n_directions], r[cfg.n_directions:]
        best = np.argsort(-np.maximum(rp, rm))[:cfg.top]
        sigma = np.std(np.concatenate([rp[best], rm[best]])) + 1e-12
        theta = theta + cfg.step_size / (cfg.top * sigma) * ((rp[best] - rm[best]) @ delta[best])
        res.history.append(float(np.mean(r)))
        res.params = theta * scale
        if log is not None:
            log(it, float(np.mean(r)), float(np.max(r)), res.params)
    return res


def save_design(path: str | Path, params: np.ndarray, spec, *, label: str = "ARS linear policy") -> Path:
    """Write learned ``(K, ki)`` as a design JSON ``ballbeam simulate --controller FILE`` loads.

    Refuses (FileExistsError) to overwrite a file; ValueError where the gains do not stabilise
    the linear model (their poles are what the file holds).
    """
    p = Path(path)
    if p.exists():
        raise FileExistsError(f"{p} exists; not overwritten")
    params = np.asarray(params, dtype=float)
    d = B.design_from_gains(spec, params[:4], float(params[4]), label=label)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(d, indent=2) + "\n", encoding="utf-8")
    return p
