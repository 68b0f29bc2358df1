"""Tests of services/nodes/pole_placement.py: the Diophantine design of section 2.2."""

import numpy as np
import pytest

from jitterloop.services.nodes.pole_placement import (
    DESIGN_PRESETS,
    Controller,
    DesignSpec,
    SingularDesign,
    continuous_poly,
    design,
    design_spec,
    sylvester,
)


def _padd(*polys):
    """Sum of polynomials in q^-1 (coefficient arrays, lowest power first)."""
    out = np.zeros(max(p.size for p in polys))
    for p in polys:
        out[: p.size] += p
    return out


def _random_real_poly(rng, roots_n, radius):
    """Monic polynomial in q^-1 with random real / conjugate-pair roots inside ``radius``."""
    roots = []
    while len(roots) < roots_n:
        if roots_n - len(roots) >= 2 and rng.random() < 0.5:
            z = radius * np.sqrt(rng.random()) * np.exp(1j * rng.uniform(0.2, 3.0))
            roots += [z, np.conj(z)]
        else:
            roots.append(rng.uniform(-radius, radius))
    return np.atleast_1d(np.real(np.poly(roots))), np.array(roots)


def _random_case(rng, n, model):
    """Random stable A, well separated B with B(1) away from 0, and a stable Acl."""
    nb = n + model - 1
    while True:
        A, a_roots = _random_real_poly(rng, n, 0.95)
        b_roots = rng.uniform(-1.5, 0.8, size=nb - 1)  # B may be non-minimum phase
        B = np.concatenate([[0.0], rng.uniform(0.2, 1.0) * np.atleast_1d(np.poly(b_roots))])
        targets = np.concatenate([a_roots, [1.0]])  # roots of A (1 - q^-1)
        if b_roots.size and np.min(np.abs(targets[:, None] - b_roots[None, :])) < 0.15:
            continue
        break
    # Acl degree <= n + nb, padded with at most two poles at 0 (a root of multiplicity m
    # at the origin is only found to eps^(1/m) by np.roots)
    deg = rng.integers(max(1, n + nb - 2), n + nb + 1)
    m = rng.integers(0, deg + 1)
    Am, _ = _random_real_poly(rng, m, 0.9)
    Ao, _ = _random_real_poly(rng, deg - m, 0.6)
    return A, B, DesignSpec(Am, Ao)


CASES = [(n, model, seed) for n in (1, 2, 3) for model in (1, 2) for seed in range(4)]


@pytest.mark.parametrize("n, model, seed", CASES)
def test_closed_loop_is_am_ao(n, model, seed):
    rng = np.random.default_rng(1000 * n + 100 * model + seed)
    A, B, spec = _random_case(rng, n, model)
    c = design(A, B, spec)
    nb = B.size - 1
    assert c.R.size == nb + 1 and c.S.size == n + 1 and c.R[0] == 1.0
    closed = _padd(np.convolve(A, c.R), np.convolve(B, c.S))
    target = np.zeros(closed.size)
    target[: spec.Acl.size] = spec.Acl
    np.testing.assert_allclose(closed, target, rtol=0, atol=1e-9)
    # roots (in z): those of Am Ao, plus poles at the origin for the padding
    r_closed = np.roots(closed)
    pad = closed.size - spec.Acl.size
    small = np.argsort(np.abs(r_closed))[:pad]
    assert np.all(np.abs(r_closed[small]) < 1e-6)
    r_closed = np.delete(r_closed, small)
    r_target = np.roots(spec.Acl)
    assert r_closed.size == r_target.size
    for z in r_target:  # match each target root to a distinct closed-loop root
        i = np.argmin(np.abs(r_closed - z))
        assert abs(r_closed[i] - z) < 1e-5
        r_closed = np.delete(r_closed, i)
    # integral action and unit static gain of T B / (A R + B S) at q = 1
    assert abs(c.R.sum()) < 1e-12
    assert np.convolve(c.T, B).sum() / closed.sum() == pytest.approx(1.0, rel=1e-9)
    np.testing.assert_allclose(c.T / c.T[0], spec.Ao, rtol=1e-12)


@pytest.mark.parametrize("offset", [0.0, 1e-12])
def test_near_common_factor_is_singular(offset):
    A = np.array([1.0, -0.5])
    B = np.concatenate([[0.0], 0.3 * np.poly([0.5 + offset])])  # shares the pole of A
    with pytest.raises(SingularDesign, match="singular"):
        design(A, B, design_spec("first", 2.8))


def test_zero_at_one_and_zero_gain_are_singular():
    spec = design_spec("first", 2.8)
    with pytest.raises(SingularDesign):
        design([1.0, -0.869], [0.0, 0.2, -0.2], spec)  # B(1) = 0: cancels the integrator
    with pytest.raises(SingularDesign):
        design([1.0, -0.869], [0.0, 0.0], spec)
    with pytest.raises(SingularDesign), np.errstate(invalid="ignore"):
        design([1.0, np.nan], [0.0, 0.104, 0.031], spec)  # model 2: A enters the Sylvester matrix


def test_non_finite_estimate_is_singular_for_model_1():
    with pytest.raises(SingularDesign):
        design([1.0, np.nan], [0.0, 0.131], design_spec("first", 2.8))


def test_well_separated_factor_is_not_singular():
    A = np.array([1.0, -0.5])
    B = np.concatenate([[0.0], 0.3 * np.poly([0.3])])
    design(A, B, design_spec("first", 2.8))


def test_rcond_sets_the_threshold():
    A = np.array([1.0, -0.5])
    B = np.concatenate([[0.0], 0.3 * np.poly([0.5 + 1e-4])])
    spec = design_spec("first", 2.8)
    design(A, B, spec)  # default rcond = 1e-9: solvable
    with pytest.raises(SingularDesign):
        design(A, B, spec, rcond=0.5)


def test_bad_structures_raise():
    spec = design_spec("second", 0.33)
    with pytest.raises(ValueError, match="at least one sample of delay"):
        design([1.0, -0.869], [0.1, 0.131], design_spec("first", 2.8))
    with pytest.raises(ValueError, match="exceed"):
        design([1.0, -0.869], [0.0, 0.131], spec)  # degree-4 Acl, 2 unknowns


def test_sylvester_layout():
    # A (1 - q^-1) = 1 - 1.5 q^-1 + 0.5 q^-2, B = 2 q^-1 + 3 q^-2, R' of degree 1, S of degree 1
    M = sylvester(np.array([1.0, -1.5, 0.5]), np.array([0.0, 2.0, 3.0]), 1, 1)
    assert M.tolist() == [[1.0, 2.0, 0.0], [-1.5, 3.0, 2.0], [0.5, 0.0, 3.0]]


# -- the paper's first-order controllers, eq. (21) and (22) -----------------------------


H1 = 2.8
A_OBS = np.exp(-0.4 * H1)
A_M = np.exp(-0.2 * H1)
THETA1 = (-0.869, 0.131)  # Table 3, model 1


def test_design_spec_first_order():
    spec = design_spec("first", H1)
    np.testing.assert_allclose(spec.Am, [1.0, -A_M], rtol=1e-14)
    np.testing.assert_allclose(spec.Ao, [1.0, -A_OBS], rtol=1e-14)
    np.testing.assert_allclose(spec.Acl, np.convolve([1.0, -A_M], [1.0, -A_OBS]), rtol=1e-14)


def test_design_spec_second_order():
    h = 0.33
    spec = design_spec("second", h)
    for poly, wn in ((spec.Am, 1.8), (spec.Ao, 3.6)):
        z = np.roots(poly)
        s = np.log(z) / h
        np.testing.assert_allclose(np.abs(s), wn, rtol=1e-12)  # bandwidth
        np.testing.assert_allclose(-s.real / np.abs(s), 0.7, rtol=1e-12)  # damping
        assert np.isrealobj(poly)
    with pytest.raises(ValueError, match="valid designs: first, second"):
        design_spec("third", 1.0)
    assert set(DESIGN_PRESETS) == {"first", "second"}


def test_continuous_poly_maps_s_to_z():
    np.testing.assert_allclose(continuous_poly([-0.2], 2.8), [1.0, -np.exp(-0.56)], rtol=1e-14)
    p = continuous_poly([-1 + 2j, -1 - 2j], 0.5)
    np.testing.assert_allclose(np.sort_complex(np.roots(p)),
                               np.sort_complex(np.exp(np.array([-1 + 2j, -1 - 2j]) * 0.5)), rtol=1e-12)


def test_model_1_is_eq_21():
    a1, b1 = THETA1
    c = design([1.0, a1], [0.0, b1], design_spec("first", H1))
    assert c.R.tolist() == [1.0, -1.0]  # ... + u(k-1)
    assert c.S.shape == (2,)  # s10 y(k) + s11 y(k-1)
    assert c.T.shape == (2,)
    assert c.T[1] / c.T[0] == pytest.approx(-A_OBS, rel=1e-13)  # t10 (r(k) - a_obs r(k-1))
    assert c.T[0] == pytest.approx((1 - A_M) / b1, rel=1e-13)


def test_model_2_is_eq_22():
    c = design([1.0, -0.866], [0.0, 0.104, 0.031], design_spec("first", H1))  # Table 3, rd75 model 2
    assert c.R.shape == (3,) and c.S.shape == (2,) and c.R[0] == 1.0
    r21 = -c.R[2]
    assert c.R[1] == pytest.approx(r21 - 1, rel=1e-13)  # - (r21 - 1) u(k-1) + r21 u(k-2)
    assert abs(r21) > 1e-3  # the extra zero really enters R
    assert c.T[1] / c.T[0] == pytest.approx(-A_OBS, rel=1e-13)
    assert c.T[0] == pytest.approx((1 - A_M) / (0.104 + 0.031), rel=1e-13)


def _sympy_solution(model):
    """Solve A (1 - x) R' + B S = (1 - am x)(1 - ao x) symbolically, x = q^-1."""
    sp = pytest.importorskip("sympy")  # not in pyproject's test extra yet
    x, a, am, ao = sp.symbols("x a a_m a_o")
    s0, s1, r1 = sp.symbols("s0 s1 r1")
    if model == 1:
        b = sp.symbols("b1")
        Bq, Rp, unknowns = b * x, 1, (s0, s1)
        bs = (b,)
    else:
        b1, b2 = sp.symbols("b1 b2")
        Bq, Rp, unknowns = b1 * x + b2 * x**2, 1 + r1 * x, (r1, s0, s1)
        bs = (b1, b2)
    lhs = (1 + a * x) * (1 - x) * Rp + Bq * (s0 + s1 * x)
    rhs = (1 - am * x) * (1 - ao * x)
    eqs = sp.Poly(sp.expand(lhs - rhs), x).all_coeffs()
    sol = sp.solve(eqs, unknowns, dict=True)
    assert len(sol) == 1
    return sol[0], (a, am, ao) + bs, unknowns


def test_model_1_coefficients_match_sympy():
    sol, symbols, (s0, s1) = _sympy_solution(1)
    sp = pytest.importorskip("sympy")
    a, am, ao, b = symbols
    # closed forms: s0 = (1 - a - am - ao) / b, s1 = (a + am ao) / b
    assert sp.simplify(sol[s0] - (1 - a - am - ao) / b) == 0
    assert sp.simplify(sol[s1] - (a + am * ao) / b) == 0
    values = {a: THETA1[0], b: THETA1[1], am: A_M, ao: A_OBS}
    c = design([1.0, THETA1[0]], [0.0, THETA1[1]], design_spec("first", H1))
    np.testing.assert_allclose(c.S, [float(sol[s0].subs(values)), float(sol[s1].subs(values))], rtol=1e-12)


def test_model_2_coefficients_match_sympy():
    sol, symbols, (r1, s0, s1) = _sympy_solution(2)
    a, am, ao, b1, b2 = symbols
    theta = (-0.866, 0.104, 0.031)
    values = {a: theta[0], b1: theta[1], b2: theta[2], am: A_M, ao: A_OBS}
    c = design([1.0, theta[0]], [0.0, theta[1], theta[2]], design_spec("first", H1))
    r = float(sol[r1].subs(values))
    np.testing.assert_allclose(c.R, [1.0, r - 1.0, -r], rtol=1e-12)
    np.testing.assert_allclose(c.S, [float(sol[s0].subs(values)), float(sol[s1].subs(values))], rtol=1e-12)


# -- the control law ---------------------------------------------------------------------


def test_control_law_is_r_u_equals_t_r_minus_s_y():
    c = Controller(np.array([1.0, 0.5, -1.5]), np.array([2.0, -1.0]), np.array([3.0, 0.25]))
    r, y, u = [1.0, 2.0, 9.0], [0.5, -0.5, 9.0], [4.0, 8.0, 9.0]
    expected = (3.0 * 1.0 + 0.25 * 2.0) - (2.0 * 0.5 - 1.0 * -0.5) - (0.5 * 4.0 - 1.5 * 8.0)
    assert c.control(r, y, u) == pytest.approx(expected, rel=1e-15)


def test_controller_equality():
    c = Controller(np.array([1.0, -1.0]), np.array([2.0, 1.0]), np.array([1.0, -0.3]))
    assert c == Controller(np.array([1.0, -1.0]), np.array([2.0, 1.0]), np.array([1.0, -0.3]))
    assert c != Controller(np.array([1.0, -1.0]), np.array([2.0, 1.5]), np.array([1.0, -0.3]))
    assert c != "controller"


@pytest.mark.parametrize("n,nb", [(1, 1), (1, 2), (2, 2), (2, 3), (3, 4)])
def test_cached_sylvester_layout_matches_the_reference_builder(n, nb):
    from jitterloop.services.nodes.pole_placement import _sylvester_index, sylvester

    rng = np.random.default_rng(n * 10 + nb)
    Aint = rng.normal(size=n + 2)
    B = np.concatenate([[0.0], rng.normal(size=nb)])
    rows, cols, src = _sylvester_index(n, nb)
    size = n + nb
    M = np.zeros((size + 1, size))
    M[rows, cols] = np.concatenate((Aint, B))[src]
    assert np.array_equal(M[1:], sylvester(Aint, B, nb - 1, n))
