"""Verification 2: a Lamb–Oseen vortex carried by a uniform stream, no body.

ω(x, t) = Γ/(4πν(t₀+t)) exp(−|x − x_c − U t|²/(4ν(t₀+t))) solves the full nonlinear equations;
the IF-HERK/LGF discretisation must reproduce it with second-order spatial accuracy.
"""

import numpy as np
import pytest

from solver_fmu.config import MotionConfig, SolverConfig
from solver_fmu.solver import Solver

NU_RE = 100.0  # ν = 1/Re
T0, T_END, GAMMA = 1.0, 0.4, 1.0


def lamb_oseen(X, Y, t, xc=0.0, yc=0.0, U=1.0):
    nu = 1.0 / NU_RE
    s2 = 4 * nu * (T0 + t)
    return GAMMA / (np.pi * s2) * np.exp(-((X - xc - U * t) ** 2 + (Y - yc) ** 2) / s2)


def run(h: float) -> float:
    # wake None: the analytic vortex lives on the grid; the far-wake buffer (tests/solver/test_wake.py)
    # would move its lateral skirt into blobs and out of this comparison
    cfg = SolverConfig(body=None, dx=h, domain=(-1.0, 1.6, -0.9, 0.9), crop=(-0.5, 1.0, -0.5, 0.5), wake=None,
                       motion=MotionConfig(kind="fixed"), start="rest", dt=0.2 * h, t_final=T_END)
    X, Y = np.meshgrid(-1.0 + h * np.arange(int(round(2.6 / h)) + 1),
                       -0.9 + h * np.arange(int(round(1.8 / h)) + 1), indexing="ij")
    s = Solver(cfg, initial_vorticity=lamb_oseen(X, Y, 0.0))
    s.advance(T_END)
    peak = lamb_oseen(s.t, 0.0, s.t)  # the centre has moved to x = U t
    return float(np.abs(s.omega - lamb_oseen(X, Y, s.t)).max() / peak)


def test_lamb_oseen_decay_and_advection_second_order():
    errors = [run(h) for h in (0.04, 0.02, 0.01)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert errors[-1] < 5e-3, errors
    assert np.all(orders > 1.9), (errors, orders)


def test_free_vortex_keeps_its_circulation():
    h = 0.04
    cfg = SolverConfig(body=None, dx=h, domain=(-1.0, 1.6, -0.9, 0.9), crop=(-0.5, 1.0, -0.5, 0.5), wake=None,
                       motion=MotionConfig(kind="fixed"), start="rest", dt=0.01, t_final=0.2)
    X, Y = np.meshgrid(-1.0 + h * np.arange(66), -0.9 + h * np.arange(46), indexing="ij")
    s = Solver(cfg, initial_vorticity=lamb_oseen(X, Y, 0.0))
    c0 = s.omega.sum() * h * h
    s.advance(0.2)
    assert s.omega.sum() * h * h == pytest.approx(c0, rel=1e-6)
