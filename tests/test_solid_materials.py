"""Materials, kernel consistency and homogeneous confined compression (closed forms)."""

import numpy as np
import pytest

from solid import NeoHookean, SaintVenantKirchhoff, SolidModel, SolidState, StaticSolver, reaction_force
from solid.materials import det3, full_stress_tangent, inv3
from solid.simple_meshes import box_mesh
from solid.verification import confined_compression, confined_compression_reference, face_dofs

TUBE = SaintVenantKirchhoff(E=2000e6, nu=0.35, rho=1100.0)
MATRIX = NeoHookean(G=10e6, nu=0.4995, rho=1100.0)


@pytest.mark.parametrize(
    "factory, match",
    [
        (lambda: SaintVenantKirchhoff(E=-1.0, nu=0.3), "E = -1.0"),
        (lambda: SaintVenantKirchhoff(E=1.0, nu=0.5), "nu = 0.5"),
        (lambda: NeoHookean(G=0.0, nu=0.3), "G = 0.0"),
        (lambda: NeoHookean(G=1.0, nu=-1.0), "-1 < nu < 0.5"),
        (lambda: NeoHookean(G=1.0, nu=0.3, rho=-2.0), "rho"),
    ],
)
def test_parameter_validation(factory, match):
    """Invalid parameters raise ValueError naming the parameter and the valid range."""
    with pytest.raises(ValueError, match=match):
        factory()


def test_closed_form_inverse_and_determinant():
    """det3/inv3 agree with numpy.linalg to 1e-12 (relative)."""
    A = np.random.default_rng(1).standard_normal((50, 3, 3)) + 3 * np.eye(3)
    assert np.allclose(det3(A), np.linalg.det(A), rtol=1e-12)
    assert np.allclose(inv3(A), np.linalg.inv(A), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("material", [TUBE, MATRIX], ids=["svk", "neohooke"])
def test_stress_is_energy_derivative(material):
    """S = dW/dE by central differences (reference: FD, tolerance 1e-6 of max |S|); D is checked
    through the kernel tangent test."""
    rng = np.random.default_rng(2)
    F = np.eye(3) + 0.05 * rng.standard_normal((1, 3, 3))
    W, S, D = full_stress_tangent(material, F)
    C = F[0].T @ F[0]
    h = 1e-7
    for I in range(3):
        for J in range(I, 3):
            dC = np.zeros((3, 3))
            dC[I, J] += h
            dC[J, I] += h  # dE_II = h, or dE_IJ = dE_JI = h/2: dW = S_IJ h either way
            Fp = np.linalg.cholesky(C + dC).T[None]
            Fm = np.linalg.cholesky(C - dC).T[None]
            dW = (full_stress_tangent(material, Fp)[0] - full_stress_tangent(material, Fm)[0])[0] / (2 * h)
            expect = S[0, I, J]
            assert abs(dW - expect) <= 1e-8 * np.abs(S).max()  # measured 1.3e-9


@pytest.mark.parametrize("material", [MATRIX, TUBE], ids=["neohooke_q1p0", "svk_q1"])
def test_kernel_tangent_matches_finite_differences(material):
    """Element tangent = d f_int / du by central differences on a distorted 2-element mesh
    (mean dilatation for NH); tolerance 1e-6 relative to max |K|."""
    rng = np.random.default_rng(3)
    P, H = box_mesh(1.0, 1.0, 1.0, 2, 1, 1)
    P = P + 0.05 * rng.standard_normal(P.shape)
    mats = [NeoHookean(1.0, 0.45)] if isinstance(material, NeoHookean) else [SaintVenantKirchhoff(1.0, 0.3)]
    model = SolidModel(P, H, np.zeros(2, int), mats)
    u = 0.05 * rng.standard_normal(P.shape).ravel()
    res = model.kernel(u)
    K = np.zeros((model.ndof, model.ndof))
    for e in range(2):
        K[np.ix_(model.edofs[e], model.edofs[e])] += res.Ke[e]
    eps = 1e-6
    Kfd = np.column_stack(
        [
            (
                model.kernel(u + eps * np.eye(model.ndof)[d], False).f_int
                - model.kernel(u - eps * np.eye(model.ndof)[d], False).f_int
            )
            / (2 * eps)
            for d in range(model.ndof)
        ]
    )
    assert np.abs(K - Kfd).max() <= 1e-9 * np.abs(K).max()  # measured 9.3e-11
    assert np.abs(K - K.T).max() <= 1e-12 * np.abs(K).max()


@pytest.mark.parametrize("material", [MATRIX, TUBE], ids=["neohooke", "svk"])
def test_confined_compression(material):
    """Uniaxial strain, 3 % compression: P_yy and P_xx from the face reactions vs the closed form,
    (Neo-Hookean: S = G(I - C^-1) + lambda ln J C^-1; SVK: S = lambda trE I + 2 mu E). The strain is
    homogeneous, which Q1 reproduces exactly: tolerance 1e-12 (round-off; measured 4e-15)."""
    r = confined_compression(material, strain=0.03, n=2)
    assert r["info"].converged
    assert abs(r["Pyy"] / r["Pyy_ref"] - 1) < 1e-12
    assert abs(r["Pxx"] / r["Pxx_ref"] - 1) < 1e-12


def test_confined_compression_two_layers_distorted():
    """Two layers in series (SVK y < L/2, NH y > L/2, interface on a mesh plane), all faces on rollers,
    3 % overall compression, interior nodes distorted (interface nodes only in-plane). Reference: the
    piecewise-homogeneous solution with equal P_yy, stretches from brentq, which the distorted Q1 mesh
    reproduces: P_yy within 1e-9 and each layer's J within 3e-11 (Newton's stopping point; measured
    2.6e-10 and 3.6e-12)."""
    from scipy.optimize import brentq

    rng = np.random.default_rng(4)
    size, n = 1e-3, 4
    P, H = box_mesh(size, size, size, n, n, n)
    interior = np.all((P > 1e-9 * size) & (P < size * (1 - 1e-9)), axis=1)
    on_plane = np.abs(P[:, 1] - size / 2) < 1e-9 * size
    d = 0.15 * size / n * rng.uniform(-1, 1, P.shape)
    d[on_plane, 1] = 0.0
    P[interior] += d[interior]
    region = (P[H].mean(axis=1)[:, 1] > size / 2).astype(int)
    model = SolidModel(P, H, region, [TUBE, MATRIX])
    fixed = np.concatenate([face_dofs(P, ax, v) for ax in range(3) for v in (0.0, size)])
    top = face_dofs(P, 1, size)
    vals = np.where(np.isin(fixed, top), -0.03 * size, 0.0)
    state, info = StaticSolver(model, fixed).solve(SolidState.zeros(model.n_nodes), vals)
    assert info.converged

    def mismatch(l1):
        return (
            confined_compression_reference(TUBE, l1)[0] - confined_compression_reference(MATRIX, 1.94 - l1)[0]
        )

    l1 = brentq(mismatch, 0.9, 1.0, xtol=1e-15)
    Pyy_ref = confined_compression_reference(TUBE, l1)[0]
    Pyy = reaction_force(model, state, top) / size**2
    assert abs(Pyy / Pyy_ref - 1) < 1e-9
    jr = model.jacobian_range(state.u)
    for r, lam in ((0, l1), (1, 1.94 - l1)):
        assert abs(jr[r]["min_J"] / lam - 1) < 3e-11 and abs(jr[r]["max_J"] / lam - 1) < 3e-11
