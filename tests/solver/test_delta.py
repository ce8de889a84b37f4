"""The regularized delta functions of the immersed-boundary coupling satisfy their defining
moment conditions for every offset of a point from the grid (Peskin 2002; Roma et al. 1999;
Yang et al. 2009)."""

import numpy as np
import pytest

from solver_fmu.config import BodyConfig, DeltaKind
from solver_fmu.errors import ConfigError
from solver_fmu.ib import DELTA_FUNCTIONS, interpolation_matrix

OFFSETS = np.linspace(0.0, 1.0, 41)


def _weights(kind: DeltaKind, f: float) -> tuple[np.ndarray, np.ndarray]:
    j = np.arange(-3, 4)
    return j, DELTA_FUNCTIONS[kind](f - j)


@pytest.mark.parametrize("kind", list(DeltaKind))
def test_partition_of_unity_and_zero_first_moment(kind):
    for f in OFFSETS:
        j, w = _weights(kind, f)
        assert w.sum() == pytest.approx(1.0, abs=1e-14)
        assert ((f - j) * w).sum() == pytest.approx(0.0, abs=1e-14)
        assert np.all(w >= 0)


def test_peskin4_even_odd_split_and_constant_square_sum():
    for f in OFFSETS:
        j, w = _weights(DeltaKind.PESKIN4, f)
        assert w[j % 2 == 0].sum() == pytest.approx(0.5, abs=1e-14)
        assert (w**2).sum() == pytest.approx(3.0 / 8.0, abs=1e-14)
    assert DELTA_FUNCTIONS[DeltaKind.PESKIN4](np.array([2.0, 2.5]))[0] == 0.0


def test_roma3_constant_square_sum_and_support():
    for f in OFFSETS:
        _, w = _weights(DeltaKind.ROMA3, f)
        assert (w**2).sum() == pytest.approx(0.5, abs=1e-14)
    assert np.all(DELTA_FUNCTIONS[DeltaKind.ROMA3](np.array([1.5, 1.9])) == 0.0)


def test_smooth3_is_roma3_averaged_over_one_cell_and_twice_differentiable():
    from scipy.integrate import quad

    roma = DELTA_FUNCTIONS[DeltaKind.ROMA3]
    smooth = DELTA_FUNCTIONS[DeltaKind.SMOOTH3]
    for r in (0.0, 0.2, 0.5, 0.75, 1.0, 1.3, 1.7, 1.95):
        ref = quad(lambda x: roma(np.array([x]))[0], r - 0.5, r + 0.5, points=[-1.5, -0.5, 0.5, 1.5],
                   epsabs=1e-14)[0]
        assert smooth(np.array([r]))[0] == pytest.approx(ref, abs=1e-13)
    # φ'' = φ_Roma(r + ½) − φ_Roma(r − ½) is continuous: no jump of the second difference quotient
    # at the break points 1 and 2 (Roma's own φ' jumps at 1.5)
    eps = 1e-4
    for r0 in (1.0, 2.0 - 2 * eps):
        r = r0 + eps * np.arange(-2, 3)
        d2 = np.diff(smooth(r), 2) / eps**2
        assert abs(d2[0] - d2[-1]) < 1e-2
    assert smooth(np.array([2.0, 2.5]))[0] == 0.0


@pytest.mark.parametrize("kind", list(DeltaKind))
def test_interpolation_reproduces_linear_fields_exactly(kind):
    h = 0.1
    x0, y0, shape = -1.0, -1.0, (21, 21)
    X, Y = np.meshgrid(x0 + h * np.arange(shape[0]), y0 + h * np.arange(shape[1]), indexing="ij")
    field = 0.3 + 2.0 * X - 1.5 * Y
    rng = np.random.default_rng(1)
    pts = rng.uniform(-0.6, 0.6, size=(50, 2))
    E = interpolation_matrix(pts, x0, y0, h, shape, kind)
    np.testing.assert_allclose(E @ field.ravel(), 0.3 + 2.0 * pts[:, 0] - 1.5 * pts[:, 1], atol=1e-12)


def test_unknown_delta_is_a_named_config_error():
    with pytest.raises(ConfigError, match="body.delta"):
        BodyConfig(delta="gaussian")
