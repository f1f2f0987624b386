"""Implicit dynamics (vibrating bar) and restart state."""

import numpy as np
import pytest

from solid import DynamicOptions, NewtonOptions, SolidState
from solid.verification import vibrating_bar


@pytest.mark.parametrize(
    "scheme",
    [DynamicOptions("newmark"), DynamicOptions("generalized_alpha", rho_inf=0.8)],
    ids=["newmark", "gen_alpha_0.8"],
)
def test_vibrating_bar_period(scheme):
    """Fixed-free bar (40 SVK hexes, nu = 0, consistent mass) released from its first mode shape,
    100 steps per period, modified Newton: period from the tip's zero crossings vs
    T = 4 L / sqrt(E / rho), within 1e-3 (the trapezoidal rule lengthens the period by
    (omega dt)^2 / 12 = 3.3e-4 at 100 steps; measured 2.7e-4 and 2.9e-4); the amplitude over the
    last quarter period stays within 1e-5 of the initial one (weak numerical damping; measured
    1.4e-6 and 2.6e-6)."""
    r = vibrating_bar(scheme=scheme, steps_per_period=100, options=NewtonOptions(modified=True))
    assert abs(r["T"] / r["T_ref"] - 1) < 1e-3
    assert all(i.converged for i in r["infos"])
    u = r["u_tip"]
    assert abs(np.abs(u[-26:]).max() / abs(u[0]) - 1) < 1e-5


def test_state_save_load_and_restart(tmp_path):
    """A state written to npz and read back is identical, and continuing the bar from it gives the
    same displacements as the uninterrupted run (1e-12)."""
    r = vibrating_bar(periods=0.25)
    solver, state = r["solver"], r["state"]
    path = tmp_path / "restart.npz"
    state.save(path)
    back = SolidState.load(path)
    assert back.t == state.t
    for name in ("u", "v", "a"):
        assert np.array_equal(getattr(back, name), getattr(state, name))
    fixed = np.zeros(len(solver.fixed_dofs))
    dt = r["t"][1] - r["t"][0]
    a = solver.step(state, dt, fixed)[0]
    b = solver.step(back, dt, fixed)[0]
    assert np.abs(a.u - b.u).max() <= 1e-12 * np.abs(a.u).max()


L = 1e-3


def _cube_on_rollers(n: int):
    """NH cube of side L (nu = 0.45, rho = 1100) on rollers, top face prescribed in y: (model, fixed, top mask)."""
    from solid import NeoHookean, SolidModel
    from solid.simple_meshes import box_mesh
    from solid.verification import face_dofs

    P, H = box_mesh(L, L, L, n, n, n)
    model = SolidModel(P, H, np.zeros(len(H), int), [NeoHookean(10e6, 0.45, 1100.0)])
    fixed = np.concatenate(
        [face_dofs(P, 0, 0.0), face_dofs(P, 1, 0.0), face_dofs(P, 2, 0.0), face_dofs(P, 1, L)]
    )
    return model, fixed, np.isin(fixed, face_dofs(P, 1, L))


def test_slow_dynamic_loading_matches_static():
    """NH cube (1 mm, nu = 0.45, rho = 1100: fundamental period ~ 1.4e-5 s) on rollers, compressed 3 %
    by a prescribed top displacement ramped over 20 steps of 1 ms (>> period), generalized-alpha
    rho_inf = 0.5: the final state equals the static solution within 2e-5 (relative; the inertial lag
    is ~ (period / ramp time)^2 ~ 1e-6, measured 5.5e-6) and the top reaction including inertia
    matches the static reaction within 1e-4 (measured 3.4e-5)."""
    from solid import DynamicSolver, StaticSolver, reaction_force
    from solid.verification import face_dofs

    model, fixed, top = _cube_on_rollers(3)
    P = model.points
    dyn = DynamicSolver(model, fixed, NewtonOptions(modified=True), DynamicOptions("generalized_alpha", 0.5))
    state = SolidState.zeros(model.n_nodes)
    n = 20
    for k in range(1, n + 1):
        state, info = dyn.step(state, 1e-3, np.where(top, -0.03 * L * k / n, 0.0))
        assert info.converged
    static, _ = StaticSolver(model, fixed).solve(
        SolidState.zeros(model.n_nodes), np.where(top, -0.03 * L, 0.0)
    )
    assert np.abs(state.u - static.u).max() <= 2e-5 * np.abs(static.u).max()
    r_dyn = reaction_force(model, state, face_dofs(P, 1, L), mass=dyn.mass)
    r_sta = reaction_force(model, static, face_dofs(P, 1, L))
    assert abs(r_dyn / r_sta - 1) < 1e-4


def test_quasi_static_sequence_backward_difference_velocity():
    """StaticSolver.solve with a new time t: v = (u_new - u_old) / dt exactly (1e-12) on the prescribed
    top face and t is updated."""
    from solid import NeoHookean, SolidModel, StaticSolver
    from solid.simple_meshes import box_mesh
    from solid.verification import face_dofs

    L = 1e-3
    P, H = box_mesh(L, L, L, 2, 2, 2)
    model = SolidModel(P, H, np.zeros(len(H), int), [NeoHookean(10e6, 0.45)])
    fixed = np.concatenate(
        [face_dofs(P, 0, 0.0), face_dofs(P, 1, 0.0), face_dofs(P, 2, 0.0), face_dofs(P, 1, L)]
    )
    top = np.isin(fixed, face_dofs(P, 1, L))
    solver = StaticSolver(model, fixed)
    s1, _ = solver.solve(SolidState.zeros(model.n_nodes), np.where(top, -1e-6, 0.0), t=0.01)
    s2, _ = solver.solve(s1, np.where(top, -3e-6, 0.0), t=0.02)
    assert s2.t == 0.02
    vy = s2.v.ravel()[face_dofs(P, 1, L)]
    assert np.allclose(vy, -2e-6 / 0.01, rtol=1e-12)


def test_a_dynamic_step_from_a_guess_reaches_the_same_state():
    """Generalized-alpha step of a compressed NH cube started from another solution at the step's end
    (here: under a 1 % smaller top displacement, with its prescribed dofs reset by the solver) gives
    the step from u(t)'s state within 1e-9 of max |u| and |v| (rtol 1e-10; measured 1.6e-14, 2 iterations
    against 3)."""
    from solid import DynamicSolver

    model, fixed, top = _cube_on_rollers(2)
    solver = DynamicSolver(model, fixed, NewtonOptions(rtol=1e-10), DynamicOptions("generalized_alpha", 0.5))
    s0 = SolidState.zeros(model.n_nodes)
    near, _ = solver.step(s0, 1e-4, np.where(top, -0.0099 * L, 0.0))
    plain, i_plain = solver.step(s0, 1e-4, np.where(top, -0.01 * L, 0.0))
    warm, i_warm = solver.step(s0, 1e-4, np.where(top, -0.01 * L, 0.0), guess=near.u)
    assert i_plain.converged and i_warm.converged
    assert np.abs(warm.u - plain.u).max() <= 1e-9 * np.abs(plain.u).max()
    assert np.abs(warm.v - plain.v).max() <= 1e-9 * np.abs(plain.v).max()
