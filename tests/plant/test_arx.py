"""Tests of plant/arx.py: model 1 and 2 structures, regressors (17)-(20)."""

import numpy as np
import pytest
from scipy.signal import lfilter

from jitterloop.plant.arx import ArxStructure, arx_model


@pytest.mark.parametrize(
    "order, model, nb, names",
    [
        (1, 1, 1, ("a1", "b1")),  # eq. (13), regressor (17)
        (1, 2, 2, ("a1", "b1", "b2")),  # eq. (14), regressor (18)
        (2, 1, 2, ("a1", "a2", "b1", "b2")),  # eq. (15), regressor (19)
        (2, 2, 3, ("a1", "a2", "b1", "b2", "b3")),  # eq. (16), regressor (20)
    ],
)
def test_paper_models(order, model, nb, names):
    m = arx_model(order, model)
    assert (m.n, m.nb, m.size, m.names) == (order, nb, order + nb, names)


def test_regressor_layout():
    m = arx_model(2, 2)
    phi = m.regressor([0.5, -0.25, 99.0], [1.0, 2.0, 3.0, 99.0])  # extra history is ignored
    assert phi.tolist() == [-0.5, 0.25, 1.0, 2.0, 3.0]


def test_split_and_as_dict():
    m = arx_model(2, 2)
    A, B = m.split([-1.699, 0.848, 0.076, 0.072, 0.001])
    assert A.tolist() == [1.0, -1.699, 0.848]
    assert B.tolist() == [0.0, 0.076, 0.072, 0.001]
    assert m.as_dict([-1.699, 0.848, 0.076, 0.072, 0.001])["b3"] == 0.001


@pytest.mark.parametrize("order, model", [(1, 1), (1, 2), (2, 1), (2, 2), (3, 2)])
def test_regressor_and_split_agree_with_the_filter(order, model):
    """y(k) = phi(k) . theta is the difference equation A(q^-1) y = B(q^-1) u."""
    rng = np.random.default_rng(order * 10 + model)
    m = arx_model(order, model)
    poles = rng.uniform(-0.9, 0.9, size=order)
    theta = np.concatenate([np.poly(poles)[1:], rng.normal(size=m.nb)])
    A, B = m.split(theta)
    u = rng.normal(size=60)
    y = lfilter(B, A, u)
    depth = max(m.n, m.nb)
    for k in range(depth, u.size):
        phi = m.regressor(y[k - 1 :: -1][: m.n], u[k - 1 :: -1][: m.nb])
        assert phi @ theta == pytest.approx(y[k], rel=1e-12, abs=1e-12)


def test_bad_structures_raise():
    with pytest.raises(ValueError, match=r"valid models: 1.*2"):
        arx_model(1, 3)
    with pytest.raises(ValueError, match="n >= 1"):
        ArxStructure(0, 1)
    with pytest.raises(ValueError, match="nb >= 1"):
        ArxStructure(1, 0)
