"""Interface mappings: exact on matching meshes, conservative for forces, convergent."""

import numpy as np
import pytest

from orchestrator.coupling.mapping import identity_mapping, make_mapping

R, L = 0.4e-3, 10e-3


def wall(n_theta, n_z):
    """Points on a quarter-cylinder wall of radius R and length L (m)."""
    th, z = np.meshgrid(np.linspace(0, np.pi / 2, n_theta), np.linspace(0, L, n_z), indexing="ij")
    return np.column_stack([R * np.cos(th).ravel(), R * np.sin(th).ravel(), z.ravel()])


def field(p):
    """A smooth displacement field (m)."""
    return 1e-6 * np.column_stack([np.sin(p[:, 2] / L * 3) * p[:, 0] / R,
                                   np.cos(p[:, 1] / R), (p[:, 2] / L) ** 2])


def test_identity_mapping_is_a_permutation_and_rejects_mismatch():
    a = wall(5, 7)
    perm = np.random.default_rng(0).permutation(len(a))
    m = identity_mapping(a, a[perm])
    np.testing.assert_array_equal(m.consistent(field(a)), field(a)[perm])
    with pytest.raises(ValueError, match="do not match"):
        identity_mapping(a, a[perm] + 1e-6)


@pytest.mark.parametrize("kind", ["nearest", "rbf"])
def test_force_resultant_is_conserved_fine_to_coarse(kind):
    """Conservative mapping (M^T) of fine-side forces: resultant equal to 1e-10 (relative)."""
    coarse, fine = wall(7, 11), wall(19, 41)
    m = make_mapping(kind, coarse, fine)
    forces = np.random.default_rng(2).normal(size=(len(fine), 3))
    back = m.conservative(forces)
    np.testing.assert_allclose(back.sum(axis=0), forces.sum(axis=0), rtol=1e-10, atol=1e-10)


def test_rbf_conserves_the_moment_too():
    """Linear reproduction makes M^T preserve sum(x f) as well (1e-10 relative)."""
    coarse, fine = wall(7, 11), wall(19, 41)
    m = make_mapping("rbf", coarse, fine)
    f = np.random.default_rng(3).normal(size=(len(fine), 3))
    back = m.conservative(f)
    np.testing.assert_allclose(np.cross(coarse, back).sum(0), np.cross(fine, f).sum(0),
                               rtol=1e-10, atol=1e-10 * np.abs(np.cross(fine, f)).sum())


@pytest.mark.parametrize("kind, min_rate", [("nearest", 0.8), ("rbf", 1.5)])
def test_displacement_interpolation_error_falls_with_refinement(kind, min_rate):
    """Max error on a fixed fine target vs source spacing h: rate >= 0.8 for nearest
    neighbour (first order) and >= 1.5 for RBF over a 4x refinement."""
    target = wall(37, 81)
    exact = field(target)
    errs = []
    for n in (9, 17, 33):
        src = wall(n, 2 * n + 1)
        errs.append(np.abs(make_mapping(kind, src, target).consistent(field(src)) - exact).max())
    rate = np.log(errs[0] / errs[-1]) / np.log(4)
    assert errs[0] > errs[1] > errs[2] and rate >= min_rate
